<?xml version="1.0" encoding="UTF-8"?>
<!-- main: ab -> bc -> cd (one lane, 300 m each); bus_only: a branch for buses only;
     island: not connected to anything; two (2 lanes) -> one (1 lane), lane 0 of two dead-ends. -->
<edges>
    <edge id="ab" from="A" to="B" numLanes="1" speed="30.00"/>
    <edge id="bc" from="B" to="C" numLanes="1" speed="30.00"/>
    <edge id="cd" from="C" to="D" numLanes="1" speed="30.00"/>
    <edge id="bus_only" from="C" to="E" numLanes="1" speed="15.00" allow="bus"/>
    <edge id="island" from="F" to="G" numLanes="1" speed="30.00"/>
    <edge id="two" from="H" to="I" numLanes="2" speed="30.00"/>
    <edge id="one" from="I" to="J" numLanes="1" speed="30.00"/>
</edges>
