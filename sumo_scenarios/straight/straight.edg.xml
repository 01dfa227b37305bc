<?xml version="1.0" encoding="UTF-8"?>
<!-- One edge, one lane, 36 m/s speed limit. -->
<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">
    <edge id="road" from="start" to="end" priority="1" numLanes="1" speed="36.00"/>
</edges>
