"""Communication: loss statistics against closed forms, delay by exactly k steps, the
controller's forward prediction, fallback switching and recovery."""

import dataclasses

import numpy as np
import pytest

from perl_sumo.experiments.runner import run
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.loop_settings import (
    CommsConfig,
    FallbackConfig,
    GilbertElliott,
    LinkConfig,
    VehicleLimits,
)
from perl_sumo.scenario.schema import ERROR_PRESETS, Scenario
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.sim.comms import DelayLine, LossProcess, Network

DT = 0.1


def _bursts(lost):
    """Lengths of the runs of True in each column of ``lost`` (T, n)."""
    out = []
    for col in lost.T:
        edges = np.diff(np.concatenate([[0], col.astype(int), [0]]))
        out.extend(np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1))
    return np.array(out)


def _draws(link, steps=20000, n=20, seed=0):
    proc = LossProcess(link, n, np.random.default_rng(seed))
    return np.array([proc.draw() for _ in range(steps)])


def test_gilbert_elliott_loss_rate_and_burst_length_match_their_stationary_values():
    ge = GilbertElliott(p_good_to_bad=0.05, p_bad_to_good=0.25, loss_good=0.0, loss_bad=1.0)
    lost = _draws(LinkConfig(burst=ge))
    # pi_bad = p_gb / (p_gb + p_bg) = 1/6; with loss only in the bad state a burst is a stay
    # in it, geometric with mean 1 / p_bg = 4 steps.
    assert ge.loss_rate == pytest.approx(1 / 6)
    assert lost.mean() == pytest.approx(1 / 6, rel=0.03)
    assert _bursts(lost).mean() == pytest.approx(4.0, rel=0.03)


def test_gilbert_elliott_with_loss_in_both_states():
    ge = GilbertElliott(p_good_to_bad=0.02, p_bad_to_good=0.1, loss_good=0.05, loss_bad=0.6)
    lost = _draws(LinkConfig(burst=ge))
    # (1 - 1/6) 0.05 + (1/6) 0.6 = 0.141667
    assert ge.loss_rate == pytest.approx(5 / 6 * 0.05 + 1 / 6 * 0.6)
    assert lost.mean() == pytest.approx(ge.loss_rate, rel=0.03)


def test_bernoulli_loss_rate_and_burst_length():
    lost = _draws(LinkConfig(loss_prob=0.2))
    assert lost.mean() == pytest.approx(0.2, rel=0.03)
    assert _bursts(lost).mean() == pytest.approx(1 / (1 - 0.2), rel=0.03)
    assert not _draws(LinkConfig(), steps=10).any()


@pytest.mark.parametrize("link", [LinkConfig(delay_steps=3), LinkConfig(delay_s=0.3)])
def test_a_message_arrives_exactly_k_steps_later(link):
    line = DelayLine(link, 2, DT, np.random.default_rng(0))
    got = []
    for k in range(10):
        line.send(k, k)
        msg = line.receive(k)
        got.append(None if msg is None else (msg[0], msg[1]))
    assert got == [None] * 3 + [(k - 3, k - 3) for k in range(3, 10)]


def _net(cfg, n=2, steps=40):
    model = VehicleModel(DT, Dynamics(tau_s=0.5))
    rngs = tuple(np.random.default_rng(i) for i in range(3))
    return Network(cfg, n, steps, model, VehicleLimits(), np.full(n + 1, 5.0), rngs)


def _state(k, n=2, v=15.0):
    p = 1.5 * k - 20.0 * np.arange(1, n + 1)
    return PlatoonState(DT * k, np.array([1.5 * k, v, 0.0]), p, np.full(n, v), np.zeros(n))


def test_downlink_delay_holds_the_command_sent_k_steps_before():
    cfg = CommsConfig(downlink=LinkConfig(delay_steps=2), fallback=FallbackConfig(hold_mode="hold"))
    net = _net(cfg)
    applied = [net.downlink(k, np.array([10.0 + k, 20.0 + k]), None, _state(k)) for k in range(8)]
    np.testing.assert_array_equal(applied[0], [15.0, 15.0])  # before any arrives: hold speed
    np.testing.assert_array_equal(applied[1], [15.0, 15.0])
    for k in range(2, 8):
        np.testing.assert_array_equal(applied[k], [10.0 + k - 2, 20.0 + k - 2])
    assert not net.log["fallback"].any()


