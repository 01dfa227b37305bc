"""Errors that change: schedules and drift evaluated by hand, per-vehicle errors against the
single-vehicle model, the oracle inverting the error in force, the adaptation metrics."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from perl_sumo.analysis.adaptation import cae_after, moving_rms, reconvergence_time_s
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.runner import run
from perl_sumo.scenario.loader import build
from perl_sumo.scenario.schema import ERROR_PRESETS, ErrorModel, Scenario
from perl_sumo.sim.actuation import ActuationError

SCHED = ErrorModel(
    c0=0.1,
    c1=1.1,
    schedule=((5.0, 0.5, 1.2, 0.01, 0.0), (8.0, 0.0, 1.0, 0.0, 0.2)),
    drift_per_s=(0.02, -0.01, 0.0),
    drift_start_s=10.0,
)


def _err(model, n=2, seed=0):
    return ActuationError(model, np.random.default_rng(seed), n, 15.0)


def test_schedule_and_drift_by_hand():
    e, u = _err(SCHED), np.array([10.0, 20.0])
    np.testing.assert_allclose(e.deterministic(u, 4.9), [11.1, 22.1])  # 0.1 + 1.1 u
    np.testing.assert_allclose(e.deterministic(u, 5.0), [13.5, 28.5])  # 0.5 + 1.2 u + 0.01 u^2
    np.testing.assert_allclose(e.deterministic(u, 8.0), [10.0, 20.0])
    # At 12 s: 2 s of drift: c0 = 0.04, c1 = 0.98.
    np.testing.assert_allclose(e.deterministic(u, 12.0), [0.04 + 9.8, 0.04 + 19.6])
    np.testing.assert_allclose(e.coefficients(9.0)[3], [0.2, 0.2])
    np.testing.assert_allclose(e.inverse(e.deterministic(u, 6.0), 6.0), u)
    np.testing.assert_allclose(e.inverse(e.deterministic(u, 13.0), 13.0), u)


def test_noise_follows_the_schedule():
    e = _err(dataclasses.replace(SCHED, drift_per_s=(0.0, 0.0, 0.0)), n=4000)
    u = np.full(4000, 10.0)
    assert np.array_equal(e.apply(u, 6.0), e.deterministic(u, 6.0))  # std 0 from 5 s
    assert np.std(e.apply(u, 9.0) - 10.0) == pytest.approx(0.2, rel=0.05)


def test_per_vehicle_errors_against_the_single_vehicle_model():
    rows = ((0.1, 1.1, 0.0, 0.3), (0.1, 1.0, 0.01, 0.3), (0.0, 1.0, 0.0, 0.3))
    per = _err(ErrorModel(per_vehicle=rows), n=3, seed=5)
    u = np.array([12.0, 15.0, 18.0])
    singles = [ActuationError(ErrorModel(*row), np.random.default_rng(0)) for row in rows]
    hand = np.array([s.deterministic(u[i : i + 1])[0] for i, s in enumerate(singles)])
    np.testing.assert_allclose(per.deterministic(u), hand)
    np.testing.assert_allclose(per.inverse(hand), u)
    # The noise is the single model's draw for the same seed (same std for all).
    z = np.random.default_rng(5).normal(0.0, 0.3, 3)
    np.testing.assert_allclose(per.apply(u), hand + z)


def test_a_run_with_per_vehicle_copies_of_the_preset_is_the_preset_run():
    scen = Scenario(name="s", duration_s=5.0)
    a = ERROR_PRESETS["quadratic"]
    b = ErrorModel(per_vehicle=((a.c0, a.c1, a.c2, a.noise_std_mps),) * scen.followers)
    ra, rb = run(scen, "mpc+q", a, seed=3), run(scen, "mpc+q", b, seed=3)
    cols = [c for c in ra.steps.columns if c not in ("solve_time_s", "qp_time_s")]
    pd.testing.assert_frame_equal(ra.steps[cols], rb.steps[cols])


def test_the_oracle_inverts_the_error_in_force_at_each_time_and_vehicle():
    err = ErrorModel(
        per_vehicle=((0.1, 1.1, 0.0, 0.0), (0.2, 1.0, 0.01, 0.0), (0.0, 0.9, 0.0, 0.0)),
        schedule=((3.0, -0.2, 1.2, 0.005, 0.0),),
        drift_per_s=(0.0, 0.01, 0.0),
        drift_start_s=4.0,
    )
    r = run(Scenario(name="s", duration_s=6.0, followers=3), "mpc+oracle", err)
    f = r.steps[r.steps["vehicle"] >= 1].dropna(subset=["u_cmd_mps"])
    # The polynomial part of the actuator yields the MPC's command exactly, before and after.
    np.testing.assert_allclose(f["u_applied_mps"], f["u_mpc_mps"], atol=1e-9)
    assert not np.allclose(f["u_cmd_mps"], f["u_mpc_mps"])


def test_impossible_changing_errors_are_refused():
    with pytest.raises(ConfigError, match="per_vehicle lists 2 errors"):
        _err(ErrorModel(per_vehicle=((0, 1, 0, 0),) * 2), n=4)
    with pytest.raises(ConfigError, match="c1 <= 0"):
        _err(ErrorModel(drift_per_s=(0.0, -0.1, 0.0)))  # c1 = 1 - 0.1 x 15 < 0 at the end
    with pytest.raises(ValueError, match="increasing"):
        ErrorModel(schedule=((5.0, 0, 1, 0, 0), (4.0, 0, 1, 0, 0)))
    with pytest.raises(ConfigError, match=r"errors.x.schedule\[0\]: expected a list of 5"):
        build(ErrorModel, {"schedule": [[1.0, 0.1, 1.0]]}, "errors.x")
    e = build(ErrorModel, {"schedule": [[5, 0.1, 1.1, 0, 0.3]], "drift_per_s": [0, 0.01, 0]}, "e")
    assert e.schedule == ((5.0, 0.1, 1.1, 0.0, 0.3),) and not e.constant


def _log(err, dt=0.1):
    """A step log of one follower whose spacing error is ``err`` (T,), reference spacing 20 m."""
    t = np.arange(len(err)) * dt
    rows = []
    for k, tk in enumerate(t):
        rows.append(dict(time_s=tk, vehicle=0, p_ref_m=100.0, spacing_m=np.nan, p_m=100.0))
        rows.append(dict(time_s=tk, vehicle=1, p_ref_m=80.0, spacing_m=20.0 + err[k], p_m=80.0))
    out = pd.DataFrame(rows)
    out["v_mps"] = out["v_ref_mps"] = 15.0
    out.loc[out["vehicle"] == 1, "p_m"] -= err
    return out


def test_reconvergence_time_on_a_hand_made_signal():
    t = np.arange(151) * 0.1
    err = np.where((t >= 5.0 - 1e-9) & (t < 8.0 - 1e-9), 1.0, 0.1)
    log = _log(err)
    # Window 1 s = 10 samples: the last 1.0 sample (t = 7.9) leaves the window at t = 8.9;
    # the band is 1.2 x 0.1 + 0.05 = 0.17 and the RMS with one 1.0 sample is 0.33.
    assert reconvergence_time_s(log, 5.0, window_s=1.0) == pytest.approx(3.9)
    assert reconvergence_time_s(_log(np.full(151, 0.1)), 5.0, window_s=1.0) == 0.0
    assert reconvergence_time_s(_log(np.where(t >= 5.0, 1.0, 0.1)), 5.0) == float("inf")
    np.testing.assert_allclose(moving_rms(np.array([[3.0], [4.0]]), 2), [3.0, 5.0 / np.sqrt(2)])
    after = cae_after(log, 5.0)
    assert after["CAE_p_after"] == pytest.approx(30 * 1.0 + 71 * 0.1)
    assert after["CAE_v_after"] == 0.0
