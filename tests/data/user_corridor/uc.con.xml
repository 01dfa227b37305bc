<?xml version="1.0" encoding="UTF-8"?>
<!-- Only lane 1 of 'two' continues onto 'one'. -->
<connections>
    <connection from="two" to="one" fromLane="1" toLane="0"/>
</connections>
