<?xml version="1.0" encoding="UTF-8"?>
<!-- Road types of the `city` map (netgenerate draws one per street with random-type).
     One lane each way; speeds from a 50 km/h side street to a 100 km/h arterial. -->
<types>
    <type id="local" priority="1" numLanes="1" speed="13.89"/>
    <type id="collector" priority="2" numLanes="1" speed="19.44"/>
    <type id="avenue" priority="3" numLanes="1" speed="22.22"/>
    <type id="arterial" priority="4" numLanes="1" speed="27.78"/>
</types>
