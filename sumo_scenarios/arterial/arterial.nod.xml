<?xml version="1.0" encoding="UTF-8"?>
<!-- 2.6 km urban arterial, west to east: four signalised intersections J1..J4 (at 0.4, 1.0,
     1.6 and 2.1 km) with side streets 250 m long to the north (nK) and the south (sK).
     Signal programs and offsets: arterial.tll.xml. -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="west_end" x="0.00"    y="0.00"    type="priority"/>
    <node id="J1"       x="400.00"  y="0.00"    type="traffic_light"/>
    <node id="J2"       x="1000.00" y="0.00"    type="traffic_light"/>
    <node id="J3"       x="1600.00" y="0.00"    type="traffic_light"/>
    <node id="J4"       x="2100.00" y="0.00"    type="traffic_light"/>
    <node id="east_end" x="2600.00" y="0.00"    type="priority"/>
    <node id="n1"       x="400.00"  y="250.00"  type="priority"/>
    <node id="s1"       x="400.00"  y="-250.00" type="priority"/>
    <node id="n2"       x="1000.00" y="250.00"  type="priority"/>
    <node id="s2"       x="1000.00" y="-250.00" type="priority"/>
    <node id="n3"       x="1600.00" y="250.00"  type="priority"/>
    <node id="s3"       x="1600.00" y="-250.00" type="priority"/>
    <node id="n4"       x="2100.00" y="250.00"  type="priority"/>
    <node id="s4"       x="2100.00" y="-250.00" type="priority"/>
</nodes>
