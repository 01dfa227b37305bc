"""The SUMO plant: same trajectories as the point-mass plant, clean aborts, one SUMO at a time."""

import gzip
from pathlib import Path

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import numpy as np
import pytest
from sumo_helpers import sumo_plant_at

from perl_sumo.errors import PlantError, RouteEnd
from perl_sumo.experiments.runner import run
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.platoon.state import Collision
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import ERROR_PRESETS, LeaderConfig
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.sim.pointmass import PointMassPlant
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.plant import SumoPlant

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"
N, SPACING, DT, STEPS = 4, 20.0, 0.1, 150

# Tolerances of SUMO vs point mass, open loop (measured: p 1.8e-13 m, v and a identical).
# SUMO keeps the commanded speed as the double we send, so v (and a = g (u - v)) agree to the
# last bit; its ballistic update p += (v + (v_next - v) / 2) dt rounds differently from
# p + v dt + a dt^2 / 2, a few ulp of |p| <= 300 m (~6e-14 m) per step, accumulated over 150
# steps. The bounds leave a factor ~500 of margin.
P_TOL_M = 1e-10
V_TOL_MPS = 1e-12
A_TOL_MPS2 = 1e-11
# Closed loop (measured: p 3e-11 m, v 1e-10 m/s): the MPC is solved by OSQP to eps 1e-6, and the
# 1e-13 m differences in the measured state move its iterates; an extra or missing iteration
# moves u by up to ~1e-6 m/s, so the bound is that, not the open-loop rounding.
CLOSED_LOOP_TOL = 1e-6


@pytest.fixture(scope="module")
def s2_profile():
    cfg = LeaderConfig(profile="phases", speed_mps=15, phases=((2, 0), (5.5, -2), (5.5, 2), (2, 0)))
    return make_profile(cfg, 16.0)


@pytest.fixture
def plant(s2_profile):
    """A SUMO plant on the straight road, always closed afterwards."""
    plants = []

    def make(sumocfg=STRAIGHT, dynamics=None, **options):
        p = sumo_plant_at(sumocfg, s2_profile, N, SPACING, DT, dynamics or Dynamics(), **options)
        plants.append(p)
        return p

    yield make
    for p in plants:
        p.close()


def _commands(profile, t):
    """Open-loop commands: the leader's speed plus a different sinusoid per follower [m/s]."""
    return profile.state(np.array([t]))[1][0] + 1.5 * np.sin(0.7 * t + np.arange(N))


def _assert_same(a, b):
    assert a.time_s == pytest.approx(b.time_s, abs=1e-12)
    np.testing.assert_allclose(a.p, b.p, rtol=0, atol=P_TOL_M)
    np.testing.assert_allclose(a.v, b.v, rtol=0, atol=V_TOL_MPS)
    np.testing.assert_allclose(a.a, b.a, rtol=0, atol=A_TOL_MPS2)
    np.testing.assert_allclose(a.leader, b.leader, rtol=0, atol=P_TOL_M)


def test_open_loop_matches_point_mass(plant, s2_profile, tmp_path):
    sumo = plant(
        fcd_output=tmp_path / "fcd.xml", fcd_gzip=True, collision_output=tmp_path / "collisions.xml"
    )
    ref = PointMassPlant(s2_profile, N, SPACING, DT, Dynamics())
    _assert_same(sumo.reset(), ref.reset())
    for k in range(STEPS):
        u = _commands(s2_profile, k * DT)
        _assert_same(sumo.step(u), ref.step(u))
    assert sumo.timing["steps"] == STEPS
    assert (
        sumo.counters.collisions,
        sumo.counters.emergency_brakes,
        sumo.counters.emergency_stops,
    ) == (0, 0, 0)
    sumo.close()
    with gzip.open(tmp_path / "fcd.xml.gz", "rt") as f:
        fcd = f.read()
    assert '<timestep time="0.00">' in fcd and 'acceleration="' in fcd
    assert f'<timestep time="{STEPS * DT:.2f}">' in fcd  # SUMO's outputs carry the plant time
    assert (tmp_path / "collisions.xml").is_file()


def test_closed_loop_run_matches_point_mass():
    scenario = load_config(ROOT / "scenarios.yaml").scenario("paper-s2")
    plant = SumoPlant.from_scenario(scenario, sumocfg=STRAIGHT)
    sumo = run(scenario, "mpc", ERROR_PRESETS["affine"], seed=0, plant=plant)
    ref = run(scenario, "mpc", ERROR_PRESETS["affine"], seed=0)
    assert not plant.backend.running  # the runner closed it
    assert sumo.status == ref.status == "ok"
    assert len(sumo.steps) == len(ref.steps) == (scenario.steps + 1) * (scenario.followers + 1)
    for col in ("p_m", "v_mps"):
        np.testing.assert_allclose(sumo.steps[col], ref.steps[col], rtol=0, atol=CLOSED_LOOP_TOL)
    assert plant.counters.collisions == 0


