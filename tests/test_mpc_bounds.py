"""The MPC plans within the vehicles' limits on a plant with vehicle limits: per-follower
acceleration bounds from the vehicles, and the braking margin on the spacing, against
hand-computed values and on held-out point-mass runs (hard leader braking, a truck)."""

import dataclasses
import functools
import json

import numpy as np
import pytest

from perl_sumo import run
from perl_sumo.control.mpc import PlatoonMPC
from perl_sumo.control.qp import PlatoonQP
from perl_sumo.experiments import runner
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.loop_settings import CommsConfig, FollowerVehicle, LinkConfig, VehicleLimits
from perl_sumo.scenario.mpc_bounds import mpc_bounds
from perl_sumo.scenario.schema import ERROR_PRESETS, ErrorModel, LeaderConfig, Scenario
from perl_sumo.scenario.settings import Limits, MPCConfig

ON = VehicleLimits(enabled=True, a_max_mps2=2.6, decel_mps2=4.5, emergency_decel_mps2=9.0)
TRUCK = dict(tau_s=1.0, mpc_tau_s=1.0, length_m=12.0, a_max_mps2=1.0, decel_mps2=3.5)
TRUCK_EMERGENCY = 6.0
D_MIN = Limits().d_min_m  # 15 m
TOL = 1e-6


def _hard_braking(v0=15.0, duration_s=None, **kw) -> Scenario:
    """The leader cruises 2 s at v0, brakes at the -9 m/s^2 emergency limit to standstill and
    stands: 4 followers 20 m apart, every vehicle's limits on."""
    t_brake = v0 / 9.0
    leader = LeaderConfig(
        profile="phases", speed_mps=v0, phases=((2.0, 0.0), (t_brake, -9.0), (10.0, 0.0))
    )
    return Scenario(
        name="hard-braking",
        duration_s=round(2.0 + t_brake + 3.0) if duration_s is None else duration_s,
        followers=4,
        spacing_m=20.0,
        leader=leader,
        vehicle_limits=ON,
        **kw,
    )


def _truck(follower: int) -> FollowerVehicle:
    return FollowerVehicle(follower=follower, emergency_decel_mps2=TRUCK_EMERGENCY, **TRUCK)


def test_the_mpc_bounds_come_from_each_vehicle_and_the_margin_by_hand():
    s = _hard_braking(vehicles=(_truck(2),))
    b = mpc_bounds(s)
    assert b is not None
    np.testing.assert_array_equal(b.a_max_mps2, [2.6, 1.0, 2.6, 2.6])
    np.testing.assert_array_equal(b.a_min_mps2, [-4.5, -3.5, -4.5, -4.5])
    np.testing.assert_array_equal(b.a_emergency_mps2, [-9.0, -6.0, -9.0, -9.0])
    # t_r = one step; the truck (b 6) behind a car (b 9): (1/6 - 1/9) / 2 = 1/36 s^2/m; the car
    # behind the truck brakes harder than it: no braking term.
    assert b.reaction_s == pytest.approx(0.1)
    np.testing.assert_allclose(b.braking_s2pm, [0.0, 1.0 / 36.0, 0.0, 0.0])
    # at 15 m/s: 1.5 m for every follower, plus 225/36 = 6.25 m for the truck
    np.testing.assert_allclose(
        b.margin_m(np.full((1, 4), 15.0), np.arange(4)), [[1.5, 7.75, 1.5, 1.5]]
    )
    # delays add to t_r: 0.2 s on each link is 2 + 2 steps more
    link = LinkConfig(delay_s=0.2)
    delayed = mpc_bounds(_hard_braking(comms=CommsConfig(uplink=link, downlink=link)))
    assert delayed is not None and delayed.reaction_s == pytest.approx(0.5)


def test_keys_the_user_sets_win_and_the_paper_plant_has_no_bounds():
    mpc = MPCConfig(limits=Limits(a_min_mps2=-3.0))
    b = mpc_bounds(dataclasses.replace(_hard_braking(vehicles=(_truck(2),)), mpc=mpc))
    assert b is not None
    np.testing.assert_array_equal(b.a_min_mps2, [-3.0] * 4)
    np.testing.assert_array_equal(b.a_max_mps2, [2.6, 1.0, 2.6, 2.6])  # left to the vehicles
    # a value beyond a vehicle's physics is planned at its physics
    mpc = MPCConfig(limits=Limits(a_max_mps2=5.0, a_min_mps2=-8.0, a_emergency_mps2=-12.0))
    b = mpc_bounds(dataclasses.replace(_hard_braking(vehicles=(_truck(2),)), mpc=mpc))
    assert b is not None
    np.testing.assert_array_equal(b.a_max_mps2, [2.6, 1.0, 2.6, 2.6])
    np.testing.assert_array_equal(b.a_min_mps2, [-8.0, -6.0, -8.0, -8.0])
    np.testing.assert_array_equal(b.a_emergency_mps2, [-9.0, -6.0, -9.0, -9.0])
    off = MPCConfig(limits=Limits(braking_margin=False))
    b = mpc_bounds(dataclasses.replace(_hard_braking(), mpc=off))
    assert b is not None and not b.has_margin
    assert mpc_bounds(Scenario(name="paper")) is None  # limits off: (20)-(22) as in the paper


