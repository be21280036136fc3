<?xml version="1.0" encoding="UTF-8"?>

<!-- Edge patch of the `city` map (netgenerate seed 35), written by
     `python -m maps.city_search derive`: dead-end spurs and one direction of
     6 one-way streets deleted; reverse edges retyped to match
     their street. -->
<edges>
    <delete id="7"/>
    <delete id="20"/>
    <delete id="34"/>
    <delete id="46"/>
    <delete id="55"/>
    <delete id="57"/>
    <delete id="75"/>
    <delete id="-44"/>
    <delete id="-55"/>
    <delete id="-57"/>
    <delete id="110"/>
    <delete id="181"/>
    <delete id="214"/>
    <delete id="254"/>
    <delete id="286"/>
    <delete id="393"/>
    <delete id="419"/>
    <delete id="433"/>
    <delete id="440"/>
    <delete id="444"/>
    <delete id="578"/>
    <delete id="584"/>
    <delete id="-110"/>
    <delete id="-181"/>
    <delete id="-214"/>
    <delete id="-254"/>
    <delete id="-286"/>
    <delete id="-393"/>
    <delete id="-419"/>
    <delete id="-433"/>
    <delete id="-440"/>
    <delete id="-444"/>
    <delete id="-578"/>
    <delete id="-584"/>
    <edge id="-3" type="avenue" speed="22.22" priority="3"/>
    <edge id="-5" type="local" speed="13.89" priority="1"/>
    <edge id="-11" type="arterial" speed="27.78" priority="4"/>
    <edge id="-15" type="arterial" speed="27.78" priority="4"/>
    <edge id="-19" type="arterial" speed="27.78" priority="4"/>
    <edge id="-26" type="collector" speed="19.44" priority="2"/>
    <edge id="-32" type="arterial" speed="27.78" priority="4"/>
    <edge id="-45" type="collector" speed="19.44" priority="2"/>
    <edge id="-51" type="local" speed="13.89" priority="1"/>
    <edge id="-59" type="collector" speed="19.44" priority="2"/>
    <edge id="-65" type="arterial" speed="27.78" priority="4"/>
    <edge id="-81" type="avenue" speed="22.22" priority="3"/>
    <edge id="-83" type="avenue" speed="22.22" priority="3"/>
    <edge id="-102" type="collector" speed="19.44" priority="2"/>
    <edge id="-105" type="local" speed="13.89" priority="1"/>
    <edge id="-113" type="local" speed="13.89" priority="1"/>
    <edge id="-127" type="local" speed="13.89" priority="1"/>
    <edge id="-133" type="collector" speed="19.44" priority="2"/>
    <edge id="-135" type="local" speed="13.89" priority="1"/>
    <edge id="-141" type="local" speed="13.89" priority="1"/>
    <edge id="-151" type="local" speed="13.89" priority="1"/>
    <edge id="-189" type="avenue" speed="22.22" priority="3"/>
    <edge id="-193" type="local" speed="13.89" priority="1"/>
    <edge id="-195" type="collector" speed="19.44" priority="2"/>
    <edge id="-204" type="collector" speed="19.44" priority="2"/>
    <edge id="-216" type="arterial" speed="27.78" priority="4"/>
    <edge id="-217" type="local" speed="13.89" priority="1"/>
    <edge id="-225" type="arterial" speed="27.78" priority="4"/>
    <edge id="-226" type="local" speed="13.89" priority="1"/>
    <edge id="-246" type="avenue" speed="22.22" priority="3"/>
    <edge id="-250" type="collector" speed="19.44" priority="2"/>
    <edge id="-278" type="local" speed="13.89" priority="1"/>
    <edge id="-282" type="arterial" speed="27.78" priority="4"/>
    <edge id="-412" type="avenue" speed="22.22" priority="3"/>
    <edge id="-417" type="arterial" speed="27.78" priority="4"/>
    <edge id="-422" type="avenue" speed="22.22" priority="3"/>
    <edge id="-423" type="collector" speed="19.44" priority="2"/>
    <edge id="-447" type="collector" speed="19.44" priority="2"/>
    <edge id="-448" type="local" speed="13.89" priority="1"/>
    <edge id="-461" type="collector" speed="19.44" priority="2"/>
    <edge id="-462" type="arterial" speed="27.78" priority="4"/>
</edges>
