<?xml version="1.0" encoding="UTF-8"?>
<!-- Demand for tests/test_sumo_check.py that SUMO loads: a route, vehicles to take over, a
     deterministic and a random flow, a coach 'c1', and 'late', which departs after the end
     (100 s). -->
<routes>
    <vType id="cav" vClass="passenger" length="5.00" minGap="2.50" sigma="0"/>
    <vType id="coach" vClass="bus" length="12.00"/>

    <route id="main" edges="ab bc cd"/>

    <flow id="fl" type="cav" route="main" begin="0" end="50" period="10"/>
    <flow id="rnd" type="cav" route="main" begin="0" probability="0.1" number="3"/>
    <vehicle id="lead" type="cav" route="main" depart="0"/>
    <vehicle id="p1" type="cav" route="main" depart="1"/>
    <vehicle id="c1" type="coach" route="main" depart="1.5"/>
    <vehicle id="p2" type="cav" depart="2">
        <route edges="ab bc cd"/>
    </vehicle>
    <trip id="t1" type="cav" depart="3" from="ab" to="cd"/>
    <vehicle id="late" type="cav" route="main" depart="150"/>
</routes>