def _ref(N: int, spacing_m: float, v_mps: float, lead_p: float = 100.0) -> np.ndarray:
    """References (N, 3, 4): followers ``spacing_m`` apart behind the leader at ``lead_p``."""
    ref = np.zeros((N, 3, 4))
    ref[:, 0] = lead_p - spacing_m * np.arange(1, 5)
    ref[:, 1] = v_mps
    return ref


def test_the_rows_take_each_followers_bounds_and_the_margin_at_the_references():
    s = _hard_braking(vehicles=(_truck(2),))
    cfg, b = s.mpc, mpc_bounds(s)
    qp = PlatoonQP(cfg, VehicleModel(0.1, cfg.model), 4, bounds=b)
    N = cfg.horizon
    lead = np.full(N, 100.0)
    lo, hi = qp.bounds_at(lead, None, _ref(N, 40.0, 15.0))
    kind, who = qp.row_kind, qp.row_follower
    acc = kind == "accel"
    # the QP's acceleration bounds are each vehicle's: accel, -decel (hard), -emergencyDecel
    np.testing.assert_array_equal(lo[acc], np.array([-4.5, -3.5, -4.5, -4.5])[who[acc]])
    np.testing.assert_array_equal(hi[acc], np.array([2.6, 1.0, 2.6, 2.6])[who[acc]])
    soft = qp.soft_lo(lo)
    np.testing.assert_allclose(soft[acc], np.array([-9.0, -6.0, -9.0, -9.0])[who[acc]])
    sp, lead_row = kind == "spacing", np.where(who[kind == "spacing"] == 0, 100.0, 0.0)
    # 40 m apart: d_min plus the margins by hand (1.5 m, the truck 7.75 m); d_max 30 kept
    want = D_MIN + np.array([1.5, 7.75, 1.5, 1.5])[who[sp]]
    np.testing.assert_allclose(lo[sp], want - lead_row)
    np.testing.assert_allclose(hi[sp], 30.0 - lead_row)
    # 20 m apart: the truck's margin stops at its reference spacing (20 m, not 22.75 m)
    lo, _ = qp.bounds_at(lead, None, _ref(N, 20.0, 15.0))
    np.testing.assert_allclose(lo[sp], np.array([16.5, 20.0, 16.5, 16.5])[who[sp]] - lead_row)
    # 60 m apart at 30 m/s: the truck's 15 + 3 + 900/36 = 43 m passes d_max, which rises to it
    lo, hi = qp.bounds_at(lead, None, _ref(N, 60.0, 30.0))
    np.testing.assert_allclose(lo[sp], np.array([18.0, 43.0, 18.0, 18.0])[who[sp]] - lead_row)
    np.testing.assert_allclose(hi[sp], np.array([30.0, 43.0, 30.0, 30.0])[who[sp]] - lead_row)
    with pytest.raises(ValueError, match="ref"):
        qp.bounds_at(lead, None)


def test_the_runner_gives_the_mpc_the_vehicles_bounds_and_the_paper_its_own():
    qps: list = []
    s = _hard_braking(vehicles=(_truck(2),), duration_s=0.5)
    none = ERROR_PRESETS["none"]
    runner.run(s, "mpc", none, mpc_factory=functools.partial(PlatoonMPC, record=qps))
    lo, hi = qps[0].step.bounds
    qp = qps[0].step.qp
    acc = qp.row_kind == "accel"
    np.testing.assert_array_equal(lo[acc], np.array([-4.5, -3.5, -4.5, -4.5])[qp.row_follower[acc]])
    np.testing.assert_array_equal(hi[acc], np.array([2.6, 1.0, 2.6, 2.6])[qp.row_follower[acc]])
    paper: list = []
    p = Scenario(name="p", duration_s=0.5)
    runner.run(p, "mpc", none, mpc_factory=functools.partial(PlatoonMPC, record=paper))
    lo, hi = paper[0].step.bounds
    acc = paper[0].step.qp.row_kind == "accel"
    assert set(lo[acc]) == {-5.0} and set(hi[acc]) == {3.0}  # the paper's (22)
    assert paper[0].step.qp.margin is None


