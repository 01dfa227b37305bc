"""The SUMO plant in traffic: a corridor run, the free leader, cut-ins, departure and take-over."""

import dataclasses
from pathlib import Path

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import numpy as np
import pytest
import sumolib
from sumo_helpers import sumo_plant_at

from perl_sumo.errors import PlantError
from perl_sumo.experiments.runner import run
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import ERROR_PRESETS, LeaderConfig
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.plant import SPEED_MODE, SumoPlant

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "sumo_scenarios"
STRAIGHT_NET = SCENARIOS / "straight" / "straight.net.xml"
STRAIGHT = SCENARIOS / "straight" / "straight.sumocfg"
CORRIDOR_NET = SCENARIOS / "corridor" / "corridor.net.xml"
N, SPACING, DT = 4, 20.0, 0.1


def _corridor_scenario(duration_s=60.0, leader=None, **sumo):
    """paper-s1 moved onto the corridor: inserted at 300 m on main_0 lane 0 after 30 s."""
    base = load_config(ROOT / "scenarios.yaml").scenario("paper-s1")
    block = SumoScenario(
        sumocfg="sumo_scenarios/corridor/corridor.sumocfg",
        depart_s=30.0,
        depart_pos_m=300.0,
        **sumo,
    )
    return dataclasses.replace(
        base,
        name="corridor",
        duration_s=duration_s,
        leader=leader or LeaderConfig(profile="sumo"),
        sumo=block,
    )


def _fcd_ids(path):
    """{vehicle id: first time} of an FCD file."""
    first = {}
    for step in sumolib.xml.parse_fast_nested(str(path), "timestep", ["time"], "vehicle", ["id"]):
        timestep, vehicle = step
        first.setdefault(vehicle.id, float(timestep.time))
    return first


def _fcd_cutins(path, ids, t0_s):
    """Cut-ins read from SUMO's own FCD output, independently of the plant: from ``t0_s`` on,
    the nearest vehicle ahead of each follower on its lane, when it is not of the platoon;
    ``(t - t0_s, vehicle, follower)`` each time such a pair starts."""
    steps: dict[float, dict[str, tuple[str, float]]] = {}
    fields = ["id", "pos", "lane"]  # in the order SUMO writes them
    for ts, v in sumolib.xml.parse_fast_nested(str(path), "timestep", ["time"], "vehicle", fields):
        if float(ts.time) >= t0_s - 1e-9:
            steps.setdefault(float(ts.time), {})[v.id] = (v.lane, float(v.pos))
    before, events = set(), []
    for t, where in sorted(steps.items()):
        now = set()
        for follower in ids[1:]:
            lane, pos = where[follower]
            ahead = [(p, vid) for vid, (ln, p) in where.items() if ln == lane and p > pos]
            if ahead and min(ahead)[1] not in ids:
                now.add((min(ahead)[1], follower))
        events += [(round(t - t0_s, 6), *pair) for pair in sorted(now - before)]
        before = now
    return events


def _platoon_collisions(path, ids):
    return [
        c for c in sumolib.xml.parse(str(path), "collision") if c.collider in ids or c.victim in ids
    ]


@pytest.fixture(scope="module")
def corridor_run(tmp_path_factory):
    """One mpc+q run of a free leader and 4 followers through the on-ramp merge (60 s)."""
    out = tmp_path_factory.mktemp("corridor")
    scenario = _corridor_scenario(fcd_gzip=True, fcd="all")
    outputs = SumoRun(fcd_output=out / "fcd.xml", collision_output=out / "collisions.xml")
    plant = SumoPlant.from_scenario(scenario, ROOT, outputs)
    result = run(scenario, "mpc+q", ERROR_PRESETS["affine"], seed=0, plant=plant)
    return scenario, plant, result, out


