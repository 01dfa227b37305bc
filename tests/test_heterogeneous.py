"""Heterogeneous platoons: per-vehicle MPC models against the single-vehicle model, the
point-mass plant per vehicle (lag, limits, length) by hand, and the ``vehicles:`` config."""

import dataclasses

import numpy as np
import pytest

from perl_sumo import run
from perl_sumo.control.mpc import PlatoonMPC
from perl_sumo.control.qp import PlatoonQP
from perl_sumo.errors import ConfigError
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.platoon.state import Collision
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.loop_settings import FollowerVehicle, VehicleLimits
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import LeaderConfig
from perl_sumo.scenario.settings import Dynamics, MPCConfig
from perl_sumo.sim.pointmass import PointMassPlant

N_F, DT = 4, 0.1
CAR, TRUCK = Dynamics(tau_s=0.5), Dynamics(tau_s=1.0)


def _braking_refs(N, n, k, v0=15.0, spacing=20.0, decel=-3.0):
    """References of a leader braking at ``decel`` from t = 0.5 s, and its positions."""
    t = DT * (k + np.arange(1, N + 1))
    tb = np.clip(t - 0.5, 0.0, None)
    v = np.maximum(v0 + decel * tb, 0.0)
    lead = v0 * t + np.where(v > 0, 0.5 * decel * tb**2, -0.5 * v0**2 / decel)
    p = lead[:, None] - spacing * np.arange(1, n + 1)
    return np.hstack([p, np.repeat(v[:, None], n, 1), np.zeros((N, n))]), lead


def _closed_loop(mpc, steps=40, tau=0.5, twin=None):
    """Commands of ``mpc`` driving point masses of lag ``tau`` behind a braking leader; with
    ``twin`` (another MPC), the largest difference of its QP data (q, l, u) at the same states."""
    n, N = mpc.n, mpc.N
    model = VehicleModel(DT, Dynamics(tau_s=tau))
    p, v, a = -20.0 * np.arange(1, n + 1) + 2.0, np.full(n, 15.0), np.zeros(n)
    mpc.reset(v.copy())
    out, data = [], 0.0
    for k in range(steps):
        ref, lead = _braking_refs(N, n, k)
        x = np.concatenate([p, v, a])
        if twin is not None:
            twin.u_prev = mpc.u_prev.copy()
            pairs = zip(mpc.qp_vectors(x, ref, lead), twin.qp_vectors(x, ref, lead), strict=True)
            for mine, other in pairs:
                data = max(data, np.abs(mine - other).max())
        step = mpc.step(x, ref, lead)
        out.append(step.u)
        p, v, a = model.step(p, v, a, step.u)
    return (np.array(out), data) if twin is not None else np.array(out)


@pytest.mark.parametrize(
    "form",
    [
        dict(solver="daqp"),
        dict(solver="osqp", shortcut=True),
        dict(solver="osqp", shortcut=False, formulation="sparse"),
    ],
)
def test_identical_vehicles_through_the_per_vehicle_path_equal_the_homogeneous_path(form):
    cfg = MPCConfig(**form)
    homo = PlatoonMPC(cfg, DT, N_F)
    per = PlatoonMPC(cfg, DT, N_F, dynamics=[CAR] * N_F, per_vehicle=True)
    assert not homo.qp.per_vehicle and per.qp.per_vehicle
    if homo.formulation == "condensed":
        assert np.abs(per.qp.H - homo.qp.H).max() < 1e-12
    assert np.abs((per.qp.A_dU - homo.qp.A_dU).toarray()).max() < 1e-12
    u_homo, data = _closed_loop(homo, twin=per)
    assert data < 1e-12  # the QP's data at every step's state
    u_per = _closed_loop(per)
    # the closed loops (each its own solves, rounding fed back for 40 steps)
    assert np.abs(u_per - u_homo).max() < 1e-9
    # the run reached the constraints (a test of the active-set path, not just the free one)
    assert np.ptp(u_homo) > 1.0


def test_equal_models_take_the_homogeneous_path_by_default():
    mpc = PlatoonMPC(MPCConfig(), DT, N_F, dynamics=[CAR] * N_F)
    assert not mpc.qp.per_vehicle


def _own_rollout(model, x0, u_prev, dU):
    """The single vehicle's states X_{k+1..k+N} (N, 3) by stepping its own model."""
    p, v, a = (np.array([c]) for c in x0)
    u, out = u_prev, []
    for d in dU:
        u = u + d
        p, v, a = model.step(p, v, a, np.array([u]))
        out.append([p[0], v[0], a[0]])
    return np.array(out)


