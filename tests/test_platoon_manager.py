"""The platoon manager and the CAV draw against hand-worked answers (no SUMO)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from perl_sumo.errors import ConfigError
from perl_sumo.platoons.draw import CavDraw, cav_rng
from perl_sumo.platoons.manager import PlatoonManager, Seen, routes_agree
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.sumo_block import CavConfig

DT = 0.1
MAIN = ("main_0", "main_1", "main_2")
EXIT = ("main_0", "main_1", "off_ramp")


def column(
    gaps: list[float], lane: str = "main_0_0", routes: dict[int, tuple[str, ...]] | None = None
) -> dict[str, Seen]:
    """Vehicles c0 (front), c1, ... one behind the other on ``lane``; ``gaps[i]`` is c{i+1}'s
    bumper gap to c{i}."""
    routes = routes or {}
    seen = {"c0": Seen(lane, 30.0, "", math.inf, routes.get(0, MAIN))}
    for i, gap in enumerate(gaps, start=1):
        seen[f"c{i}"] = Seen(lane, 30.0, f"c{i - 1}", gap, routes.get(i, MAIN))
    return seen


def kinds(events) -> list[tuple[str, str, str]]:
    return [(e.vehicle, e.platoon, e.kind) for e in events]


def test_tail_join_forms_then_closes_to_a_follower():
    m = PlatoonManager(CavConfig(catchup_dist_m=50.0, join_gap_m=15.0), DT)
    assert kinds(m.update(0.0, column([40.0]))) == [("c0", "cp0", "form"), ("c1", "cp0", "join")]
    assert (m.role("c0"), m.role("c1")) == ("leader", "joining")
    assert m.update(0.1, column([20.0])) == []  # still catching up
    assert kinds(m.update(0.2, column([15.0]))) == [("c1", "cp0", "joined")]
    assert m.role("c1") == "follower" and m.platoons == {"cp0": ["c0", "c1"]}
    # a third CAV joins at the tail, behind c1
    assert kinds(m.update(0.3, column([15.0, 45.0]))) == [("c2", "cp0", "join")]
    assert m.platoons["cp0"] == ["c0", "c1", "c2"] and m.predecessor("c2") == "c1"


def test_no_join_beyond_the_catch_up_distance_or_the_size_or_on_another_route():
    m = PlatoonManager(CavConfig(catchup_dist_m=50.0, max_platoon_size=2), DT)
    assert m.update(0.0, column([50.5])) == []
    assert m.role("c1") == "free"
    m.update(0.1, column([10.0, 10.0]))  # c0 + c1 formed; c2 would make 3 > 2
    assert m.platoons == {"cp0": ["c0", "c1"]} and m.role("c2") == "free"
    other = PlatoonManager(CavConfig(), DT)
    assert other.update(0.0, column([10.0], routes={1: EXIT, 0: ("main_0", "x_1")})) == []


def test_a_platoon_leader_joins_with_its_followers():
    m = PlatoonManager(CavConfig(), DT)
    m.update(0.0, column([10.0, 80.0, 10.0]))  # c0+c1 and c2+c3, 80 m apart
    assert m.platoons == {"cp0": ["c0", "c1"], "cp1": ["c2", "c3"]}
    events = kinds(m.update(0.1, column([10.0, 40.0, 10.0])))
    assert events == [("c1", "cp0", "joined"), ("c3", "cp1", "joined"), ("c2", "cp0", "join")]
    assert m.platoons == {"cp0": ["c0", "c1", "c2", "c3"]}
    assert [m.role(v) for v in ("c0", "c1", "c2", "c3")] == [
        "leader",
        "follower",
        "joining",
        "follower",
    ]


def test_split_on_a_persistent_intruder_not_a_passing_one():
    cfg = CavConfig(split_time_s=0.5)  # 5 steps
    m = PlatoonManager(cfg, DT)
    m.update(0.0, column([10.0, 10.0]))
    m.update(0.1, column([10.0, 10.0]))
    m.update(0.2, column([10.0, 10.0]))  # c1, c2 followers of c0
    intruded = column([10.0, 10.0])
    intruded["c2"] = Seen("main_0_0", 30.0, "bg.7", 4.0, MAIN)  # bg.7 between c1 and c2
    for k in range(4):  # 4 steps: it passes
        assert m.update(0.3 + k * DT, intruded) == []
    m.update(0.7, column([10.0, 10.0]))  # gone again: the timer restarts
    events = []
    for k in range(5):
        events += m.update(0.8 + k * DT, intruded)
    assert kinds(events) == [("c2", "", "split")]
    assert events[0].reason == "intruder" and events[0].time_s == pytest.approx(1.2)
    assert m.platoons == {"cp0": ["c0", "c1"]} and m.role("c2") == "free"


def test_split_on_a_persistent_gap():
    m = PlatoonManager(CavConfig(split_gap_m=30.0, split_time_s=0.3), DT)
    m.update(0.0, column([10.0, 10.0, 10.0]))
    m.update(0.1, column([10.0, 10.0, 10.0]))
    events = []
    for k in range(3):
        events += m.update(0.2 + k * DT, column([10.0, 31.0, 10.0]))
    assert kinds(events) == [("c2", "cp1", "split")] and events[0].reason == "gap"
    assert m.platoons == {"cp0": ["c0", "c1"], "cp1": ["c2", "c3"]}


def test_a_red_light_between_two_members_splits_the_platoon_at_once():
    m = PlatoonManager(CavConfig(), DT)
    m.update(0.0, column([10.0, 10.0, 10.0]))
    m.update(0.1, column([10.0, 10.0, 10.0]))
    red = column([10.0, 10.0, 10.0])
    red["c1"] = dataclasses.replace(red["c1"], red_m=30.0)  # the light is beyond c0: no cut
    red["c2"] = dataclasses.replace(red["c2"], red_m=8.0)  # between c1 and c2 (gap 10 m)
    red["c3"] = dataclasses.replace(red["c3"], red_m=18.0)
    events = m.update(0.2, red)
    assert kinds(events) == [("c2", "cp1", "split")] and events[0].reason == "red_light"
    assert m.platoons == {"cp0": ["c0", "c1"], "cp1": ["c2", "c3"]}
    assert m.role("c2") == "leader"  # SUMO stops it at the light


def test_no_join_and_a_split_across_a_link_where_the_cav_must_yield():
    """The arterial's collision (share 0.5, seed 0): a CAV about to turn left on a minor green
    joined the vehicle ahead of it across the junction, and under control held its catch-up
    speed into the oncoming traffic. Where it must yield before its predecessor, it stays free
    (SUMO's junction model drives it); a follower in that place splits off at once."""
    m = PlatoonManager(CavConfig(), DT)
    seen = column([19.0])
    seen["c1"] = dataclasses.replace(seen["c1"], yield_m=8.0)  # its left turn, 8 m ahead
    assert m.update(0.0, seen) == [] and m.role("c1") == "free"
    seen["c1"] = dataclasses.replace(seen["c1"], yield_m=25.0)  # beyond c0: c0 yields first
    assert kinds(m.update(0.1, seen)) == [("c0", "cp0", "form"), ("c1", "cp0", "join")]
    m.update(0.2, column([10.0, 10.0]))
    turn = column([10.0, 10.0])
    turn["c2"] = dataclasses.replace(turn["c2"], yield_m=4.0)  # c1 has crossed, c2 must yield
    events = m.update(0.3, turn)
    assert kinds(events) == [("c2", "", "split")] and events[0].reason == "yield"
    assert m.platoons == {"cp0": ["c0", "c1"]} and m.role("c2") == "free"


def test_leave_at_an_off_ramp_and_the_rest_goes_on():
    m = PlatoonManager(CavConfig(), DT)
    m.update(0.0, column([10.0, 10.0, 10.0]))
    m.update(0.1, column([10.0, 10.0, 10.0]))
    events = m.update(0.2, column([10.0, 10.0, 10.0], routes={2: EXIT, 3: EXIT}))
    # c2 exits: it leaves c0 + c1; c3 follows c2 to the off-ramp as a platoon of two
    assert kinds(events) == [("c2", "cp0", "leave"), ("c3", "", "split")]
    assert m.platoons == {"cp0": ["c0", "c1"]}
    assert m.role("c2") == "leaving" and m.role("c3") == "free"
    assert events[1].reason == "leave"
    # off its former predecessor's edge it is free, and does not rejoin across routes
    moved = column([10.0, 10.0, 10.0], routes={2: EXIT, 3: EXIT})
    moved["c2"] = Seen("off_ramp_0", 30.0, "", math.inf, ("off_ramp",))
    moved["c3"] = Seen("off_ramp_0", 30.0, "c2", 10.0, ("off_ramp",))
    assert m.update(0.3, moved) == []  # split off c3 waits split_time_s to join
    for k in range(28):  # until 3.1 s
        assert m.update(0.4 + k * DT, moved) == []
    assert kinds(m.update(3.2, moved)) == [("c2", "cp1", "form"), ("c3", "cp1", "join")]
    assert m.role("c2") == "leader"


def test_exit_of_the_leader_hands_the_platoon_on():
    m = PlatoonManager(CavConfig(), DT)
    m.update(0.0, column([10.0, 10.0]))
    m.update(0.1, column([10.0, 10.0]))
    gone = column([10.0, 10.0])
    del gone["c0"]
    gone["c1"] = Seen("main_0_0", 30.0, "", math.inf, MAIN)
    assert kinds(m.update(0.2, gone)) == [("c0", "cp0", "exit")]
    assert m.platoons == {"cp0": ["c1", "c2"]} and m.role("c1") == "leader"


def test_routes_agree():
    assert routes_agree(MAIN, MAIN)
    assert routes_agree(MAIN[1:], MAIN)  # the follower is an edge behind
    assert routes_agree(MAIN, MAIN[1:])
    assert not routes_agree(EXIT, MAIN)
    assert routes_agree(("main_2",), ("main_2", "x"))  # its route ends: agrees so far
    assert not routes_agree(("a",), ("b",))


def test_share_is_drawn_within_the_binomial_spread():
    n, share = 20_000, 0.25
    draw = CavDraw(CavConfig(share=share), cav_rng(7))
    cavs = draw.pick((f"bg.{i}", "car") for i in range(n))
    sigma = math.sqrt(share * (1 - share) / n)
    assert abs(len(cavs) / n - share) < 4 * sigma and draw.drawn == n
    assert cavs == CavDraw(CavConfig(share=share), cav_rng(7)).pick(
        (f"bg.{i}", "car") for i in range(n)
    )  # seeded


def test_share_0_draws_nothing_and_a_named_vtype_is_always_a_cav():
    rng = cav_rng(0)
    draw = CavDraw(CavConfig(vtypes=("cav",)), rng)
    assert draw.pick([("a", "car"), ("p0", "cav")]) == [("p0", False)]
    assert draw.drawn == 0 and rng.random() == cav_rng(0).random()  # the stream untouched


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("{share: 1.5}", "sumo.cavs: share must be within 0..1, got 1.5"),
        ("{max_platoon_size: 1}", "sumo.cavs: max_platoon_size must be >= 2"),
        ("{split_gap_m: 10.0}", "sumo.cavs: split_gap_m (10) must be >= join_gap_m (15)"),
        ("{catchup_dist_m: 0}", "sumo.cavs: catchup_dist_m must be > 0"),
        ("{shares: 0.1}", "sumo.cavs: unknown key 'shares' (did you mean 'share'?)"),
        ("{joins: [tail, side]}", "sumo.cavs: joins must be of tail, middle, front, got ['side']"),
        ("{lane_change_wait_s: -1}", "sumo.cavs: lane_change_wait_s must be > 0"),
    ],
)
def test_cavs_keys_are_validated(tmp_path, body, message):
    path = tmp_path / "s.yaml"
    path.write_text(
        "scenarios:\n  x:\n    leader: {profile: sumo}\n"
        f"    sumo: {{sumocfg: a.sumocfg, cavs: {body}}}\n"
    )
    with pytest.raises(ConfigError, match="^" + str(path)) as err:
        load_config(path)
    assert message in str(err.value) and "\n" not in str(err.value)
