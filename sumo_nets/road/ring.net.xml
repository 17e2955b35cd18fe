<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.5000000000" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.0000000000,0.0000000000" convBoundary="0.0000000000,0.0000000000,5100.0000000000,0.0000000000" origBoundary="0.0000000000,0.0000000000,5100.0000000000,0.0000000000" projParameter="!"/>

    <edge id="e0" from="n0" to="n1" priority="-1" length="5100.0000000000">
        <lane id="e0_0" index="0" speed="50.0000000000" length="5100.0000000000" shape="-0.0000000000,-1.6000000000 5100.0000000000,-1.6000000000"/>
    </edge>

    <junction id="n0" type="dead_end" x="0.0000000000" y="0.0000000000" incLanes="" intLanes="" shape="-0.0000000000,0.0000000000 -0.0000000000,-3.2000000000"/>
    <junction id="n1" type="dead_end" x="5100.0000000000" y="0.0000000000" incLanes="e0_0" intLanes="" shape="5100.0000000000,-3.2000000000 5100.0000000000,0.0000000000"/>

</net>