def test_fallback_switches_on_after_hold_and_recovers():
    cfg = CommsConfig(downlink=LinkConfig(loss_prob=0.5), fallback=FallbackConfig(hold_s=0.3))
    net = _net(cfg, n=1)
    script = iter([k in range(5, 15) for k in range(40)])  # lost at steps 5..14
    net.down.loss.draw = lambda: np.array([next(script)])
    plan = np.array([[30.0], [31.0], [32.0], [33.0], [34.0]])  # the MPC's plan from now on
    out = [net.downlink(k, plan[0], plan, _state(k, n=1))[0] for k in range(20)]
    fb = net.log["fallback"][:20, 0]
    # Last command received at step 4; followed for hold_s = 3 steps (ages 1..3), the plan
    # played forward; local ACC from age 4 (step 8) to step 14; back at step 15.
    np.testing.assert_array_equal(np.flatnonzero(fb), np.arange(8, 15))
    assert out[5:8] == [31.0, 32.0, 33.0]
    assert out[15] == 30.0 and out[4] == 30.0
    # ACC by hand: gap 20 - 5 = 15 m, v = v_pred = 15: a = 0.2 (15 - 2 - 1.0 x 15) = -0.4,
    # u = v + a tau = 15 - 0.2.
    assert out[8] == pytest.approx(15.0 - 0.4 * 0.5)
    assert net.counts(20)["local_fallback_steps"] == 7
    assert net.counts(20)["downlink_losses"] == 10


def test_uplink_delay_is_predicted_forward_with_the_controllers_model():
    # The plant obeys the controller's model exactly: the prediction must equal the truth.
    model = VehicleModel(DT, Dynamics(tau_s=0.5))
    net = _net(CommsConfig(uplink=LinkConfig(delay_steps=2)))
    p, v, a = np.array([-20.0, -40.0]), np.array([15.0, 15.0]), np.zeros(2)
    for k in range(12):
        true = PlatoonState(DT * k, np.array([0.0, 15.0, 0.0]), p, v, a)
        est = net.uplink(k, true)
        np.testing.assert_allclose(est.x, true.x, atol=1e-9)
        assert list(net.log["state_age_steps"][k]) == [min(k, 2)] * 2
        u = np.array([15.0 + np.sin(k), 14.0])
        net.downlink(k, u, None, true)
        p, v, a = model.step(p, v, a, u)


def test_a_run_with_delay_and_bursty_loss_counts_everything():
    ge = GilbertElliott(p_good_to_bad=0.02, p_bad_to_good=0.18, loss_good=0.0, loss_bad=1.0)
    link = LinkConfig(delay_s=0.1, burst=ge)
    scen = dataclasses.replace(
        Scenario(name="c", duration_s=10.0), comms=CommsConfig(uplink=link, downlink=link)
    )
    r = run(scen, "mpc+q", ERROR_PRESETS["affine"], seed=1)
    assert r.status == "ok"
    f = r.steps[r.steps["vehicle"] >= 1]
    steps = f[f["time_s"] < 10.0 - 1e-9]  # no message at t_K
    assert r.metrics["uplink_losses"] == f["uplink_lost"].sum() > 0
    assert r.metrics["downlink_losses"] == steps["downlink_lost"].sum() > 0
    assert r.metrics["stale_state_steps"] == (f["state_age_steps"] > 0).sum()
    assert r.metrics["local_fallback_steps"] == f["fallback"].sum()
    assert (f.loc[f["time_s"] > 0, "state_age_steps"] >= 1).all()  # 1 step of delay at least


def test_with_a_late_uplink_the_learner_still_learns_from_measured_transitions():
    # One step of uplink delay, nothing lost: the controller's prediction over that step is its
    # own model, so only the measured transitions tell the learner about the error.
    scen = dataclasses.replace(
        Scenario(name="d", duration_s=15.0), comms=CommsConfig(uplink=LinkConfig(delay_steps=1))
    )
    err = dataclasses.replace(ERROR_PRESETS["affine"], noise_std_mps=0.0)
    m, q = (run(scen, c, err).metrics["CAE_p"] for c in ("mpc", "mpc+q"))
    assert q < 0.5 * m  # measured 0.32; without the measured transitions q == m