@pytest.mark.parametrize("accel_model", ["lag", "paper"])
def test_a_truck_as_follower_2_is_predicted_by_its_own_single_vehicle_model(accel_model):
    car, truck = Dynamics(0.5, accel_model), Dynamics(1.0, accel_model)
    dyn = [car, truck, car, car]
    cfg = MPCConfig()
    N = cfg.horizon
    qp = PlatoonQP(cfg, VehicleModel(DT, car), N_F, models=[VehicleModel(DT, d) for d in dyn])
    assert qp.per_vehicle
    rng = np.random.default_rng(1)
    x = np.concatenate([-20.0 * np.arange(1, 5), rng.uniform(10, 20, 4), rng.uniform(-2, 2, 4)])
    u_prev, dU = rng.uniform(10, 20, N_F), rng.normal(0.0, 0.5, N * N_F)
    X = qp.free(x, u_prev) + qp.pred.response(dU)  # (N, 3, I)
    for i, d in enumerate(dyn):
        own = _own_rollout(VehicleModel(DT, d), x[i::N_F], u_prev[i], dU[i::N_F])
        assert np.abs(X[:, :, i] - own).max() < 1e-12
    # ... and not what a car's model predicts for it
    as_car = _own_rollout(VehicleModel(DT, car), x[1::N_F], u_prev[1], dU[1::N_F])
    assert np.abs(X[:, :, 1] - as_car).max() > 0.1
    # its accelerations through the plan, as the MPC reports them
    acc = qp.predicted_accelerations(x, u_prev, dU)
    own = _own_rollout(VehicleModel(DT, truck), x[1::N_F], u_prev[1], dU[1::N_F])
    assert np.abs(acc[:, 1] - own[:, 2]).max() < 1e-12


def test_a_heterogeneous_platoon_gives_the_same_commands_whatever_the_solver():
    dyn = [CAR, TRUCK, CAR, CAR]
    runs = [
        _closed_loop(PlatoonMPC(MPCConfig(**kw), DT, N_F, dynamics=dyn), tau=0.5)
        for kw in (
            dict(solver="daqp"),
            dict(solver="osqp", shortcut=True),
            dict(solver="osqp", shortcut=False, formulation="sparse", eps_abs=1e-9, eps_rel=1e-9),
        )
    ]
    for other in runs[1:]:
        assert np.abs(other - runs[0]).max() < 1e-4


def _plant(n=3, spacing=20.0, **kw):
    profile = make_profile(LeaderConfig(speed_mps=15.0), 20.0, "test")
    return PointMassPlant(profile, n, spacing, DT, **kw)


