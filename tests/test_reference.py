"""References: constant-acceleration prediction of a free leader and of cut-in vehicles."""

import numpy as np
import pytest

from perl_sumo.control.reference import (
    MeasuredLeaderReference,
    constant_acceleration,
    predict_ahead,
)
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.spacing import SpacingRule


def test_constant_acceleration_by_hand_and_stopping():
    t = np.array([1.0, 2.0, 4.0])
    p, v, a = constant_acceleration(np.array(10.0), np.array(6.0), np.array(-2.0), t)
    # 6 m/s braking at 2 m/s^2 stops after 3 s and 9 m: at 4 s it stands at 19 m.
    np.testing.assert_allclose(p, [15.0, 18.0, 19.0])
    np.testing.assert_allclose(v, [4.0, 2.0, 0.0])
    np.testing.assert_allclose(a, [-2.0, -2.0, 0.0])
    p, v, _ = constant_acceleration(np.array(0.0), np.array(10.0), np.array(1.0), t)
    np.testing.assert_allclose(p, [10.5, 22.0, 48.0])


@pytest.mark.parametrize(
    "policy", [None, SpacingRule("constant", 20.0, s0_m=1.0, time_gap_s=3.0)]
)  # a constant policy ignores s0 and h: 20 m apart at any speed
def test_measured_leader_reference_shifts_the_prediction(policy):
    ref = MeasuredLeaderReference(
        n=2, policy=policy or SpacingRule("constant", 20.0), dt_s=0.5, horizon=2
    )
    state = PlatoonState(
        0.0,
        np.array([100.0, 10.0, 2.0]),
        np.array([80.0, 60.0]),
        np.array([10.0, 10.0]),
        np.zeros(2),
    )
    x, lead = ref.horizon(0, state)
    np.testing.assert_allclose(lead, [105.25, 111.0])
    np.testing.assert_allclose(x[0], [85.25, 65.25, 11.0, 11.0, 2.0, 2.0])
    lead_now, x_now = ref.now(0, state)
    np.testing.assert_allclose(lead_now, [100.0, 10.0, 2.0])
    np.testing.assert_allclose(x_now, [80.0, 60.0, 10.0, 10.0, 2.0, 2.0])


def test_predict_ahead_keeps_nan_rows():
    state = PlatoonState(
        0.0,
        np.zeros(3),
        np.zeros(2),
        np.zeros(2),
        np.zeros(2),
        ahead=np.array([[np.nan] * 3, [50.0, 10.0, 0.0]]),
    )
    p = predict_ahead(state, 0.1, 3)
    assert p.shape == (3, 2)
    assert np.isnan(p[:, 0]).all()
    np.testing.assert_allclose(p[:, 1], [51.0, 52.0, 53.0])
    assert (
        predict_ahead(PlatoonState(0.0, np.zeros(3), np.zeros(1), np.zeros(1), np.zeros(1)), 0.1, 3)
        is None
    )


def test_free_leader_needs_the_sumo_plant(cfg):
    import dataclasses

    from perl_sumo import ConfigError, run
    from perl_sumo.scenario.schema import LeaderConfig
    from perl_sumo.scenario.sumo_block import SumoScenario

    s = dataclasses.replace(
        cfg.scenario("paper-s1"),
        leader=LeaderConfig(profile="sumo"),
        sumo=SumoScenario(sumocfg="x.sumocfg"),
    )
    with pytest.raises(ConfigError, match="needs the SUMO plant"):
        run(s, "mpc", cfg.error("none"), plant="pointmass")  # ps.run would choose SUMO


def test_predict_ahead_without_any_cut_in_is_all_nan_as_the_formula_gives():
    """The shortcut for a step without cut-ins equals the formula (NaN everywhere); with one
    vehicle ahead the formula runs as before."""
    rng = np.random.default_rng(0)
    for n in (1, 4, 9):
        ahead = np.full((n, 3), np.nan)
        state = PlatoonState(0.0, np.zeros(3), np.zeros(n), np.zeros(n), np.zeros(n), ahead=ahead)
        t = 0.1 * np.arange(1, 21)
        with np.errstate(invalid="ignore"):
            formula = constant_acceleration(ahead[:, 0], ahead[:, 1], ahead[:, 2], t)[0]
        got = predict_ahead(state, 0.1, 20)
        assert got.shape == formula.shape == (20, n) and np.isnan(got).all()
        assert np.isnan(formula).all()
        ahead[-1] = [rng.uniform(0, 100), rng.uniform(0, 30), rng.uniform(-3, 2)]
        state = PlatoonState(0.0, np.zeros(3), np.zeros(n), np.zeros(n), np.zeros(n), ahead=ahead)
        got = predict_ahead(state, 0.1, 20)
        formula = constant_acceleration(ahead[:, 0], ahead[:, 1], ahead[:, 2], t)[0]
        assert np.array_equal(got, formula, equal_nan=True) and np.isfinite(got[:, -1]).all()


def test_predict_ahead_equals_the_constant_acceleration_positions_bit_for_bit():
    rng = np.random.default_rng(1)
    for _ in range(200):
        n = int(rng.integers(1, 9))
        ahead = np.column_stack(
            [rng.uniform(0, 200, n), rng.uniform(0, 30, n), rng.uniform(-6, 3, n)]
        )
        ahead[rng.random(n) < 0.3] = np.nan  # followers without a cut-in
        state = PlatoonState(0.0, np.zeros(3), np.zeros(n), np.zeros(n), np.zeros(n), ahead=ahead)
        t = 0.1 * np.arange(1, 31)
        with np.errstate(invalid="ignore"):
            formula = constant_acceleration(ahead[:, 0], ahead[:, 1], ahead[:, 2], t)[0]
            got = predict_ahead(state, 0.1, 30)
        assert np.array_equal(got, formula, equal_nan=True)
