<?xml version="1.0" encoding="UTF-8"?>
<!-- Background traffic for the arterial (0..3600 s), in veh/h. Mainline, each direction: 600
     through (10 % trucks) and 60 turning right and 60 left at one intersection. Side streets,
     each of the eight approaches: 40 straight across, 50 turning right and 30 left onto the
     arterial (120 veh/h, 960 veh/h in all). Flows use vehsPerHour (equidistant departures) and
     departLane="best", so insertion is deterministic; driver randomness is each vehicle's
     desired speed (speedFactor, speedDev 0.1), drawn when SUMO loads it from a stream of its own
     (SUMO's loading RNG), so the no-platoon reference run and every controlled run of a seed give
     each background vehicle the same desired speed. Dawdling is off (sigma="0" on every vType):
     SUMO draws it every step from the RNG of the vehicle's lane, shared by every vehicle on that
     lane, so a platoon that changes who is on a lane (or that draws differently: IDM draws
     nothing, Krauss draws every step) changes the draws of every vehicle on it, up to 2 km ahead
     (measured: results/README.md, common random numbers).

     The platoon on platoon_route is inserted from Python on lane 0 (right) of east_0 and drives
     the whole arterial on that lane (through traffic is allowed on lane 0 at every
     intersection). Right turners and side-street traffic turning right into the arterial share
     that lane with it; vehicles on lane 1 that must turn right change into it.

     Emission classes (SUMO's emission device, HBEFA 4.2): cars and the platoon
     HBEFA4/PC_petrol_Euro-4, SUMO 1.28's default for passenger cars; trucks
     HBEFA4/RT_gt14-20t_Euro-VI_A-C (a rigid 14-20 t truck, SUMO's default for vClass truck is a
     truck under 7.5 t). -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="car" vClass="passenger" carFollowModel="Krauss" sigma="0" speedDev="0.1"
           emissionClass="HBEFA4/PC_petrol_Euro-4" color="yellow"/>
    <vType id="truck" vClass="truck" sigma="0" length="12.00" maxSpeed="25.00" accel="1.00"
           emissionClass="HBEFA4/RT_gt14-20t_Euro-VI_A-C" color="blue"/>
    <vType id="cav" vClass="passenger" length="5.00" minGap="2.50" accel="3.00" decel="5.00"
           emergencyDecel="9.00" sigma="0" speedFactor="1" speedDev="0"
           emissionClass="HBEFA4/PC_petrol_Euro-4" color="red"/>

    <route id="platoon_route" edges="east_0 east_1 east_2 east_3 east_4"/>
    <!-- mainline -->
    <route id="east_through"  edges="east_0 east_1 east_2 east_3 east_4"/>
    <route id="east_right_J2" edges="east_0 east_1 s2_out"/>
    <route id="east_left_J3"  edges="east_0 east_1 east_2 n3_out"/>
    <route id="west_through"  edges="west_4 west_3 west_2 west_1 west_0"/>
    <route id="west_right_J3" edges="west_4 west_3 n3_out"/>
    <route id="west_left_J2"  edges="west_4 west_3 west_2 s2_out"/>
    <!-- side streets: from the north (nK_in) and from the south (sK_in) of intersection JK -->
    <route id="n1_through" edges="n1_in s1_out"/>
    <route id="n1_left"    edges="n1_in east_1 east_2 east_3 east_4"/>
    <route id="n1_right"   edges="n1_in west_0"/>
    <route id="s1_through" edges="s1_in n1_out"/>
    <route id="s1_right"   edges="s1_in east_1 east_2 east_3 east_4"/>
    <route id="s1_left"    edges="s1_in west_0"/>
    <route id="n2_through" edges="n2_in s2_out"/>
    <route id="n2_left"    edges="n2_in east_2 east_3 east_4"/>
    <route id="n2_right"   edges="n2_in west_1 west_0"/>
    <route id="s2_through" edges="s2_in n2_out"/>
    <route id="s2_right"   edges="s2_in east_2 east_3 east_4"/>
    <route id="s2_left"    edges="s2_in west_1 west_0"/>
    <route id="n3_through" edges="n3_in s3_out"/>
    <route id="n3_left"    edges="n3_in east_3 east_4"/>
    <route id="n3_right"   edges="n3_in west_2 west_1 west_0"/>
    <route id="s3_through" edges="s3_in n3_out"/>
    <route id="s3_right"   edges="s3_in east_3 east_4"/>
    <route id="s3_left"    edges="s3_in west_2 west_1 west_0"/>
    <route id="n4_through" edges="n4_in s4_out"/>
    <route id="n4_left"    edges="n4_in east_4"/>
    <route id="n4_right"   edges="n4_in west_3 west_2 west_1 west_0"/>
    <route id="s4_through" edges="s4_in n4_out"/>
    <route id="s4_right"   edges="s4_in east_4"/>
    <route id="s4_left"    edges="s4_in west_3 west_2 west_1 west_0"/>

    <flow id="east_car"    type="car"    route="east_through"    begin="0" end="3600" vehsPerHour="540" departLane="best" departSpeed="max"/>
    <flow id="east_truck"  type="truck"  route="east_through"    begin="0" end="3600" vehsPerHour="60" departLane="best" departSpeed="max"/>
    <flow id="east_right"  type="car"    route="east_right_J2"   begin="0" end="3600" vehsPerHour="60" departLane="best" departSpeed="max"/>
    <flow id="east_left"   type="car"    route="east_left_J3"    begin="0" end="3600" vehsPerHour="60" departLane="best" departSpeed="max"/>
    <flow id="west_car"    type="car"    route="west_through"    begin="0" end="3600" vehsPerHour="540" departLane="best" departSpeed="max"/>
    <flow id="west_truck"  type="truck"  route="west_through"    begin="0" end="3600" vehsPerHour="60" departLane="best" departSpeed="max"/>
    <flow id="west_right"  type="car"    route="west_right_J3"   begin="0" end="3600" vehsPerHour="60" departLane="best" departSpeed="max"/>
    <flow id="west_left"   type="car"    route="west_left_J2"    begin="0" end="3600" vehsPerHour="60" departLane="best" departSpeed="max"/>
    <flow id="n1_through"  type="car"    route="n1_through"      begin="0" end="3600" vehsPerHour="40" departLane="best" departSpeed="max"/>
    <flow id="n1_right"    type="car"    route="n1_right"        begin="0" end="3600" vehsPerHour="50" departLane="best" departSpeed="max"/>
    <flow id="n1_left"     type="car"    route="n1_left"         begin="0" end="3600" vehsPerHour="30" departLane="best" departSpeed="max"/>
    <flow id="s1_through"  type="car"    route="s1_through"      begin="0" end="3600" vehsPerHour="40" departLane="best" departSpeed="max"/>
    <flow id="s1_right"    type="car"    route="s1_right"        begin="0" end="3600" vehsPerHour="50" departLane="best" departSpeed="max"/>
    <flow id="s1_left"     type="car"    route="s1_left"         begin="0" end="3600" vehsPerHour="30" departLane="best" departSpeed="max"/>
    <flow id="n2_through"  type="car"    route="n2_through"      begin="0" end="3600" vehsPerHour="40" departLane="best" departSpeed="max"/>
    <flow id="n2_right"    type="car"    route="n2_right"        begin="0" end="3600" vehsPerHour="50" departLane="best" departSpeed="max"/>
    <flow id="n2_left"     type="car"    route="n2_left"         begin="0" end="3600" vehsPerHour="30" departLane="best" departSpeed="max"/>
    <flow id="s2_through"  type="car"    route="s2_through"      begin="0" end="3600" vehsPerHour="40" departLane="best" departSpeed="max"/>
    <flow id="s2_right"    type="car"    route="s2_right"        begin="0" end="3600" vehsPerHour="50" departLane="best" departSpeed="max"/>
    <flow id="s2_left"     type="car"    route="s2_left"         begin="0" end="3600" vehsPerHour="30" departLane="best" departSpeed="max"/>
    <flow id="n3_through"  type="car"    route="n3_through"      begin="0" end="3600" vehsPerHour="40" departLane="best" departSpeed="max"/>
    <flow id="n3_right"    type="car"    route="n3_right"        begin="0" end="3600" vehsPerHour="50" departLane="best" departSpeed="max"/>
    <flow id="n3_left"     type="car"    route="n3_left"         begin="0" end="3600" vehsPerHour="30" departLane="best" departSpeed="max"/>
    <flow id="s3_through"  type="car"    route="s3_through"      begin="0" end="3600" vehsPerHour="40" departLane="best" departSpeed="max"/>
    <flow id="s3_right"    type="car"    route="s3_right"        begin="0" end="3600" vehsPerHour="50" departLane="best" departSpeed="max"/>
    <flow id="s3_left"     type="car"    route="s3_left"         begin="0" end="3600" vehsPerHour="30" departLane="best" departSpeed="max"/>
    <flow id="n4_through"  type="car"    route="n4_through"      begin="0" end="3600" vehsPerHour="40" departLane="best" departSpeed="max"/>
    <flow id="n4_right"    type="car"    route="n4_right"        begin="0" end="3600" vehsPerHour="50" departLane="best" departSpeed="max"/>
    <flow id="n4_left"     type="car"    route="n4_left"         begin="0" end="3600" vehsPerHour="30" departLane="best" departSpeed="max"/>
    <flow id="s4_through"  type="car"    route="s4_through"      begin="0" end="3600" vehsPerHour="40" departLane="best" departSpeed="max"/>
    <flow id="s4_right"    type="car"    route="s4_right"        begin="0" end="3600" vehsPerHour="50" departLane="best" departSpeed="max"/>
    <flow id="s4_left"     type="car"    route="s4_left"         begin="0" end="3600" vehsPerHour="30" departLane="best" departSpeed="max"/>
</routes>
