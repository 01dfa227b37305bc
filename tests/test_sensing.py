"""Sensing: noise statistics against the configured std, delay by exactly k steps, true log."""

import dataclasses

import numpy as np
import pytest

from perl_sumo.experiments.runner import run
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.loop_settings import SensingConfig
from perl_sumo.scenario.schema import ERROR_PRESETS, Scenario
from perl_sumo.sim.sensing import Sensor


def _state(k, n=4):
    p = 100.0 + k - 20.0 * np.arange(1, n + 1)
    return PlatoonState(0.1 * k, np.array([100.0 + k, 15.0, 0.5]), p, np.full(n, 15.0), np.ones(n))


def test_noise_has_the_configured_std_per_quantity():
    cfg = SensingConfig(position_std_m=0.5, speed_std_mps=0.2, accel_std_mps2=0.1)
    sensor = Sensor(cfg, np.random.default_rng(3))
    true = _state(0)
    m = [sensor.measure(true) for _ in range(5000)]
    for name, std in (("p", 0.5), ("v", 0.2), ("a", 0.1)):
        e = np.array([getattr(s, name) for s in m]) - getattr(true, name)
        assert np.std(e) == pytest.approx(std, rel=0.03)
        assert abs(np.mean(e)) < 4 * std / np.sqrt(e.size)
    lead = np.array([s.leader for s in m]) - true.leader
    np.testing.assert_allclose(np.std(lead, axis=0), [0.5, 0.2, 0.1], rtol=0.05)
    # Independent between vehicles: follower 1 and 2 position noise uncorrelated.
    e = np.array([s.p for s in m]) - true.p
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < 0.05


@pytest.mark.parametrize("d", [1, 3])
def test_delay_by_exactly_k_steps(d):
    sensor = Sensor(SensingConfig(delay_steps=d), np.random.default_rng(0))
    for k in range(10):
        m = sensor.measure(_state(k))
        assert m.time_s == pytest.approx(0.1 * k)  # stamped now: the controller is not told
        assert m.leader[0] == 100.0 + max(k - d, 0)
        np.testing.assert_array_equal(m.p, _state(max(k - d, 0)).p)


def test_the_log_keeps_true_states_and_the_actuation_noise_stream():
    base = Scenario(name="s", duration_s=5.0)
    noisy = dataclasses.replace(
        base, sensing=SensingConfig(position_std_m=0.3, speed_std_mps=0.1, delay_steps=1)
    )
    err = ERROR_PRESETS["affine"]
    a, b = run(base, "mpc+q", err, seed=2), run(noisy, "mpc+q", err, seed=2)
    assert a.status == b.status == "ok"
    # The controller saw other values: different commands.
    assert not np.allclose(a.steps["u_mpc_mps"].dropna(), b.steps["u_mpc_mps"].dropna())
    # The logged states are the plant's: eq. (1) holds exactly between logged rows.
    f = b.steps[b.steps["vehicle"] == 2]
    p, v, acc = (f[c].to_numpy() for c in ("p_m", "v_mps", "a_mps2"))
    np.testing.assert_allclose(p[1:], p[:-1] + v[:-1] * 0.1 + 0.5 * acc[:-1] * 0.01, atol=1e-9)
    np.testing.assert_allclose(v[1:], v[:-1] + acc[:-1] * 0.1, atol=1e-9)
    # The actuation noise stream is the same with and without sensing noise.
    noise = []
    for r in (a, b):
        fr = r.steps[r.steps["vehicle"] >= 1].dropna(subset=["u_cmd_mps"])
        noise.append((fr["u_applied_mps"] - (0.1 + 1.1 * fr["u_cmd_mps"])).to_numpy())
    np.testing.assert_allclose(noise[0], noise[1], atol=1e-9)
