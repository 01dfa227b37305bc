"""A platoon changes lanes as a unit (SUMO 1.28 through libsumo, on the straight two-lane road
of tests/data/two_lane): its leader changes lanes, a vehicle beside its followers takes their
gaps in the target lane; they wait, and change together once it has dropped back, or the
platoon splits when it stays."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from perl_sumo.experiments.cav_control import CavTraffic
from perl_sumo.scenario.sumo_block import CavConfig
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.command import SumoRun, sumo_args
from tests.test_cav_traffic import CONFIG, corridor

NET = Path(__file__).resolve().parent / "data" / "two_lane" / "tl.net.xml"
ROUTES = """<routes>
  <vType id="rf" vClass="passenger" length="5.00" minGap="2.50" accel="3.00" decel="5.00"
         emergencyDecel="9.00" sigma="0" speedFactor="1" speedDev="0"/>
  <vType id="car" vClass="passenger" length="5.00" minGap="2.50" sigma="0" speedDev="0"/>
  <route id="through" edges="ab bc"/>
  <route id="second" edges="bc"/>
{vehicles}
</routes>
"""
PLATOON = ("p0", "p1", "p2")


def two_lane(tmp_path: Path) -> Path:
    vehicles = "\n".join(
        f'  <vehicle id="{vid}" type="rf" route="through" depart="{20 + i}" departLane="1" '
        f'departSpeed="25"/>'
        for i, vid in enumerate(PLATOON)
    )
    (tmp_path / "tl.rou.xml").write_text(ROUTES.format(vehicles=vehicles))
    cfg = tmp_path / "tl.sumocfg"
    cfg.write_text(
        f"""<configuration><input><net-file value="{NET}"/>
        <route-files value="tl.rou.xml"/></input>
        <processing><step-method.ballistic value="true"/><time-to-teleport value="-1"/>
        </processing></configuration>"""
    )
    return cfg


def run(tmp_path: Path, release_after_s: float | None):
    """p0, p1, p2 form on the left lane; once formed, a car is put beside p1 in the right lane
    at the platoon's speed, and 1 s later p0 is told to change to the right lane;
    ``release_after_s`` after that (None: never) the car slows down by 8 m/s and drops back."""
    cavs = CavConfig(vtypes=("rf",), catchup_dist_m=100.0, lane_change_wait_s=10.0)
    scenario = corridor(cavs, 20.0, 60.0, two_lane(tmp_path))
    scenario = dataclasses.replace(scenario, spacing_m=20.0)
    backend = SumoBackend()
    cav = CavTraffic(scenario, "mpc", CONFIG.errors["none"], 0, backend)
    backend.start(sumo_args(Path(scenario.sumo.sumocfg), 0.1, SumoRun(seed=0), None))
    vehicle = backend.api.vehicle
    formed = forced = released = None
    lanes: dict[float, dict[str, str]] = {}
    positions: dict[float, list[float]] = {}  # p0, p1, p2's positions along the road [m]
    try:
        for k in range(800):
            time_s = round(k * 0.1, 9)
            cav.step(time_s)
            roles = [cav.manager.role(v) for v in PLATOON]
            if formed is None and roles == ["leader", "follower", "follower"]:
                formed = time_s  # a car beside p1 in the right lane, at the platoon's speed
                edge, pos = vehicle.getRoadID("p1"), vehicle.getLanePosition("p1")
                speed = vehicle.getSpeed("p1")
                route = "through" if edge == "ab" else "second"
                vehicle.add(
                    "car",
                    route,
                    "car",
                    departLane="0",
                    departPos=str(pos),
                    departSpeed=str(speed),
                )
                vehicle.setSpeed("car", speed)
            if forced is None and formed is not None and time_s >= formed + 1.0:
                forced = time_s  # the leader changes to the right lane
                vehicle.changeLane("p0", 0, 5.0)
            if (
                forced is not None
                and released is None
                and release_after_s is not None
                and time_s >= forced + release_after_s
            ):
                released = time_s
                vehicle.setSpeed("car", vehicle.getSpeed("car") - 8.0)
            if forced is not None:
                lanes[time_s] = {v: vehicle.getLaneID(v) for v in PLATOON}
                positions[time_s] = [vehicle.getDistance(v) for v in PLATOON]
            backend.step()
        cav.count_collisions()
    finally:
        backend.close()
    assert forced is not None
    _, events = cav.tables()
    return cav, events, forced, released, lanes, positions


def test_a_blocked_lane_change_waits_then_the_whole_platoon_changes(tmp_path):
    cav, events, forced, released, lanes, positions = run(tmp_path, 2.0)
    assert cav.counts["cav_collisions"] == 0
    wait = events[events.kind == "lane_change_wait"]
    assert len(wait) == 1 and wait.vehicle.iloc[0] == "p1"
    assert forced < wait.time_s.iloc[0] <= forced + 1.0  # as soon as p0 is in the right lane
    change = events[events.kind == "lane_change"]
    assert sorted(change.vehicle) == ["p1", "p2"] and change.time_s.nunique() == 1
    t_change = change.time_s.iloc[0]
    assert released < t_change < released + 8.0  # only once the car has dropped back
    assert events[(events.kind == "split")].empty  # one platoon throughout
    within = [t for t in lanes if t_change <= t <= t_change + 1.0]
    assert all(lane.endswith("_0") for lane in lanes[within[-1]].values())
    assert all(lane.endswith("_1") for v, lane in lanes[t_change - 0.1].items() if v != "p0")
    assert len(cav.manager.platoons) == 1
    assert next(iter(cav.manager.platoons.values())) == list(PLATOON)
    last = max(lanes)  # in order on the target lane, at least d_min apart
    ahead, behind = positions[last][:-1], positions[last][1:]
    assert all(a - b >= 5.0 + 2.0 for a, b in zip(ahead, behind, strict=True))


def test_a_lane_change_blocked_for_longer_than_the_wait_splits_the_platoon(tmp_path):
    cav, events, _, _, lanes, _ = run(tmp_path, None)
    assert cav.counts["cav_collisions"] == 0
    split = events[(events.kind == "split") & (events.reason == "lane_change")]
    assert list(split.vehicle) == ["p1"]  # the first blocked follower and the one behind it
    waited = split.time_s.iloc[0] - events[events.kind == "lane_change_wait"].time_s.iloc[0]
    assert waited == pytest.approx(10.0, abs=0.15)
    assert events[events.kind == "lane_change"].empty
    after = [t for t in lanes if t > split.time_s.iloc[0]]
    assert lanes[after[0]]["p1"].endswith("_1") and lanes[after[0]]["p2"].endswith("_1")
