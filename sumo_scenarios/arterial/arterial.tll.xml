<?xml version="1.0" encoding="UTF-8"?>
<!-- Fixed-time programs of the four intersections, cycle 80 s: arterial green 42 s (through and
     right turns G, left turns yield to oncoming traffic g), yellow 3 s, all red 2 s, side-street
     green 28 s (left turns yield), yellow 3 s, all red 2 s.

     Link indices (netconvert's numbering at every JK, clockwise from the north): 0-2 from nK_in
     (right, straight, left), 3-6 westbound (right, straight lane 0, straight lane 1, left), 7-9
     from sK_in (right, straight, left), 10-13 eastbound (right, straight lane 0, straight lane 1,
     left).

     Offsets: SUMO starts a program's cycle at t = offset (mod 80 s), so the arterial green of
     JK begins at 22, 2, 62, 35 s (mod 80). Consecutive greens are 60, 60 and 53 s apart while
     eastbound traffic that starts from a stop needs about 48, 48 and 41 s to the next stop line:
     an eastbound vehicle held at one light meets the next one red (a progression against the
     platoon's direction), so the free leader on platoon_route, inserted at 300 s, stops at the
     lights: four stops for a lone vehicle with SUMO seeds 0-7 and 42 (at every light, except
     seed 0: twice at J3, then green at J4); tests/test_sumo_networks.py checks at least two. -->
<tlLogics xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/tllogic_file.xsd">
    <tlLogic id="J1" type="static" programID="0" offset="22">
        <phase duration="42" state="rrrGGGgrrrGGGg"/>
        <phase duration="3"  state="rrryyyyrrryyyy"/>
        <phase duration="2"  state="rrrrrrrrrrrrrr"/>
        <phase duration="28" state="GGgrrrrGGgrrrr"/>
        <phase duration="3"  state="yyyrrrryyyrrrr"/>
        <phase duration="2"  state="rrrrrrrrrrrrrr"/>
    </tlLogic>
    <tlLogic id="J2" type="static" programID="0" offset="2">
        <phase duration="42" state="rrrGGGgrrrGGGg"/>
        <phase duration="3"  state="rrryyyyrrryyyy"/>
        <phase duration="2"  state="rrrrrrrrrrrrrr"/>
        <phase duration="28" state="GGgrrrrGGgrrrr"/>
        <phase duration="3"  state="yyyrrrryyyrrrr"/>
        <phase duration="2"  state="rrrrrrrrrrrrrr"/>
    </tlLogic>
    <tlLogic id="J3" type="static" programID="0" offset="62">
        <phase duration="42" state="rrrGGGgrrrGGGg"/>
        <phase duration="3"  state="rrryyyyrrryyyy"/>
        <phase duration="2"  state="rrrrrrrrrrrrrr"/>
        <phase duration="28" state="GGgrrrrGGgrrrr"/>
        <phase duration="3"  state="yyyrrrryyyrrrr"/>
        <phase duration="2"  state="rrrrrrrrrrrrrr"/>
    </tlLogic>
    <tlLogic id="J4" type="static" programID="0" offset="35">
        <phase duration="42" state="rrrGGGgrrrGGGg"/>
        <phase duration="3"  state="rrryyyyrrryyyy"/>
        <phase duration="2"  state="rrrrrrrrrrrrrr"/>
        <phase duration="28" state="GGgrrrrGGgrrrr"/>
        <phase duration="3"  state="yyyrrrryyyrrrr"/>
        <phase duration="2"  state="rrrrrrrrrrrrrr"/>
    </tlLogic>
</tlLogics>
