<?xml version="1.0" encoding="UTF-8"?>
<!-- Two lanes at 30 m/s on both edges. -->
<edges>
    <edge id="ab" from="a" to="b" numLanes="2" speed="30.00"/>
    <edge id="bc" from="b" to="c" numLanes="2" speed="30.00"/>
</edges>
