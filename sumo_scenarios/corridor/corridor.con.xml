<?xml version="1.0" encoding="UTF-8"?>
<!-- Explicit lane connections for the merge (acceleration lane = main_accel_0,
     which ends without successor) and the diverge (deceleration lane = main_decel_0). -->
<connections xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/connections_file.xsd">
    <!-- merge: mainline keeps its lanes, the ramp feeds the acceleration lane -->
    <connection from="main_0"  to="main_accel" fromLane="0" toLane="1"/>
    <connection from="main_0"  to="main_accel" fromLane="1" toLane="2"/>
    <connection from="main_0"  to="main_accel" fromLane="2" toLane="3"/>
    <connection from="on_ramp" to="main_accel" fromLane="0" toLane="0"/>
    <!-- end of acceleration lane: only the three through lanes continue -->
    <connection from="main_accel" to="main_1" fromLane="1" toLane="0"/>
    <connection from="main_accel" to="main_1" fromLane="2" toLane="1"/>
    <connection from="main_accel" to="main_1" fromLane="3" toLane="2"/>
    <!-- deceleration lane opens on the right of lane 0 -->
    <connection from="main_1" to="main_decel" fromLane="0" toLane="0"/>
    <connection from="main_1" to="main_decel" fromLane="0" toLane="1"/>
    <connection from="main_1" to="main_decel" fromLane="1" toLane="2"/>
    <connection from="main_1" to="main_decel" fromLane="2" toLane="3"/>
    <!-- diverge: deceleration lane to the off-ramp, the rest continues -->
    <connection from="main_decel" to="off_ramp" fromLane="0" toLane="0"/>
    <connection from="main_decel" to="main_2"   fromLane="1" toLane="0"/>
    <connection from="main_decel" to="main_2"   fromLane="2" toLane="1"/>
    <connection from="main_decel" to="main_2"   fromLane="3" toLane="2"/>
</connections>