def test_corridor_run_outputs(corridor_run):
    scenario, plant, result, out = corridor_run
    assert result.status == "ok"
    assert not plant.backend.running
    assert result.steps["time_s"].max() == pytest.approx(scenario.duration_s)
    assert plant.t0_sumo_s >= scenario.sumo.depart_s  # inserted once the lane was clear
    # SUMO's FCD (gzipped) holds every platoon vehicle, from the time stamp of t_0
    assert plant.launch.fcd_path == out / "fcd.xml.gz"
    first = _fcd_ids(plant.launch.fcd_path)
    assert plant.ids == ["leader", "f1", "f2", "f3", "f4"]
    assert {vid: first[vid] for vid in plant.ids} == dict.fromkeys(plant.ids, plant.t0_sumo_s)
    assert len(first) > 50  # and the background traffic
    # the collision count is SUMO's own collision output for the platoon
    listed = _platoon_collisions(out / "collisions.xml", set(plant.ids))
    assert plant.counters.collisions == len(listed)
    assert [(round(float(c.time) - plant.t0_sumo_s, 6), c.collider, c.victim) for c in listed] == [
        (round(t, 6), a, b) for t, a, b in plant.counters.collision_events
    ]
    # the on-ramp merge cuts into the platoon (seeded: SUMO --seed 0): the plant counts exactly
    # the cut-ins that SUMO's own FCD output shows (one: ramp_car.9 ahead of f4 at t = 30.2 s)
    fcd_cutins = _fcd_cutins(plant.launch.fcd_path, plant.ids, plant.t0_sumo_s)
    assert len(fcd_cutins) >= 1
    assert [(round(t, 6), a, b) for t, a, b in plant.counters.cutin_events] == fcd_cutins
    assert plant.counters.cutins == len(fcd_cutins)


def test_free_leader_references_follow_the_measured_leader(corridor_run):
    _, plant, result, _ = corridor_run
    assert plant.platoon.free_leader
    steps = result.steps
    lead = steps[steps.vehicle == 0].set_index("time_s")
    assert lead["v_mps"].max() - lead["v_mps"].min() > 1.0  # it drives in traffic
    for i in range(1, N + 1):
        f = steps[steps.vehicle == i].set_index("time_s")
        np.testing.assert_allclose(f["p_ref_m"], lead["p_m"] - i * SPACING, atol=1e-9)
        np.testing.assert_allclose(f["v_ref_mps"], lead["v_mps"], atol=1e-9)


def test_free_leader_is_not_commanded():
    """On the empty straight road a free leader keeps its desired speed (the 36 m/s limit)."""
    plant = sumo_plant_at(STRAIGHT, None, N, SPACING, DT, Dynamics())
    model = VehicleModel(DT, Dynamics())
    with plant:
        s = plant.reset()
        api = plant.backend.api
        assert s.leader[1] == s.v[0] == pytest.approx(36.0)  # everyone at the desired speed
        assert api.vehicle.getSpeedMode("leader") != SPEED_MODE
        assert api.vehicle.getSpeedMode("f1") == SPEED_MODE
        p, v, a = s.p, s.v, s.a
        for _ in range(30):
            u = np.full(N, 30.0)
            s = plant.step(u)
            p, v, a = model.step(p, v, a, u)
            np.testing.assert_allclose(s.v, v, atol=1e-9)  # followers controlled
        assert s.leader[1] == pytest.approx(36.0)
        assert s.leader[2] == api.vehicle.getAcceleration("leader") == pytest.approx(0.0)
        assert s.leader[0] == pytest.approx(36.0 * 30 * DT, abs=1e-6)
        assert np.isnan(s.ahead).all()


class _CutIn(SumoPlant):
    """Moves vehicle ``x`` from lane 1 into the gap between f1 and f2 (lane 0) before step
    ``at``, and removes it before step ``until``."""

    at, until = 3, 8

    def step(self, u):
        api = self.backend.api
        if self.platoon.k == self.at:
            # SUMO's ballistic update (always on) moves x by (v_x + v_f2') dt / 2 and f2 by
            # (v_f2 + v_f2') dt / 2 in the step: their gap changes by (v_x - v_f2) dt / 2
            self.closing_m = (api.vehicle.getSpeed("x") - api.vehicle.getSpeed("f2")) * DT / 2
            lane, f1 = api.vehicle.getLaneID("f1"), api.vehicle.getLanePosition("f1")
            api.vehicle.moveTo("x", lane, f1 - 10.0)  # front 10 m behind f1's, 10 m ahead of f2
            api.vehicle.setSpeedMode("x", SPEED_MODE)
            api.vehicle.setLaneChangeMode("x", 0)
        if self.at <= self.platoon.k < self.until:
            api.vehicle.setSpeed("x", float(self.platoon.state.v[1]))  # keep pace with f2
        if self.platoon.k == self.until:
            api.vehicle.remove("x")
        return super().step(u)