def test_commands_are_not_clipped(s2_profile):
    """Speed mode 96: no cap by speed limit (36 m/s), maxSpeed (55.6), accel (3), decel (9)."""
    fast = Dynamics(tau_s=0.1)  # g = 10 1/s: big accelerations from modest command steps
    # 80 m apart: f1 gains ~29 m on the leader in these 5 steps and stays behind it
    sumo = sumo_plant_at(STRAIGHT, s2_profile, N, 80.0, DT, fast)
    model = VehicleModel(DT, fast)
    s = sumo.reset()
    p, v, a = s.p, s.v, s.a
    # v: 15 -> 15 -> 70 (+550 m/s^2) -> 125 -> 125 -> 100 (-250 m/s^2)
    for u in (70.0, 70.0, 70.0, 100.0, 100.0):
        s = sumo.step(np.full(N, u))
        p, v, a = model.step(p, v, a, np.full(N, u))
        np.testing.assert_allclose(s.v, v, rtol=0, atol=V_TOL_MPS)
        np.testing.assert_allclose(s.p, p, rtol=0, atol=P_TOL_M)
    np.testing.assert_array_equal(s.v, 100.0)
    assert sumo.counters.emergency_brakes == N  # the last step, -250 m/s^2 < -emergencyDecel (9)
    sumo.close()


def test_negative_speed_is_clipped_to_zero(plant):
    sumo = plant(dynamics=Dynamics(tau_s=0.1))
    s = sumo.reset()
    s = sumo.step(s.v)  # a_0 = 0: v stays 15, a_1 = 10 (u - v)
    s = sumo.step(np.full(N, -20.0))  # a_2 = -350 m/s^2 for the next step
    p_before = s.p.copy()
    s = sumo.step(np.full(N, 0.0))  # v_3 = 15 - 35 < 0: commanded 0
    np.testing.assert_array_equal(s.v, 0.0)
    np.testing.assert_allclose(s.p - p_before, 15.0 * DT / 2, atol=1e-9)  # ballistic stop


def test_collision_ends_the_run_by_gap_and_is_counted_by_sumo(plant, tmp_path):
    sumo = plant(dynamics=Dynamics(tau_s=0.1), collision_output=tmp_path / "collisions.xml")
    s = sumo.reset()
    # Hand-computed (g = 10/s, u = 60, leader at 15 m/s, 1.5 m per step): f1's a = 0, 450, 450,
    # 0 and v = 15, 15, 60, 105 give spacings 20, 17.75, 11.0, 2.0 m: the gap 2.0 - 5 m = -3 m
    # (front past the leader's rear) at t = 0.4 s ends the run.
    spacings = []
    with pytest.raises(Collision) as info:
        for _ in range(8):
            s = sumo.step(np.r_[60.0, s.v[1:]])
            spacings.append(s.spacing[0])
    np.testing.assert_allclose(spacings, [20.0, 17.75, 11.0], atol=1e-9)
    assert info.value.follower == 1 and info.value.time_s == pytest.approx(0.4)
    assert info.value.gap_m == pytest.approx(-3.0, abs=1e-9)
    assert sumo.counters.collisions == 1  # SUMO saw the same contact in the same step
    _, collider, victim = sumo.counters.collision_events[0]
    assert {collider, victim} == {"f1", "leader"}
    sumo.close()
    listed = (tmp_path / "collisions.xml").read_text().count("<collision ")
    assert listed == sumo.counters.collisions


def test_a_gap_below_min_gap_is_not_a_collision(plant):
    # f1 closes in to a 6.0 m spacing (gap 1.0 m, below its vType's minGap of 2.5 m) and falls
    # back: no contact, so SUMO registers no collision (--collision.mingap-factor 0, ours) and
    # the run goes on; SUMO's own default (the factor 1, given back through extra_args) would
    # have registered one for the same trajectory.
    counts = []
    for extra in ((), ("--collision.mingap-factor", "1")):
        sumo = plant(dynamics=Dynamics(tau_s=0.1), extra_args=extra)
        s, spacings = sumo.reset(), []
        for k in range(19):
            s = sumo.step(np.r_[25.0 if k < 13 else 15.0, s.v[1:]])
            spacings.append(s.spacing[0])
        assert min(spacings) == pytest.approx(6.0, abs=1e-9)
        counts.append(sumo.counters.collisions)
        sumo.close()
    assert counts == [0, 1]