def test_the_point_mass_plant_gives_each_follower_its_own_lag():
    plant = _plant(dynamics=[CAR, TRUCK, CAR])
    plant.reset()
    s = plant.step(np.full(3, 16.0))  # 1 m/s above the speed: a = 1 / tau
    np.testing.assert_allclose(s.a, [2.0, 1.0, 2.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.v, [15.0] * 3, rtol=0, atol=1e-12)
    s = plant.step(np.full(3, 16.0))  # v_2 = 15 + a_1 dt; a_2 = (16 - v_1) / tau, v_1 = 15
    np.testing.assert_allclose(s.v, [15.2, 15.1, 15.2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.a, [2.0, 1.0, 2.0], rtol=0, atol=1e-12)
    s = plant.step(np.full(3, 16.0))  # a_3 = (16 - v_2) / tau
    np.testing.assert_allclose(s.a, [0.8 / 0.5, 0.9 / 1.0, 0.8 / 0.5], rtol=0, atol=1e-12)


def test_each_follower_gets_exactly_its_own_limits():
    car = VehicleLimits(enabled=True)
    truck = dataclasses.replace(car, a_max_mps2=1.0, decel_mps2=3.5, emergency_decel_mps2=6.0)
    plant = _plant(dynamics=CAR, limits=[car, truck, car])
    plant.reset()
    s = plant.step(np.full(3, 25.0))  # asks for +20 m/s^2
    np.testing.assert_array_equal(s.a, [2.6, 1.0, 2.6])
    assert plant.limited.all()
    plant.reset()
    s = plant.step(np.full(3, 5.0))  # asks for -20 m/s^2
    np.testing.assert_array_equal(s.a, [-9.0, -6.0, -9.0])
    plant.reset()
    s = plant.step(np.array([16.0, 15.4, 16.0]))  # within every capability: unchanged
    np.testing.assert_allclose(s.a, [2.0, 0.8, 2.0], rtol=0, atol=1e-12)
    assert not plant.limited.any()


def test_a_follower_behind_a_truck_collides_by_the_trucks_length():
    # front-to-front spacing 10 m: fine behind 5 m cars, a gap of 10 - 12 = -2 m behind a truck
    cars = _plant(spacing=10.0, dynamics=CAR, lengths_m=[5.0, 5.0, 5.0, 5.0])
    cars.reset()
    cars.step(np.full(3, 15.0))
    truck = _plant(spacing=10.0, dynamics=CAR, lengths_m=[5.0, 5.0, 12.0, 5.0])
    truck.reset()
    with pytest.raises(Collision) as err:
        truck.step(np.full(3, 15.0))
    assert err.value.follower == 3 and err.value.gap_m == pytest.approx(-2.0, abs=1e-9)


def _scenario(tmp_path, vehicles):
    path = tmp_path / "s.yaml"
    path.write_text(
        "scenarios:\n  s:\n    followers: 4\n    vehicle: {tau_s: 0.6}\n"
        "    vehicle_limits: {enabled: true}\n"
        f"    vehicles: {vehicles}\n"
    )
    return load_config(path).scenario("s")


def test_the_vehicles_list_resolves_per_follower(tmp_path):
    s = _scenario(
        tmp_path,
        "[{follower: 2, tau_s: 1.0, mpc_tau_s: 0.9, length_m: 12.0, a_max_mps2: 1.0,"
        " decel_mps2: 3.5, emergency_decel_mps2: 6.0}]",
    )
    assert s.lengths_m() == (5.0, 5.0, 12.0, 5.0, 5.0)
    assert [d.tau_s for d in s.follower_dynamics()] == [0.6, 1.0, 0.6, 0.6]
    assert [d.tau_s for d in s.mpc_dynamics()] == [0.5, 0.9, 0.5, 0.5]
    lims = s.follower_limits()
    assert [lim.a_max_mps2 for lim in lims] == [2.6, 1.0, 2.6, 2.6]
    assert [lim.emergency_decel_mps2 for lim in lims] == [9.0, 6.0, 9.0, 9.0]
    assert all(lim.enabled for lim in lims)
    assert s.follower_dynamics()[0] == s.vehicle  # the others are the scenario's vehicle


@pytest.mark.parametrize(
    ("vehicles", "message"),
    [
        ("[{follower: 5, tau_s: 1.0}]", "within 1..4"),
        ("[{follower: 2}, {follower: 2}]", "distinct"),
        ("[{follower: 2, tau: 1.0}]", "unknown key 'tau'"),
        ("[{follower: 2, length_m: -1}]", "length_m must be > 0"),
        ("[{follower: 2, decel_mps2: 10.0}]", "vehicles (follower 2): emergency_decel_mps2"),
    ],
)
def test_bad_vehicles_give_one_line_naming_the_culprit(tmp_path, vehicles, message):
    with pytest.raises(ConfigError) as err:
        _scenario(tmp_path, vehicles)
    text = str(err.value)
    assert message in text and "\n" not in text and "vehicles" in text


def test_follower_vehicle_leaves_unset_limits_to_the_scenario():
    base = VehicleLimits(enabled=True, jerk_max_mps3=5.0)
    assert FollowerVehicle(follower=1).limits(base) is base
    own = FollowerVehicle(follower=1, a_max_mps2=1.0).limits(base)
    assert own.a_max_mps2 == 1.0 and own.jerk_max_mps3 == 5.0


def test_a_run_of_the_truck_scenario_drives_the_truck_by_its_own_limits(cfg):
    s = cfg.scenario("truck-s2")
    steps = run(s, "mpc", cfg.error("quadratic"), seed=0).steps
    truck, car = steps[steps.vehicle == 2], steps[steps.vehicle == 1]
    # the leader's +2 m/s^2 asks more of the truck than its 1 m/s^2: it gets exactly that
    assert truck.a_demanded_mps2.max() > 1.0 and truck.a_mps2.max() == 1.0
    assert truck.limited.sum() > 0 and car.a_mps2.max() > 1.0
    assert truck.a_mps2.min() >= -6.0
