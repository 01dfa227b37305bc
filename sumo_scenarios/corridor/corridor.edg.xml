<?xml version="1.0" encoding="UTF-8"?>
<!-- Mainline: 3 lanes (+1 auxiliary lane on main_accel / main_decel).
     Speed limit 33.33 m/s (120 km/h) up to the off-ramp, 27.78 m/s (100 km/h) after it.
     Ramp shapes end parallel to the auxiliary lane so the merge/diverge junctions stay compact. -->
<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">
    <edge id="main_0"     from="main_start"  to="merge"       priority="3" numLanes="3" speed="33.33"/>
    <edge id="main_accel" from="merge"       to="accel_end"   priority="3" numLanes="4" speed="33.33"/>
    <edge id="main_1"     from="accel_end"   to="decel_start" priority="3" numLanes="3" speed="33.33"/>
    <edge id="main_decel" from="decel_start" to="diverge"     priority="3" numLanes="4" speed="33.33"/>
    <edge id="main_2"     from="diverge"     to="main_end"    priority="3" numLanes="3" speed="27.78"/>
    <edge id="on_ramp"    from="ramp_start"  to="merge"       priority="1" numLanes="1" speed="22.22" shape="600.00,-120.00 900.00,-9.60 1000.00,-9.60"/>
    <edge id="off_ramp"   from="diverge"     to="ramp_end"    priority="1" numLanes="1" speed="22.22" shape="3000.00,-9.60 3100.00,-9.60 3400.00,-120.00"/>
</edges>