def test_extra_args_replace_ours_and_teleport_ends_the_run(plant):
    sumo = plant(dynamics=Dynamics(tau_s=0.1), extra_args=("--collision.action", "teleport"))
    assert sumo.launch.sumo_args().count("--collision.action") == 1
    s = sumo.reset()
    with pytest.raises(PlantError, match=r"vehicle 'f1' left the simulation"):
        for _ in range(8):  # f1 runs into the leader and is teleported away
            s = sumo.step(np.r_[60.0, s.v[1:]])


class _Remover(SumoPlant):
    """Removes ``f2`` from SUMO before step ``at`` (as an incident or another tool could)."""

    at = 30

    def step(self, u):
        if self.platoon.k == self.at:
            self.backend.api.vehicle.remove("f2")
        return super().step(u)


def test_removed_vehicle_raises_plant_error(plant, s2_profile):
    sumo = plant()
    s = sumo.reset()
    for k in range(5):
        s = sumo.step(_commands(s2_profile, k * DT))
    sumo.backend.api.vehicle.remove("f2")
    with pytest.raises(PlantError, match=r"vehicle 'f2' left the simulation at t=0\.50 s"):
        sumo.step(s.v)


def test_removed_vehicle_aborts_run():
    scenario = load_config(ROOT / "scenarios.yaml").scenario("paper-s2")
    plant = _Remover.from_scenario(scenario, sumocfg=STRAIGHT)
    result = run(scenario, "mpc", ERROR_PRESETS["affine"], seed=0, plant=plant)
    assert result.status.startswith("aborted")
    assert "'f2'" in result.status
    assert not plant.backend.running
    rows = (_Remover.at + 1) * (scenario.followers + 1)  # t_0 .. t_30 were measured
    assert len(result.steps) == rows
    assert result.steps["time_s"].max() == pytest.approx(_Remover.at * scenario.dt_s)
    assert result.steps["p_m"].notna().all()


def test_the_leaders_arrival_at_road_end_raises_route_end(plant):
    sumo = plant(depart_pos_m=2990.0)  # 10 m before the end of the 3000 m road
    s = sumo.reset()
    with pytest.raises(RouteEnd, match=r"^the leader 'leader' arrived at the end of its route at"):
        for _ in range(20):
            s = sumo.step(s.v)


def test_bad_config_gives_one_line_plant_error(plant, tmp_path):
    with pytest.raises(PlantError, match=r"nope\.sumocfg") as err:
        plant(tmp_path / "nope.sumocfg").reset()
    assert "\n" not in str(err.value)
    not_a_cfg = STRAIGHT.with_name("straight.rou.xml")  # exists, but SUMO refuses it
    with pytest.raises(PlantError, match="SUMO did not start") as err:
        plant(not_a_cfg).reset()
    assert "\n" not in str(err.value)
    with pytest.raises(PlantError, match="nowhere") as err:
        plant(route="nowhere").reset()
    assert "\n" not in str(err.value)
    assert plant().reset().p[0] == -SPACING  # libsumo is usable again after every failure


def test_platoon_that_cannot_be_inserted_raises_plant_error(s2_profile):
    plant = sumo_plant_at(STRAIGHT, s2_profile, N, 3.0, DT, Dynamics())  # 3 m apart, 5 m long
    with pytest.raises(PlantError, match=r"SUMO did not insert vehicle 'f1'"):
        plant.reset()
    assert not plant.backend.running


def test_one_libsumo_simulation_at_a_time(plant):
    first, second = plant(), plant()
    first.reset()
    with pytest.raises(PlantError, match="another libsumo simulation"):
        second.reset()
    assert first.backend.running and not second.backend.running
    first.step(first.platoon.state.v)  # the first one is undisturbed
    first.close()
    first.close()  # idempotent
    assert second.reset().time_s == 0.0
    second.close()
    assert first.reset().time_s == 0.0  # a plant can be reset again after close


def test_traci_backend_matches_libsumo(plant, s2_profile, monkeypatch):
    """The gui path (TraCI over a socket), run with the plain ``sumo`` binary (no display)."""
    import sumolib

    monkeypatch.setattr(SumoBackend, "binary", lambda self: sumolib.checkBinary("sumo"))
    via_traci, via_libsumo = plant(gui=True), plant()
    a = via_traci.reset()
    states = [a]
    for k in range(20):
        states.append(via_traci.step(_commands(s2_profile, k * DT)))
    via_traci.close()
    b = via_libsumo.reset()
    for k, a in enumerate(states):
        if k:
            b = via_libsumo.step(_commands(s2_profile, (k - 1) * DT))
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.leader, b.leader)
