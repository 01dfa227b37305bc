<?xml version="1.0" encoding="UTF-8"?>
<!-- One route or vehicle per failure mode of tests/test_sumo_check.py (SUMO refuses them). -->
<routes>
    <route id="to_bus_only" edges="ab bc bus_only"/>
    <route id="gap" edges="ab island"/>
    <route id="ghost_edge" edges="ab bc nowhere"/>
    <route id="lanes" edges="two one"/>

    <vehicle id="bus_rider" type="cav" route="to_bus_only" depart="4"/>
    <trip id="stranded" type="cav" depart="5" from="ab" to="island"/>
</routes>
