<?xml version="1.0" encoding="UTF-8"?>
<!-- A straight two-lane road: a (0 m) - b (1500 m) - c (3000 m). -->
<nodes>
    <node id="a" x="0.0" y="0.0"/>
    <node id="b" x="1500.0" y="0.0"/>
    <node id="c" x="3000.0" y="0.0"/>
</nodes>
