"""Middle and front joins and a platoon's lane change in the platoon manager, against
hand-worked answers (no SUMO): a platoon c0, c1, c2 on lane e_1, a free CAV j beside it on
e_0."""

from __future__ import annotations

import math

import pytest

from perl_sumo.platoons.joins import MERGE_TIMEOUT_S
from perl_sumo.platoons.manager import PlatoonManager, Seen
from perl_sumo.scenario.sumo_block import CavConfig

DT = 0.1
ROUTE = ("e", "f", "g")
SPACING_M = 20.0


def at(lane: str, pos: float, ahead: str = "", gap: float = math.inf) -> Seen:
    return Seen(lane, 25.0, ahead, gap, ROUTE, pos_m=pos, length_m=5.0)


def platoon(c1: float = 80.0, c2: float = 60.0) -> dict[str, Seen]:
    """c0 at 100 m, c1 and c2 behind it on e_1 (fronts at ``c1``, ``c2``)."""
    return {
        "c0": at("e_1", 100.0),
        "c1": at("e_1", c1, "c0", 100.0 - c1 - 5.0),
        "c2": at("e_1", c2, "c1", c1 - c2 - 5.0),
    }


def manager(*joins: str) -> PlatoonManager:
    cfg = CavConfig(catchup_dist_m=50.0, join_gap_m=15.0, joins=("tail", *joins))
    m = PlatoonManager(cfg, DT, lambda v: SPACING_M, 15.0)
    m.update(0.0, platoon())
    m.update(0.1, platoon())  # formed, joined
    assert m.platoons == {"cp0": ["c0", "c1", "c2"]} and not m.joining
    return m


def kinds(events) -> list[tuple[str, str, str]]:
    return [(e.vehicle, e.platoon, e.kind) for e in events]


def test_a_middle_join_opens_the_gap_changes_lanes_and_renumbers():
    m = manager("middle")
    seen = {**platoon(), "j": at("e_0", 70.0)}
    assert kinds(m.update(0.2, seen)) == [("j", "cp0", "join_middle"), ("c2", "cp0", "open_gap")]
    assert m.role("j") == "joining" and m.side.opening == {"c2": SPACING_M}
    assert m.lane_targets(seen) == {}  # c1 - c2 is 20 m: j not in place yet
    # c2 fell back: 35 m gap to c1 (> split_gap_m 30) for longer than split_time_s, no split
    seen = {**platoon(80.0, 40.0), "j": at("e_0", 60.0)}
    for k in range(40):
        assert m.update(0.3 + k * DT, seen, {}) == []
    assert m.lane_targets(seen) == {"j": 1}
    assert m.claims["j"] == "cp0"
    events = m.update(4.3, seen, {"j": True})
    assert kinds(events) == [("j", "cp0", "lane_change")] and m.lane_commands == [("j", 1)]
    seen["j"] = at("e_1", 60.0, "c1", 15.0)
    seen["c2"] = at("e_1", 40.0, "j", 15.0)
    assert kinds(m.update(4.4, seen)) == [("j", "cp0", "joined")]
    assert m.platoons == {"cp0": ["c0", "c1", "j", "c2"]} and m.role("j") == "follower"
    assert m.side.opening == {}


def test_a_side_joiner_not_in_place_waits_and_gives_up_after_the_timeout():
    m = manager("middle")
    seen = {**platoon(), "j": at("e_0", 70.0)}
    m.update(0.2, seen)
    steps = round(MERGE_TIMEOUT_S / DT)
    for k in range(1, steps):
        assert m.update(0.2 + k * DT, seen, {"j": True}) == []  # never in place: no command
    (event,) = m.update(0.2 + (steps + 1) * DT, seen)
    assert (event.vehicle, event.kind, event.reason) == ("j", "join_abandon", "timeout")
    assert m.role("j") == "free" and m.side.opening == {}
    assert not m.may_join(0.2 + (steps + 1) * DT, "j")  # barred for split_time_s


def test_a_front_join_leads_the_platoon_under_a_new_id():
    m = manager("front")
    seen = {**platoon(), "j": at("e_0", 125.0)}
    assert kinds(m.update(0.2, seen)) == [("j", "cp0", "join_front")]
    seen["j"] = at("e_0", 120.0)  # 20 m ahead of c0
    assert kinds(m.update(0.3, seen, {"j": True})) == [("j", "cp0", "lane_change")]
    seen["j"] = at("e_1", 120.0)
    seen["c0"] = at("e_1", 100.0, "j", 15.0)
    assert kinds(m.update(0.4, seen)) == [("j", "cp1", "joined")]
    assert m.platoons == {"cp1": ["j", "c0", "c1", "c2"]} and m.role("c0") == "follower"


def test_no_side_join_unless_asked_for_nor_beyond_the_size():
    m = manager()
    assert m.update(0.2, {**platoon(), "j": at("e_0", 70.0)}) == []
    cfg = CavConfig(max_platoon_size=3, joins=("tail", "middle"))
    full = PlatoonManager(cfg, DT, lambda v: SPACING_M, 15.0)
    full.update(0.0, platoon())
    full.update(0.1, platoon())
    assert [e.kind for e in full.update(0.2, {**platoon(), "j": at("e_0", 70.0)})] == []


def test_side_joins_need_the_spacing_and_known_options():
    with pytest.raises(ValueError, match="desired spacing"):
        PlatoonManager(CavConfig(joins=("tail", "middle")), DT)
    with pytest.raises(ValueError, match="joins must be of tail, middle, front"):
        CavConfig(joins=("side",))
