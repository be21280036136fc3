<?xml version="1.0" encoding="UTF-8"?>

<!-- Edge patch of the `city` map (netgenerate seed 231), written by
     `python -m maps.city_search derive`: dead-end spurs and one direction of
     6 one-way streets deleted; reverse edges retyped to match
     their street. -->
<edges>
    <delete id="9"/>
    <delete id="25"/>
    <delete id="35"/>
    <delete id="45"/>
    <delete id="61"/>
    <delete id="-61"/>
    <delete id="116"/>
    <delete id="144"/>
    <delete id="155"/>
    <delete id="169"/>
    <delete id="171"/>
    <delete id="173"/>
    <delete id="210"/>
    <delete id="253"/>
    <delete id="260"/>
    <delete id="312"/>
    <delete id="322"/>
    <delete id="327"/>
    <delete id="330"/>
    <delete id="334"/>
    <delete id="346"/>
    <delete id="-144"/>
    <delete id="-155"/>
    <delete id="-169"/>
    <delete id="-171"/>
    <delete id="-210"/>
    <delete id="-253"/>
    <delete id="-260"/>
    <delete id="-312"/>
    <delete id="-322"/>
    <delete id="-327"/>
    <delete id="-330"/>
    <delete id="-334"/>
    <delete id="-346"/>
    <edge id="-3" type="arterial" speed="27.78" priority="4"/>
    <edge id="-16" type="arterial" speed="27.78" priority="4"/>
    <edge id="-22" type="avenue" speed="22.22" priority="3"/>
    <edge id="-23" type="arterial" speed="27.78" priority="4"/>
    <edge id="-37" type="avenue" speed="22.22" priority="3"/>
    <edge id="-43" type="avenue" speed="22.22" priority="3"/>
    <edge id="-51" type="avenue" speed="22.22" priority="3"/>
    <edge id="-55" type="local" speed="13.89" priority="1"/>
    <edge id="-57" type="arterial" speed="27.78" priority="4"/>
    <edge id="-71" type="avenue" speed="22.22" priority="3"/>
    <edge id="-74" type="arterial" speed="27.78" priority="4"/>
    <edge id="-75" type="local" speed="13.89" priority="1"/>
    <edge id="-79" type="arterial" speed="27.78" priority="4"/>
    <edge id="-113" type="avenue" speed="22.22" priority="3"/>
    <edge id="-115" type="local" speed="13.89" priority="1"/>
    <edge id="-118" type="local" speed="13.89" priority="1"/>
    <edge id="-140" type="arterial" speed="27.78" priority="4"/>
    <edge id="-145" type="avenue" speed="22.22" priority="3"/>
    <edge id="-151" type="local" speed="13.89" priority="1"/>
    <edge id="-157" type="collector" speed="19.44" priority="2"/>
    <edge id="-163" type="local" speed="13.89" priority="1"/>
    <edge id="-172" type="avenue" speed="22.22" priority="3"/>
    <edge id="-175" type="arterial" speed="27.78" priority="4"/>
    <edge id="-195" type="arterial" speed="27.78" priority="4"/>
    <edge id="-197" type="local" speed="13.89" priority="1"/>
    <edge id="-204" type="local" speed="13.89" priority="1"/>
    <edge id="-212" type="collector" speed="19.44" priority="2"/>
    <edge id="-217" type="local" speed="13.89" priority="1"/>
    <edge id="-221" type="arterial" speed="27.78" priority="4"/>
    <edge id="-223" type="collector" speed="19.44" priority="2"/>
    <edge id="-227" type="arterial" speed="27.78" priority="4"/>
    <edge id="-229" type="collector" speed="19.44" priority="2"/>
    <edge id="-230" type="local" speed="13.89" priority="1"/>
    <edge id="-233" type="avenue" speed="22.22" priority="3"/>
    <edge id="-236" type="avenue" speed="22.22" priority="3"/>
    <edge id="-244" type="avenue" speed="22.22" priority="3"/>
    <edge id="-262" type="collector" speed="19.44" priority="2"/>
    <edge id="-290" type="arterial" speed="27.78" priority="4"/>
    <edge id="-294" type="arterial" speed="27.78" priority="4"/>
    <edge id="-314" type="avenue" speed="22.22" priority="3"/>
    <edge id="-320" type="avenue" speed="22.22" priority="3"/>
    <edge id="-331" type="arterial" speed="27.78" priority="4"/>
    <edge id="-332" type="collector" speed="19.44" priority="2"/>
</edges>