def test_cut_in_fills_ahead_until_it_leaves(tmp_path):
    # the corridor's network without its traffic. (On a single lane, moveTo backwards on the
    # same lane leaves SUMO's lane order stale: getLeader would not see the moved vehicle.)
    cfg = _config(tmp_path, CORRIDOR_NET, "main_0 main_accel main_1 main_decel main_2", "")
    profile = make_profile(LeaderConfig(profile="constant", speed_mps=15.0), 10.0)
    plant = sumo_plant_at(cfg, profile, N, SPACING, DT, Dynamics(), cls=_CutIn)
    assert not plant.capabilities.traffic
    with plant:
        s = plant.reset()
        api = plant.backend.api
        api.vehicle.add(
            "x", "platoon_route", depart="now", departLane="1", departPos="150", departSpeed="15"
        )
        seen = []
        for k in range(12):
            s = plant.step(s.v + s.a * DT)
            rows = ~np.isnan(s.ahead).all(axis=1)
            seen.append(rows.tolist())
            if k == plant.at:  # measured right after the cut-in
                pos = api.vehicle.getLanePosition
                front = s.p[1] + pos("x") - pos("f2")  # x's front in the platoon coordinate
                np.testing.assert_allclose(
                    s.ahead[1], [front, api.vehicle.getSpeed("x"), api.vehicle.getAcceleration("x")]
                )
                # moved 10 m ahead of f2's front (f2's minGap + SUMO's gap + x's length), then
                # one ballistic step of both
                assert s.ahead[1, 0] == pytest.approx(s.p[1] + 10.0 + plant.closing_m, abs=1e-9)
        assert seen[: plant.at] == [[False] * N] * plant.at
        assert seen[plant.at : plant.until] == [[False, True, False, False]] * (
            plant.until - plant.at
        )
        assert seen[plant.until :] == [[False] * N] * (12 - plant.until)
        assert plant.counters.cutins == 1
        assert plant.counters.cutin_events == [(pytest.approx((plant.at + 1) * DT), "x", "f2")]


def _config(tmp_path, net, edges, vehicles):
    """A configuration on ``net`` whose route file holds ``platoon_route`` and ``vehicles``."""
    (tmp_path / "take.rou.xml").write_text(
        '<routes>\n  <vType id="car" length="5" minGap="2.5" sigma="0" accel="2.6" decel="4.5"/>\n'
        '  <vType id="cav" length="5" minGap="2.5" sigma="0" accel="3" decel="5"/>\n'
        '  <vType id="slow" length="5" minGap="2.5" sigma="0" decel="4.5" maxSpeed="10"/>\n'
        '  <vType id="stay" length="5" minGap="2.5" sigma="0" lcStrategic="-1" lcKeepRight="0"'
        ' lcSpeedGain="0"/>\n'
        f'  <route id="platoon_route" edges="{edges}"/>\n' + vehicles + "</routes>\n"
    )
    cfg = tmp_path / "take.sumocfg"
    cfg.write_text(
        f'<configuration><input><net-file value="{net}"/>'
        f'<route-files value="take.rou.xml"/></input></configuration>'
    )
    return cfg


def _straight_cfg(tmp_path, vehicles):
    return _config(tmp_path, STRAIGHT_NET, "road", vehicles)


def _vehicles(ids_and_departs, speed=15.0, vtype="car"):
    return "".join(
        f'  <vehicle id="{vid}" type="{vtype}" route="platoon_route" depart="{t}" '
        f'departSpeed="{speed}"/>\n'
        for vid, t in ids_and_departs
    )


