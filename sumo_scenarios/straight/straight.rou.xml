<?xml version="1.0" encoding="UTF-8"?>
<!-- Vehicle types and the platoon route only; the platoon itself is inserted from Python. -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="cav" vClass="passenger" length="5.00" minGap="2.50" accel="3.00" decel="5.00"
           emergencyDecel="9.00" sigma="0" speedFactor="1" speedDev="0"/>
    <route id="platoon_route" edges="road"/>
</routes>
