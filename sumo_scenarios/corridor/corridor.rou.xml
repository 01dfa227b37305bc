<?xml version="1.0" encoding="UTF-8"?>
<!-- Background traffic for the corridor (0..3600 s). Mainline 3000 veh/h (10 % trucks) of which
     400 veh/h leave at the off-ramp; on-ramp 900 veh/h (10 % trucks). Flows use vehsPerHour
     (equidistant departures) and departLane="best", so insertion is deterministic; driver randomness is each vehicle's
     desired speed (speedFactor, speedDev 0.1), drawn when SUMO loads it from a stream of its own
     (SUMO's loading RNG), so the no-platoon reference run and every controlled run of a seed give
     each background vehicle the same desired speed. Dawdling is off (sigma="0" on every vType):
     SUMO draws it every step from the RNG of the vehicle's lane, shared by every vehicle on that
     lane, so a platoon that changes who is on a lane (or that draws differently: IDM draws
     nothing, Krauss draws every step) changes the draws of every vehicle on it, up to 2 km ahead
     (measured: results/README.md, common random numbers). The platoon on
     platoon_route is inserted from Python (on lane 0 of main_0: the through lane that the
     on-ramp merges into and that exiting traffic must reach).

     Cut-ins: the platoon keeps 15 m bumper gaps (20 m front to front), and LC2013 only changes
     into a gap of at least secureBackGap + secureFrontGap + both minGaps + the changer's length
     (about 2 x v tau + 10 m = 60 m at 25 m/s), so ordinary drivers never cut into it. The
     merging and exiting cars (car_merge) are assertive (lcAssertive 20 divides the two secure
     gaps by 20, about 12.5 m needed): they squeeze into a platoon gap when they must leave their
     lane, which gives one or two cut-ins each time the platoon passes the on-ramp or the
     off-ramp. -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <!-- lcStrategic / lcCooperative left at the LC2013 defaults -->
    <vType id="car" vClass="passenger" carFollowModel="Krauss" sigma="0" speedDev="0.1" color="yellow"/>
    <vType id="car_merge" vClass="passenger" carFollowModel="Krauss" sigma="0" speedDev="0.1" lcAssertive="20" color="magenta"/>
    <vType id="truck" vClass="truck" sigma="0" length="12.00" maxSpeed="25.00" accel="1.00" color="blue"/>
    <vType id="cav" vClass="passenger" length="5.00" minGap="2.50" accel="3.00" decel="5.00"
           emergencyDecel="9.00" sigma="0" speedFactor="1" speedDev="0" color="red"/>

    <route id="platoon_route" edges="main_0 main_accel main_1 main_decel main_2"/>
    <route id="main_through"  edges="main_0 main_accel main_1 main_decel main_2"/>
    <route id="main_exit"     edges="main_0 main_accel main_1 main_decel off_ramp"/>
    <route id="ramp_through"  edges="on_ramp main_accel main_1 main_decel main_2"/>

    <flow id="main_car"   type="car"       route="main_through" begin="0" end="3600" vehsPerHour="2340" departLane="best" departSpeed="max"/>
    <flow id="main_truck" type="truck"     route="main_through" begin="0" end="3600" vehsPerHour="260"  departLane="best" departSpeed="max"/>
    <flow id="exit_car"   type="car_merge" route="main_exit"    begin="0" end="3600" vehsPerHour="360"  departLane="best" departSpeed="max"/>
    <flow id="exit_truck" type="truck"     route="main_exit"    begin="0" end="3600" vehsPerHour="40"   departLane="best" departSpeed="max"/>
    <flow id="ramp_car"   type="car_merge" route="ramp_through" begin="0" end="3600" vehsPerHour="810"  departLane="best" departSpeed="max"/>
    <flow id="ramp_truck" type="truck"     route="ramp_through" begin="0" end="3600" vehsPerHour="90"   departLane="best" departSpeed="max"/>
</routes>
