"""Middle and front joins from the lane beside a platoon (SUMO through libsumo, on the straight
two-lane road of tests/data/two_lane): the member behind the joiner's slot opens the gap
through its MPC's reference before the joiner changes lanes into it, and the platoon
renumbers."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from perl_sumo.experiments.cav_control import CavTraffic
from perl_sumo.platoons.joins import SLOT_TOL_M
from perl_sumo.scenario.sumo_block import CavConfig
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.command import SumoRun, sumo_args
from tests.test_cav_lanes import PLATOON, two_lane
from tests.test_cav_traffic import CONFIG, corridor

D_MIN_M = CONFIG.scenarios["corridor"].mpc.limits.d_min_m  # 15 m
SPACING_M = 20.0


def run(tmp_path: Path, joins: tuple[str, ...], beside_m: float):
    """p0, p1, p2 form on the left lane at ``SPACING_M``; once formed, CAV ``j`` is put in the
    right lane ``beside_m`` ahead of p1's front (negative: behind) at p1's speed. Returns the run,
    its events, and every step's (time, lane and x of the front of p0, p1, p2, j)."""
    cavs = CavConfig(vtypes=("rf",), catchup_dist_m=100.0, joins=joins)
    scenario = dataclasses.replace(
        corridor(cavs, 20.0, 60.0, two_lane(tmp_path)), spacing_m=SPACING_M
    )
    backend = SumoBackend()
    cav = CavTraffic(scenario, "mpc", CONFIG.errors["none"], 0, backend)
    backend.start(sumo_args(Path(scenario.sumo.sumocfg), 0.1, SumoRun(seed=0), None))
    vehicle = backend.api.vehicle
    added = None
    trace: list[tuple[float, dict[str, tuple[str, float]]]] = []
    try:
        for k in range(900):
            time_s = round(k * 0.1, 9)
            cav.step(time_s)
            roles = [cav.manager.role(v) for v in PLATOON]
            if added is None and roles == ["leader", "follower", "follower"]:
                added = time_s
                edge, pos = vehicle.getRoadID("p1"), vehicle.getLanePosition("p1")
                vehicle.add(
                    "j",
                    "through" if edge == "ab" else "second",
                    "rf",
                    departLane="0",
                    departPos=str(pos + beside_m),
                    departSpeed=str(vehicle.getSpeed("p1")),
                )
            if added is not None and "j" in vehicle.getIDList():
                ids = (*PLATOON, "j")
                trace.append(
                    (time_s, {v: (vehicle.getLaneID(v), vehicle.getPosition(v)[0]) for v in ids})
                )
            backend.step()
        cav.count_collisions()
    finally:
        backend.close()
    _, events = cav.tables()
    return cav, events, trace


def spacings(trace, order: list[str], lane_of: str) -> list[float]:
    """Every step's spacing (front to front) of consecutive vehicles of ``order`` that are both
    on lane index ``lane_of`` [m]."""
    out = []
    for _, at in trace:
        for a, b in itertools.pairwise(order):
            if at[a][0].endswith(lane_of) and at[b][0].endswith(lane_of):
                out.append(at[a][1] - at[b][1])
    return out


def test_a_middle_join_opens_the_gap_before_the_joiner_changes_lanes(tmp_path):
    cav, events, trace = run(tmp_path, ("tail", "middle"), -10.0)
    assert cav.counts["cav_collisions"] == 0
    kinds = list(zip(events.vehicle, events.kind, strict=True))
    start = kinds.index(("j", "join_middle"))
    assert kinds[start + 1] == ("p2", "open_gap")
    t_change = events.time_s[(events.vehicle == "j") & (events.kind == "lane_change")].iloc[0]
    t_open = events.time_s.iloc[start]
    spacing = {t: at["p1"][1] - at["p2"][1] for t, at in trace}
    before = [s for t, s in spacing.items() if t <= t_open]
    assert before[-1] == pytest.approx(SPACING_M, abs=1.5)  # the platoon's spacing at first
    # p2 fell back by one spacing more before j changed lanes (the gap opened, not cut into)
    assert spacing[round(t_change, 9)] >= 2 * SPACING_M - 2.0
    joined = events[(events.vehicle == "j") & (events.kind == "joined")]
    assert len(joined) == 1 and t_change < joined.time_s.iloc[0] <= t_change + 1.0
    assert cav.manager.platoons == {"cp0": ["p0", "p1", "j", "p2"]}
    # the joiner's step-log rows name the platoon it joins while it is joining
    steps, _ = cav.tables()
    joining = steps[(steps.vehicle_id == "j") & (steps.role == "joining")]
    assert len(joining) > 0 and set(joining.platoon_id) == {"cp0"}
    last = trace[-1][1]
    assert all(lane.endswith("_1") for lane, _ in last.values())
    assert last["p0"][1] > last["p1"][1] > last["j"][1] > last["p2"][1]
    # never closer than d_min on one lane, and closing to the policy's spacing around j
    after = [(t, at) for t, at in trace if t > t_change + 1.0]
    assert min(spacings(after, ["p0", "p1", "j", "p2"], "_1")) >= D_MIN_M
    assert min(spacings(trace, ["p0", "p1", "p2"], "_1")) >= D_MIN_M
    assert last["j"][1] - last["p2"][1] == pytest.approx(SPACING_M, abs=1.0)
    assert last["p1"][1] - last["j"][1] == pytest.approx(SPACING_M, abs=1.0)


def test_a_front_join_changes_lanes_ahead_of_the_leader_and_leads(tmp_path):
    cav, events, trace = run(tmp_path, ("tail", "front"), 2 * SPACING_M + 10.0)
    assert cav.counts["cav_collisions"] == 0
    kinds = list(zip(events.vehicle, events.kind, strict=True))
    assert ("j", "join_front") in kinds and ("j", "lane_change") in kinds
    t_change = events.time_s[(events.vehicle == "j") & (events.kind == "lane_change")].iloc[0]
    at = dict(trace)[round(t_change, 9)]
    assert at["j"][1] - at["p0"][1] == pytest.approx(SPACING_M, abs=1.0)  # in place, then
    assert t_change > events.time_s[events.kind == "join_front"].iloc[0] + 2.0  # (it fell back)
    (members,) = cav.manager.platoons.values()
    assert members == ["j", "p0", "p1", "p2"]
    last = trace[-1][1]
    assert all(lane.endswith("_1") for lane, _ in last.values())
    gaps = np.diff([-last[v][1] for v in members])
    assert gaps[1:] == pytest.approx([SPACING_M] * 2, abs=1.0)
    # j leads at the lane's speed limit, which caps p0 too: it keeps the spacing it was given
    assert SPACING_M - 0.5 <= gaps[0] <= SPACING_M + SLOT_TOL_M
    assert min(spacings(trace, ["j", "p0", "p1", "p2"], "_1")) >= D_MIN_M


def test_a_middle_join_is_off_unless_asked_for(tmp_path):
    _, events, _ = run(tmp_path, ("tail",), -10.0)
    assert not set(events.kind) & {"join_middle", "open_gap", "join_front"}