def test_take_over_by_prefix(tmp_path):
    # lead first, then p.0 .. p.3 one every 2 s: ~30 m apart at 15 m/s ("other" behind them)
    order = [("lead", 0), ("p.0", 2), ("p.1", 4), ("p.2", 6), ("p.3", 8), ("other", 9), ("p.4", 10)]
    cfg = _straight_cfg(tmp_path, _vehicles(order))
    scenario = load_config(ROOT / "scenarios.yaml").scenario("paper-s1")
    scenario = dataclasses.replace(
        scenario,
        sumo=SumoScenario(  # the leader departed first and sped up: 67 m ahead of p.0 at 8 s
            sumocfg=cfg.name,
            leader="lead",
            follower_prefix="p.",
            depart_s=1.0,
            gap_tolerance_m=100.0,
        ),
    )
    plant = SumoPlant.from_scenario(scenario, tmp_path)
    assert plant.capabilities.traffic
    with plant:
        s = plant.reset()
        api = plant.backend.api
        assert plant.ids == ["lead", "p.0", "p.1", "p.2", "p.3"]
        assert plant.t0_sumo_s == pytest.approx(8.0)  # p.3 departed in the step at 8.0
        assert s.time_s == 0.0 and s.leader[0] == 0.0
        lanepos = [api.vehicle.getLanePosition(vid) for vid in plant.ids]
        np.testing.assert_allclose(s.p, np.array(lanepos[1:]) - lanepos[0], atol=1e-9)
        assert np.all(np.diff(np.r_[0.0, s.p]) < 0)  # front to back
        np.testing.assert_allclose(s.a, [api.vehicle.getAcceleration(v) for v in plant.ids[1:]])
        assert np.isnan(s.ahead).all()  # formed: no other vehicle inside
        assert plant.plant_info["formation_wait_s"] == 0.0
        assert [api.vehicle.getSpeedMode(v) == SPEED_MODE for v in plant.ids] == [True] * (
            N + 1
        )  # the scripted leader too
        s = plant.step(np.full(N, 16.0))
        assert s.leader[1] == pytest.approx(15.0)  # commanded its profile
    free = sumo_plant_at(
        cfg,
        None,
        N,
        SPACING,
        DT,
        Dynamics(),
        leader="lead",
        follower_prefix="p.",
        gap_tolerance_m=1e3,
    )
    with free:
        s = free.reset()
        api = free.backend.api
        assert api.vehicle.getSpeedMode("lead") != SPEED_MODE
        assert api.vehicle.getLaneChangeMode("lead") == 0
        s = free.step(np.full(N, 16.0))
        assert s.leader[2] == api.vehicle.getAcceleration("lead") > 0  # speeding up to 36 m/s


def test_take_over_by_vtype(tmp_path):
    # v0 (car) leads; v1, v3, v4, v5 (cav) one every 2 s; v2 (car) behind; v6 (cav) too late
    types = "car cav car cav cav cav cav".split()
    departs = [0, 2, 9, 3, 5, 7, 10]
    cfg = _straight_cfg(
        tmp_path,
        "".join(
            _vehicles([(f"v{j}", t)], vtype=vt)
            for t, j, vt in sorted(zip(departs, range(7), types, strict=True))
        ),
    )
    scenario = load_config(ROOT / "scenarios.yaml").scenario("paper-s1")
    scenario = dataclasses.replace(
        scenario,
        sumo=SumoScenario(
            sumocfg=cfg.name, leader="v0", follower_vtype="cav", depart_s=1.0, gap_tolerance_m=1e3
        ),
    )
    plant = SumoPlant.from_scenario(scenario, tmp_path)
    assert plant.sumo.follower_vtype == "cav"
    with plant:
        s = plant.reset()
        api = plant.backend.api
        assert plant.ids == ["v0", "v1", "v3", "v4", "v5"]
        assert plant.t0_sumo_s == pytest.approx(7.0)  # v5 departed in the step at 7.0
        lanepos = [api.vehicle.getLanePosition(vid) for vid in plant.ids]
        np.testing.assert_allclose(s.p, np.array(lanepos[1:]) - lanepos[0], atol=1e-9)
        assert [api.vehicle.getSpeedMode(v) == SPEED_MODE for v in plant.ids] == [True] * (N + 1)
    with pytest.raises(
        ValueError,
        match=r"^give one of followers, follower_prefix, "
        r"follower_vtype$",
    ):
        sumo_plant_at(
            cfg,
            None,
            N,
            SPACING,
            DT,
            Dynamics(),
            leader="v0",
            follower_prefix="v",
            follower_vtype="cav",
        )


