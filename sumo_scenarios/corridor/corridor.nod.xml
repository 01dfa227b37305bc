<?xml version="1.0" encoding="UTF-8"?>
<!-- 4 km motorway: on-ramp merges at km 1.0 (300 m acceleration lane),
     off-ramp diverges at km 3.0 (250 m deceleration lane before it). -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="main_start" x="0.00"    y="0.00" type="priority"/>
    <node id="merge"      x="1000.00" y="0.00" type="priority"/>
    <node id="accel_end"  x="1300.00" y="0.00" type="priority"/>
    <node id="decel_start" x="2750.00" y="0.00" type="priority"/>
    <node id="diverge"    x="3000.00" y="0.00" type="priority"/>
    <node id="main_end"   x="4000.00" y="0.00" type="priority"/>
    <node id="ramp_start" x="600.00"  y="-120.00" type="priority"/>
    <node id="ramp_end"   x="3400.00" y="-120.00" type="priority"/>
</nodes>
