<?xml version="1.0" encoding="UTF-8"?>
<!-- Tiny network for tests/test_sumo_check.py; the test builds uc.net.xml with netconvert. -->
<nodes>
    <node id="A" x="0.00" y="0.00"/>
    <node id="B" x="300.00" y="0.00"/>
    <node id="C" x="600.00" y="0.00"/>
    <node id="D" x="900.00" y="0.00"/>
    <node id="E" x="600.00" y="300.00"/>
    <node id="F" x="0.00" y="600.00"/>
    <node id="G" x="300.00" y="600.00"/>
    <node id="H" x="0.00" y="-300.00"/>
    <node id="I" x="300.00" y="-300.00"/>
    <node id="J" x="600.00" y="-300.00"/>
</nodes>
