"""Vehicle limits in the point-mass plant and gap-based collisions, against hand-computed values."""

import dataclasses

import numpy as np
import pytest

from perl_sumo.experiments.runner import run
from perl_sumo.platoon.state import Collision, PlatoonState, check_collision, gaps
from perl_sumo.scenario.loop_settings import VehicleLimits
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import ERROR_PRESETS, ErrorModel, LeaderConfig, Scenario
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.sim.pointmass import PointMassPlant
from perl_sumo.sim.vehicle_limits import limit_acceleration, sumo_vtype_attributes

DT = 0.1
ON = VehicleLimits(enabled=True, a_max_mps2=2.6, decel_mps2=4.5, emergency_decel_mps2=9.0)


def _plant(limits, n=2):
    profile = make_profile(LeaderConfig(speed_mps=15.0), 20.0, "test")
    plant = PointMassPlant(profile, n, 20.0, DT, Dynamics(tau_s=0.5), limits)
    plant.reset()
    return plant


def test_a_command_beyond_capability_gets_exactly_the_limit():
    plant = _plant(ON)
    # tau = 0.5 s: a = (u - v) / tau = 2 (u - 15): +20 and -30 m/s^2 asked for.
    s = plant.step(np.array([25.0, 0.0]))
    np.testing.assert_array_equal(s.a, [2.6, -9.0])
    np.testing.assert_array_equal(plant.a_demanded, [20.0, -30.0])
    np.testing.assert_array_equal(plant.limited, [True, True])
    # The limited acceleration is the one applied over the next step: p+ = p + v dt + a dt^2/2.
    p0 = s.p.copy()
    s2 = plant.step(np.array([15.0 + 1.0, 15.0]))  # asks for +2 and (15 - 15) * 2 = 0 -> fine
    np.testing.assert_allclose(s2.p, p0 + 15.0 * DT + 0.5 * np.array([2.6, -9.0]) * DT**2)
    np.testing.assert_allclose(s2.v, [15.0 + 2.6 * DT, 15.0 - 9.0 * DT])
    assert not plant.limited[0]


def test_within_capability_nothing_changes_and_limits_are_off_by_default():
    on, off = _plant(ON), _plant(None)
    u = np.array([16.0, 14.0])  # +2 and -2 m/s^2
    np.testing.assert_array_equal(on.step(u).a, off.step(u).a)
    assert not on.limited.any()
    assert Scenario(name="x").vehicle_limits.enabled is False
    assert _plant(VehicleLimits()).limits is None
    np.testing.assert_array_equal(_plant(VehicleLimits()).step(np.array([25.0, 0.0])).a, [20, -30])


def test_jerk_limit_by_hand():
    lim = dataclasses.replace(ON, jerk_max_mps3=5.0)  # 0.5 m/s^2 per 0.1 s step
    a, hit = limit_acceleration(np.array([2.0, -3.0, 0.2]), np.zeros(3), lim, DT)
    np.testing.assert_array_equal(a, [0.5, -0.5, 0.2])
    np.testing.assert_array_equal(hit, [True, True, False])
    # The capability bounds win over the jerk band.
    a, _ = limit_acceleration(np.array([3.5]), np.array([2.5]), lim, DT)
    assert a[0] == 2.6


def test_sumo_vtype_attributes_agree_with_the_limits():
    attrs = sumo_vtype_attributes(ON, 4.8)
    assert attrs == {"accel": "2.6", "decel": "4.5", "emergencyDecel": "9.0", "length": "4.8"}


def test_limits_refuse_impossible_values():
    with pytest.raises(ValueError, match="emergency_decel_mps2"):
        VehicleLimits(decel_mps2=5.0, emergency_decel_mps2=4.0)


def _state(spacing):
    p = -np.cumsum(spacing)
    return PlatoonState(1.0, np.array([0.0, 15.0, 0.0]), p, np.full(len(p), 15.0), np.zeros(len(p)))


def test_collision_is_by_gap_to_the_predecessors_rear():
    lengths = np.array([5.0, 4.0, 12.0])  # leader, follower 1 (4 m), follower 2
    np.testing.assert_allclose(gaps(np.array([6.0, 4.5]), lengths), [1.0, 0.5])
    check_collision(_state([5.0, 4.0]), lengths)  # touching (gap 0) is not a collision
    with pytest.raises(Collision) as exc:
        check_collision(_state([20.0, 3.5]), lengths)  # follower 2 is 0.5 m into follower 1
    assert exc.value.follower == 2 and exc.value.gap_m == pytest.approx(-0.5)
    assert "collision: follower 2" in str(exc.value)


def test_a_colliding_run_ends_with_status_collision_and_its_last_state():
    # A command gain of 2.5 that no bounded command can hold: the platoon closes up.
    r = run(Scenario(name="x"), "mpc", ErrorModel(c1=2.5))
    assert r.status == "collision"
    f = r.steps[r.steps["vehicle"] >= 1]
    gap = f["spacing_m"] - 5.0
    t_end = r.steps["time_s"].max()
    assert t_end < 15.0
    assert (gap[f["time_s"] < t_end] >= 0).all()  # no collision before the last logged step
    assert (gap[f["time_s"] == t_end] < 0).any()  # the colliding state is logged


def test_hard_braking_leader_with_limits_on():
    phases = ((2.0, 0.0), (3.0, -4.0))
    scen = Scenario(
        name="brake",
        duration_s=8.0,
        leader=LeaderConfig(profile="phases", phases=phases),
        vehicle_limits=ON,
    )
    r = run(scen, "mpc", ERROR_PRESETS["quadratic"])
    f = r.steps[r.steps["vehicle"] >= 1]
    a = f["a_mps2"].to_numpy()
    assert a.min() >= -9.0 and a.max() <= 2.6
    lim = f[f["limited"]]
    assert r.metrics["limited_steps"] == len(lim) > 0
    np.testing.assert_array_equal(np.abs(lim["a_mps2"]).isin([2.6, 9.0]), True)
    assert (np.abs(lim["a_demanded_mps2"]) > np.abs(lim["a_mps2"])).all()
