<?xml version="1.0" encoding="UTF-8"?>

<!-- Edge patch of the `city` map (netgenerate seed 25), written by
     `python -m maps.city_search derive`: one direction of
     6 one-way streets deleted; reverse edges retyped to match
     their street. -->
<edges>
    <delete id="3"/>
    <delete id="25"/>
    <delete id="27"/>
    <delete id="111"/>
    <delete id="132"/>
    <delete id="335"/>
    <edge id="-5" type="avenue" speed="22.22" priority="3"/>
    <edge id="-9" type="local" speed="13.89" priority="1"/>
    <edge id="-19" type="arterial" speed="27.78" priority="4"/>
    <edge id="-22" type="local" speed="13.89" priority="1"/>
    <edge id="-31" type="arterial" speed="27.78" priority="4"/>
    <edge id="-33" type="arterial" speed="27.78" priority="4"/>
    <edge id="-37" type="arterial" speed="27.78" priority="4"/>
    <edge id="-38" type="collector" speed="19.44" priority="2"/>
    <edge id="-40" type="arterial" speed="27.78" priority="4"/>
    <edge id="-108" type="local" speed="13.89" priority="1"/>
    <edge id="-113" type="local" speed="13.89" priority="1"/>
    <edge id="-116" type="arterial" speed="27.78" priority="4"/>
    <edge id="-143" type="local" speed="13.89" priority="1"/>
    <edge id="-149" type="avenue" speed="22.22" priority="3"/>
    <edge id="-153" type="collector" speed="19.44" priority="2"/>
    <edge id="-259" type="avenue" speed="22.22" priority="3"/>
    <edge id="-261" type="arterial" speed="27.78" priority="4"/>
    <edge id="-271" type="avenue" speed="22.22" priority="3"/>
    <edge id="-281" type="collector" speed="19.44" priority="2"/>
    <edge id="-295" type="arterial" speed="27.78" priority="4"/>
    <edge id="-327" type="avenue" speed="22.22" priority="3"/>
    <edge id="-332" type="local" speed="13.89" priority="1"/>
    <edge id="-333" type="local" speed="13.89" priority="1"/>
    <edge id="-343" type="collector" speed="19.44" priority="2"/>
    <edge id="-448" type="avenue" speed="22.22" priority="3"/>
    <edge id="-454" type="avenue" speed="22.22" priority="3"/>
    <edge id="-478" type="avenue" speed="22.22" priority="3"/>
    <edge id="-496" type="arterial" speed="27.78" priority="4"/>
    <edge id="-500" type="avenue" speed="22.22" priority="3"/>
    <edge id="-552" type="arterial" speed="27.78" priority="4"/>
    <edge id="-656" type="local" speed="13.89" priority="1"/>
    <edge id="-662" type="collector" speed="19.44" priority="2"/>
    <edge id="-663" type="arterial" speed="27.78" priority="4"/>
    <edge id="-664" type="avenue" speed="22.22" priority="3"/>
    <edge id="-665" type="arterial" speed="27.78" priority="4"/>
    <edge id="-679" type="avenue" speed="22.22" priority="3"/>
    <edge id="-681" type="avenue" speed="22.22" priority="3"/>
    <edge id="-683" type="collector" speed="19.44" priority="2"/>
    <edge id="-685" type="local" speed="13.89" priority="1"/>
    <edge id="-689" type="local" speed="13.89" priority="1"/>
    <edge id="-693" type="local" speed="13.89" priority="1"/>
    <edge id="-700" type="collector" speed="19.44" priority="2"/>
    <edge id="-704" type="local" speed="13.89" priority="1"/>
</edges>