def test_take_over_errors(tmp_path):
    cfg = _straight_cfg(tmp_path, _vehicles([("lead", 0), ("a", 2), ("b", 4)]))
    profile = make_profile(LeaderConfig(), 10.0)

    def plant(**options):
        return sumo_plant_at(
            cfg,
            profile,
            2,
            SPACING,
            DT,
            Dynamics(),
            leader="lead",
            wait_timeout_s=20.0,
            **options,
        )

    with pytest.raises(PlantError, match=r"waiting for vehicle 'ghost' to depart") as err:
        plant(followers=("a", "ghost")).reset()
    assert "\n" not in str(err.value)
    with pytest.raises(PlantError, match=r"^platoon did not form \(follower 'a' is not behind 'b'"):
        plant(followers=("b", "a"), formation_timeout_s=5.0).reset()
    lanes = _config(
        tmp_path,
        CORRIDOR_NET,
        "main_0 main_accel main_1",
        "".join(
            f'  <vehicle id="{vid}" type="stay" route="platoon_route" depart="{t}" '
            f'departLane="{lane}" departSpeed="15"/>\n'
            for vid, t, lane in (("lead", 0, 0), ("a", 1, 1), ("b", 2, 0))
        ),
    )
    with pytest.raises(
        PlantError,
        match=r"^platoon did not form \(follower 'a' \(lane 'main_0_1'\) is not on the lane "
        r"of its predecessor 'lead' \('main_0_0'\)",
    ):
        sumo_plant_at(
            lanes,
            profile,
            2,
            SPACING,
            DT,
            Dynamics(),
            leader="lead",
            followers=("a", "b"),
            formation_timeout_s=5.0,
        ).reset()
    cfg = _straight_cfg(tmp_path, _vehicles([("lead", 0), ("q1", 2), ("b", 4)]))
    with pytest.raises(PlantError, match=r"waiting for 1 more vehicle\(s\) with id prefix 'q'"):
        plant(follower_prefix="q").reset()
    cfg = _straight_cfg(
        tmp_path,
        _vehicles([("lead", 0)]) + _vehicles([("q1", 2)], vtype="cav") + _vehicles([("b", 4)]),
    )
    with pytest.raises(
        PlantError,
        match=r"waiting for 1 more vehicle\(s\) of vType 'cav' to "
        r"depart",
    ):
        plant(follower_vtype="cav").reset()


def test_depart_time_and_lane_room(tmp_path):
    """Inserted at depart_s; a vehicle on the stretch delays the insertion until it has left."""
    cfg = _straight_cfg(tmp_path, _vehicles([("slow", 0)], speed=10.0, vtype="slow"))
    profile = make_profile(LeaderConfig(profile="constant", speed_mps=15.0), 10.0)
    # slow (10 m/s) covers the platoon's stretch [5, 90] m until ~9 s; then the leader
    # (15 m/s, tau = dt at insertion, decel 5) needs 1.5 + 22.5 - 10 = 14 m + minGap + 1 m
    plant = sumo_plant_at(cfg, profile, N, SPACING, DT, Dynamics(), depart_s=2.0)
    with plant:
        s = plant.reset()
        api = plant.backend.api
        rear = api.vehicle.getLanePosition("slow") - 5.0
        front = api.vehicle.getLanePosition("leader")
        assert front == pytest.approx(plant.platoon.placement.insertion.depart_pos_m) == 90.0
        # the first step with room (checked before the insertion step, in which slow drove 1 m)
        assert 17.5 + 1.0 <= rear - front < 17.5 + 2.0
        assert plant.t0_sumo_s > 9.0
        assert s.time_s == 0.0 and s.p[0] == -SPACING  # plant time counts from insertion
    empty = sumo_plant_at(STRAIGHT, profile, N, SPACING, DT, Dynamics(), depart_s=2.5)
    with empty:
        empty.reset()
        assert empty.t0_sumo_s == pytest.approx(2.5)
        assert empty.backend.api.simulation.getTime() == pytest.approx(2.6)
