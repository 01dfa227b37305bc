<?xml version="1.0" encoding="UTF-8"?>
<!-- Mainline: two lanes per direction, 13.89 m/s (50 km/h). east_K runs from node K to node
     K+1 of west_end, J1, J2, J3, J4, east_end; west_K is its opposite direction. Side streets:
     one lane per direction, 11.11 m/s (40 km/h), nK_in / sK_in towards JK, nK_out / sK_out
     away from it. Lane 0 (right) carries right turns and through traffic, lane 1 through
     traffic and left turns (netconvert's default lane assignment). -->
<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">
    <edge id="east_0" from="west_end" to="J1"       priority="3" numLanes="2" speed="13.89"/>
    <edge id="east_1" from="J1"       to="J2"       priority="3" numLanes="2" speed="13.89"/>
    <edge id="east_2" from="J2"       to="J3"       priority="3" numLanes="2" speed="13.89"/>
    <edge id="east_3" from="J3"       to="J4"       priority="3" numLanes="2" speed="13.89"/>
    <edge id="east_4" from="J4"       to="east_end" priority="3" numLanes="2" speed="13.89"/>
    <edge id="west_0" from="J1"       to="west_end" priority="3" numLanes="2" speed="13.89"/>
    <edge id="west_1" from="J2"       to="J1"       priority="3" numLanes="2" speed="13.89"/>
    <edge id="west_2" from="J3"       to="J2"       priority="3" numLanes="2" speed="13.89"/>
    <edge id="west_3" from="J4"       to="J3"       priority="3" numLanes="2" speed="13.89"/>
    <edge id="west_4" from="east_end" to="J4"       priority="3" numLanes="2" speed="13.89"/>
    <edge id="n1_in"  from="n1" to="J1" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n1_out" from="J1" to="n1" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s1_in"  from="s1" to="J1" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s1_out" from="J1" to="s1" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n2_in"  from="n2" to="J2" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n2_out" from="J2" to="n2" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s2_in"  from="s2" to="J2" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s2_out" from="J2" to="s2" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n3_in"  from="n3" to="J3" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n3_out" from="J3" to="n3" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s3_in"  from="s3" to="J3" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s3_out" from="J3" to="s3" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n4_in"  from="n4" to="J4" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n4_out" from="J4" to="n4" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s4_in"  from="s4" to="J4" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s4_out" from="J4" to="s4" priority="1" numLanes="1" speed="11.11"/>
</edges>