def _steps(s: Scenario, controller: str, error: ErrorModel = ERROR_PRESETS["none"], seed=0):
    """The followers' steps of a run that must end ok, and its record's metrics."""
    result = run(s, controller, error, seed=seed)
    assert result.status == "ok", result.message
    return result.steps[result.steps.vehicle > 0], result.metrics


@pytest.mark.parametrize("controller", ["mpc", "mpc+q"])
def test_a_leader_braking_harder_than_the_comfortable_decel_is_followed_within_it(controller):
    # the leader brakes at -5 m/s^2 from 20 m/s to standstill; the followers' decel is 4.5
    # (main, planning at the paper's -5: a = -5.00, spacing 19.99 / 19.74 m)
    phases = ((3.0, 0.0), (4.0, -5.0), (4.0, 0.0))
    s = Scenario(
        name="brake-5",
        duration_s=11.0,
        spacing_m=20.0,
        leader=LeaderConfig(profile="phases", speed_mps=20.0, phases=phases),
        vehicle_limits=ON,
    )
    steps, _ = _steps(s, controller)
    assert steps.a_mps2.min() >= -ON.decel_mps2 - TOL, steps.a_mps2.min()
    assert steps.spacing_m.min() >= D_MIN, steps.spacing_m.min()  # 17.10 / 16.88 m
    assert not steps.limited.any()  # planned within the limits: the plant never cut a command


@pytest.mark.parametrize("delay", [1, 2])
def test_emergency_braking_of_the_leader_with_link_delays_keeps_d_min_and_says_soft(delay):
    # the leader brakes at -9 m/s^2, beyond every follower's hard -4.5: the hard QP is
    # infeasible, the soft QP brakes to the emergency deceleration and the step log says so
    # (main: M+Q's spacing fell to 14.02 m with 0.1 s delays, 12.79 m with 0.2 s)
    link = LinkConfig(delay_steps=delay)
    steps, metrics = _steps(_hard_braking(comms=CommsConfig(uplink=link, downlink=link)), "mpc+q")
    assert steps.spacing_m.min() >= D_MIN, steps.spacing_m.min()  # 17.68 / 16.50 m
    soft = steps[steps.vehicle == 1].solver_status == "soft"
    assert metrics["soft_steps"] == soft.sum() > 0
    assert steps.a_mps2.min() >= -ON.emergency_decel_mps2


def test_a_truck_behind_a_hard_braking_leader_keeps_d_min():
    # main planned the truck at -5 / -9 m/s^2 it cannot do (-3.5 / -6): 14.79 m
    steps, _ = _steps(_hard_braking(vehicles=(_truck(1),)), "mpc+q")
    assert steps.spacing_m.min() >= D_MIN, steps.spacing_m.min()  # 16.18 m


def test_the_car_behind_the_truck_of_truck_s2_keeps_d_min(cfg):
    # main: 14.80 m front to front behind the 12 m truck (a 2.80 m bumper gap)
    steps, _ = _steps(cfg.scenario("truck-s2"), "mpc", cfg.error("quadratic"))
    assert steps.spacing_m.min() >= D_MIN, steps.spacing_m.min()  # 16.25 m


def test_the_hard_braking_scenario_keeps_d_min_under_m_plus_q(cfg):
    # main (d2971af), seeds 0-4 with the quadratic error: 13.37, 14.05, 13.09, 13.10, 13.25 m
    s = cfg.scenario("hard-braking")
    least = [
        _steps(s, "mpc+q", cfg.error("quadratic"), seed)[0].spacing_m.min() for seed in range(5)
    ]
    assert min(least) >= D_MIN, least  # 15.70, 15.71, 15.45, 15.34, 16.38 m


def test_the_record_states_the_bounds_the_mpc_planned_with(tmp_path):
    s = _hard_braking(vehicles=(_truck(2),), duration_s=0.5)
    run(s, "mpc+q", ERROR_PRESETS["none"], out=tmp_path / "limits")
    record = json.loads((tmp_path / "limits" / "record.json").read_text())
    assert record["mpc_bounds"] == {
        "a_max_mps2": [2.6, 1.0, 2.6, 2.6],
        "a_min_mps2": [-4.5, -3.5, -4.5, -4.5],
        "a_emergency_mps2": [-9.0, -6.0, -9.0, -9.0],
        "reaction_s": 0.1,
        "braking_s2pm": [0.0, pytest.approx(1.0 / 36.0), 0.0, 0.0],
    }
    run(Scenario(name="p", duration_s=0.5), "mpc", ERROR_PRESETS["none"], out=tmp_path / "paper")
    assert "mpc_bounds" not in json.loads((tmp_path / "paper" / "record.json").read_text())
