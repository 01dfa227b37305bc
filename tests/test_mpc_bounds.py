"""The MPC plans within the vehicles' limits on a plant with vehicle limits: per-follower
acceleration bounds from the vehicles, and the braking margin on the spacing, against
hand-computed values and on held-out point-mass runs (hard leader braking, a truck)."""

import dataclasses

import numpy as np
import pytest

from perl_sumo import run
from perl_sumo.control.qp import PlatoonQP
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.loop_settings import CommsConfig, FollowerVehicle, LinkConfig, VehicleLimits
from perl_sumo.scenario.mpc_bounds import mpc_bounds
from perl_sumo.scenario.schema import ERROR_PRESETS, LeaderConfig, Scenario
from perl_sumo.scenario.settings import Limits, MPCConfig

ON = VehicleLimits(enabled=True, a_max_mps2=2.6, decel_mps2=4.5, emergency_decel_mps2=9.0)
TRUCK = dict(tau_s=1.0, mpc_tau_s=1.0, length_m=12.0, a_max_mps2=1.0, decel_mps2=3.5)
TRUCK_EMERGENCY = 6.0
D_MIN = Limits().d_min_m  # 15 m
TOL = 1e-6


def _hard_braking(v0=15.0, **kw) -> Scenario:
    """The leader cruises 2 s at v0, brakes at the -9 m/s^2 emergency limit to standstill and
    stands: 4 followers 20 m apart, every vehicle's limits on."""
    t_brake = v0 / 9.0
    leader = LeaderConfig(
        profile="phases", speed_mps=v0, phases=((2.0, 0.0), (t_brake, -9.0), (10.0, 0.0))
    )
    return Scenario(
        name="hard-braking",
        duration_s=round(2.0 + t_brake + 3.0),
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
    np.testing.assert_allclose(b.margin_m(np.full((1, 4), 15.0)), [[1.5, 7.75, 1.5, 1.5]])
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
    off = MPCConfig(limits=Limits(braking_margin=False))
    b = mpc_bounds(dataclasses.replace(_hard_braking(), mpc=off))
    assert b is not None and not b.has_margin
    assert mpc_bounds(Scenario(name="paper")) is None  # limits off: (20)-(22) as in the paper


def test_the_rows_take_each_followers_bounds_and_the_margin_at_the_reference_speed():
    s = _hard_braking(vehicles=(_truck(2),))
    cfg, b = s.mpc, mpc_bounds(s)
    qp = PlatoonQP(cfg, VehicleModel(0.1, cfg.model), 4, bounds=b)
    N = cfg.horizon
    lead = np.full(N, 100.0)
    v_ref = np.full((N, 4), 15.0)
    lo, hi = qp.bounds_at(lead, None, v_ref)
    kind, who = qp.row_kind, qp.row_follower
    acc = kind == "accel"
    np.testing.assert_array_equal(lo[acc], np.array([-4.5, -3.5, -4.5, -4.5])[who[acc]])
    np.testing.assert_array_equal(hi[acc], np.array([2.6, 1.0, 2.6, 2.6])[who[acc]])
    # the soft QP brakes each follower down to its own emergency deceleration
    soft = qp.soft_lo(lo)
    np.testing.assert_allclose(soft[acc], np.array([-9.0, -6.0, -9.0, -9.0])[who[acc]])
    sp = kind == "spacing"
    want = D_MIN + np.array([1.5, 7.75, 1.5, 1.5])[who[sp]] - np.where(who[sp] == 0, 100.0, 0.0)
    np.testing.assert_allclose(lo[sp], want)
    with pytest.raises(ValueError, match="v_ref"):
        qp.bounds_at(lead, None)


def _check_within_limits(s: Scenario, controller: str) -> None:
    """The run ends ok, no spacing below d_min, every acceleration within its vehicle's."""
    result = run(s, controller, ERROR_PRESETS["none"], seed=0)
    assert result.status == "ok"
    steps = result.steps[result.steps.vehicle > 0]
    assert steps.spacing_m.min() >= D_MIN - TOL, steps.spacing_m.min()
    for i, lim in enumerate(s.follower_limits(), start=1):
        a = steps[steps.vehicle == i].a_mps2
        assert a.min() >= -lim.emergency_decel_mps2 - TOL and a.max() <= lim.a_max_mps2 + TOL


def test_hard_leader_braking_with_link_delays_keeps_d_min():
    # main without the margin: M+Q's spacing fell to 14.02 m (0.1 s delays) and 12.79 m (0.2 s)
    for delay in (1, 2):
        link = LinkConfig(delay_steps=delay)
        s = _hard_braking(comms=CommsConfig(uplink=link, downlink=link))
        _check_within_limits(s, "mpc+q")


def test_a_truck_behind_a_hard_braking_leader_keeps_d_min():
    # main, planning the truck at -5 / -9 m/s^2 it cannot do (-3.5 / -6): 14.74 m
    _check_within_limits(_hard_braking(vehicles=(_truck(1),)), "mpc+q")
    _check_within_limits(_hard_braking(vehicles=(_truck(1),)), "mpc")
