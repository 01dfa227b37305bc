"""Residual learners: fuzzy memberships, the fuzzy-Q update, the MLP, and what they may read."""

import dataclasses

import numpy as np
import pytest
from reference_learners import fuzzy_q_update, memberships

from perl_sumo import run
from perl_sumo.control.residual import make_residual
from perl_sumo.control.residual.fuzzy_q import FuzzyQResidual, action_set
from perl_sumo.control.residual.mlp import MLP, MLPResidual
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.loop_settings import CommsConfig, GilbertElliott, LinkConfig
from perl_sumo.scenario.settings import Dynamics, FuzzyQConfig, MLPConfig


def test_memberships_sum_to_one_and_are_symmetric():
    e = np.random.default_rng(0).normal(scale=3.0, size=1000)
    mu = memberships(e, 7, 1.0)
    assert mu.shape == (1000, 7)
    assert mu.min() >= 0.0
    np.testing.assert_allclose(mu.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(memberships(-e, 7, 1.0), mu)
    np.testing.assert_allclose(memberships(np.array([0.0]), 7, 1.0)[0], [1, 0, 0, 0, 0, 0, 0])
    # tanh(atanh(0.25)) = 0.25 lies halfway between the centres 1/6 and 2/6.
    mid = memberships(np.array([np.arctanh(0.25)]), 7, 1.0)[0]
    np.testing.assert_allclose(mid, [0, 0.5, 0.5, 0, 0, 0, 0], atol=1e-12)


def test_action_set_spans_the_gains():
    np.testing.assert_allclose(action_set(1.0, 0.1), np.linspace(0, 1, 11))


def test_one_fuzzy_q_update_by_hand():
    q = np.array([[0.0, 1.0, 2.0], [0.5, -1.0, 0.0]])
    alpha = np.array([0.25, 0.75])
    chosen = np.array([2, 0])
    alpha_next = np.array([1.0, 0.0])
    # Q(x,a) = 0.25*2 + 0.75*0.5 = 0.875; V(x') = 1*max(0,1,2) + 0 = 2
    # delta = 0.3 + 0.9*2 - 0.875 = 1.225; q[0,2] += 0.5*1.225*0.25, q[1,0] += 0.5*1.225*0.75
    delta = fuzzy_q_update(q, alpha, chosen, 0.3, alpha_next, eta=0.5, gamma=0.9)
    assert delta == pytest.approx(1.225)
    assert q[0, 2] == pytest.approx(2.153125)
    assert q[1, 0] == pytest.approx(0.959375)
    assert q[0, 0] == 0.0 and q[0, 1] == 1.0 and q[1, 1] == -1.0 and q[1, 2] == 0.0


def _sparse(alpha: np.ndarray) -> list:
    """Dense memberships (I, L) as the learner keeps them: (label, weight) of the active rules."""
    return [tuple((j, w) for j, w in enumerate(row) if w != 0.0) for row in alpha.tolist()]


def test_batched_fuzzy_q_update_equals_the_rule_applied_in_turn():
    """The learner's update (only the active rules, in floats) is the rule, to rounding."""
    rng = np.random.default_rng(3)
    learner = FuzzyQResidual(
        FuzzyQConfig(), 4, VehicleModel(0.1, Dynamics()), -5.0, 3.0, 20, np.random.default_rng(0)
    )
    learner.q = rng.normal(size=learner.q.shape)
    reference, initial = learner.q.copy(), learner.q.copy()
    for _ in range(20):
        alpha = memberships(rng.normal(scale=2.0, size=4), 7, 1.0)
        alpha_next = memberships(rng.normal(scale=2.0, size=4), 7, 1.0)
        chosen = rng.integers(0, learner.actions.size, size=(4, 7))
        reward = -np.abs(rng.normal(size=4))
        learner._batch.append(
            (_sparse(alpha), chosen.tolist(), reward.tolist(), _sparse(alpha_next))
        )
        for i in range(4):
            fuzzy_q_update(
                reference, alpha[i], chosen[i], float(reward[i]), alpha_next[i], eta=0.5, gamma=0.9
            )
    learner.update()
    np.testing.assert_allclose(learner.q, reference, rtol=0, atol=1e-13)
    assert np.abs(reference - initial).max() > 0.01  # the table did move


def test_mlp_identity_after_pretraining():
    m = MLPResidual(
        MLPConfig(), VehicleModel(0.1, Dynamics()), 0.0, 40.0, 20, np.random.default_rng(0)
    )
    u = np.linspace(0.0, 40.0, 401)
    assert np.abs(m.predict(u) - u).max() < 0.1  # m/s over the whole speed range


def test_mlp_gradient_matches_finite_differences():
    rng = np.random.default_rng(3)
    net = MLP((5, 4), rng)
    x, y = rng.normal(size=12), rng.normal(size=12)
    _, grads = net.loss_and_grad(x, y)
    h = 1e-6
    for p, g in zip(net.params, grads, strict=True):
        for idx in np.ndindex(p.shape):
            old = p[idx]
            p[idx] = old + h
            up = net.loss_and_grad(x, y)[0]
            p[idx] = old - h
            down = net.loss_and_grad(x, y)[0]
            p[idx] = old
            assert g[idx] == pytest.approx((up - down) / (2 * h), rel=1e-5, abs=1e-9)


class _Poisoned:
    """Stands in for the injected error: any read of it fails the test."""

    def __getattr__(self, name):
        raise AssertionError(f"a learner read the injected error ({name})")


@pytest.mark.parametrize("name", ["q", "nn", "none"])
def test_learners_never_read_the_injected_error(cfg, name):
    s = cfg.scenario("paper-s1")
    learner = make_residual(name, s, _Poisoned(), np.random.default_rng(0))
    n = s.followers
    state = PlatoonState(
        0.0, np.array([0.0, 15.0, 0.0]), -20.0 * np.arange(1, n + 1), np.full(n, 15.0), np.zeros(n)
    )
    sent = []
    for k in range(45):  # through two updates
        u = learner.command(np.full(n, 15.0), state)
        sent.append(u)
        nxt = PlatoonState(0.1 * (k + 1), state.leader, state.p + 1.5, state.v, np.full(n, 2.0))
        learner.observe(state, np.full(n, 15.0), u, nxt)
        state = nxt
    # It learned from measurements alone: a_{k+1} = 2 m/s^2 at v = 15 m/s means the realised
    # command 15 + 2 tau = 16 m/s exceeds the MPC's 15, so a learner must send less than 15.
    last = sent[-1]
    if name == "none":
        np.testing.assert_array_equal(last, 15.0)
    else:
        assert np.all(last < 15.0 - 0.05), last


@pytest.mark.parametrize("controller", ["mpc+q", "mpc+nn"])
def test_learners_reduce_the_tracking_error(cfg, controller):
    s = cfg.scenario("paper-s1")
    base = run(s, "mpc", cfg.error("affine"), seed=0).metrics["CAE_p"]
    learnt = run(s, controller, cfg.error("affine"), seed=0)
    assert learnt.metrics["CAE_p"] < 0.5 * base
    # Late in the run the residual approaches the inverse of the error at 15 m/s:
    # u = (15 - 0.1) / 1.1 = 13.545, i.e. a residual of about -1.45 m/s.
    late = learnt.steps[(learnt.steps.vehicle >= 1) & (learnt.steps.time_s > 10.0)]
    assert late["residual_mps"].mean() == pytest.approx(-1.45, abs=0.4)


def test_q_learner_leaves_the_command_alone_without_error(cfg):
    r = run(cfg.scenario("paper-s1"), "mpc+q", cfg.error("none"), seed=0)
    assert r.metrics["MAE_p"] < 1e-6
    assert np.nanmax(np.abs(r.steps["residual_mps"])) < 1e-9


def test_fuzzy_q_config_refuses_unstable_gains():
    with pytest.raises(ValueError, match="max_gain"):
        FuzzyQConfig(max_gain=3.0)


# ----------------------------------------------------------- learners over a real link

_BURSTY = GilbertElliott(p_good_to_bad=0.02, p_bad_to_good=0.18)  # 10% loss, bursts of 5.6 steps
_LINK = LinkConfig(delay_s=0.1, burst=_BURSTY)


def _over_the_link(scenario):
    return dataclasses.replace(scenario, comms=CommsConfig(uplink=_LINK, downlink=_LINK))


def test_without_error_the_q_learner_learns_nothing_from_fallbacks(cfg):
    # No actuation error: every vehicle realises exactly the command it acted on, so there is
    # nothing to learn, even while a vehicle drives on an old plan or its local ACC (whose
    # commands differ from the learner's). Before the learners were told the command each
    # vehicle acted on, they took that difference for an actuation error (residual 0.45 m/s).
    r = run(_over_the_link(cfg.scenario("paper-s2")), "mpc+q", cfg.error("none"), seed=1)
    assert r.status == "ok" and r.metrics["local_fallback_steps"] > 0
    assert np.nanmax(np.abs(r.steps["residual_mps"])) < 1e-9


def test_with_delay_and_bursty_loss_the_learners_still_beat_the_mpc(cfg):
    # 0.1 s delay and 10% bursty loss both ways, S2, affine error, seed 1: measured CAE_p
    # M 904, M+N 412, M+Q 223 (before the fix M+Q 1862: it learned the fallback's commands).
    scen = _over_the_link(cfg.scenario("paper-s2"))
    cae = {
        c: run(scen, c, cfg.error("affine"), seed=1).metrics["CAE_p"]
        for c in ("mpc", "mpc+nn", "mpc+q")
    }
    assert cae["mpc+q"] < 0.5 * cae["mpc"]
    assert cae["mpc+nn"] < cae["mpc"]


def _q_learner(n=2):
    learner = FuzzyQResidual(
        FuzzyQConfig(greedy_prob=1.0),
        n,
        VehicleModel(0.1, Dynamics()),
        -5.0,
        3.0,
        20,
        np.random.default_rng(0),
    )
    learner.q[:, -1] = 1.0  # every rule picks the largest gain, 1
    learner._greedy = np.argmax(learner.q, axis=1).tolist()
    return learner


def _state(v, a, t=0.0):
    n = len(v)
    return PlatoonState(t, np.array([0.0, 15.0, 0.0]), -20.0 * np.arange(1, n + 1), v, a)


def test_q_learner_learns_the_actuator_not_the_command_the_vehicle_replaced():
    # tau 0.5 s: realised = v + a tau. Both vehicles were sent 12 m/s. Vehicle 1 acted on it and
    # realised 10 + 2 x 0.5 = 11: error 12 - 11 = 1. Vehicle 2 acted on its fallback's 14 m/s and
    # realised 10 + 8 x 0.5 = 14 exactly: no actuator error, error 0.
    learner = _q_learner()
    u = np.full(2, 12.0)
    learner.command(u, _state(np.full(2, 10.0), np.zeros(2)))
    learner.observe(
        _state(np.full(2, 10.0), np.zeros(2)),
        u,
        u,
        _state(np.full(2, 10.0), np.array([2.0, 8.0]), 0.1),
        executed=np.array([12.0, 14.0]),
        measured=np.array([True, True]),
    )
    np.testing.assert_allclose(learner.error, [1.0, 0.0], atol=1e-12)
    # gain 1 x error 1, clipped to a_max dt = 0.3 m/s; vehicle 2 does not move
    learner.command(u, _state(np.full(2, 10.0), np.zeros(2), 0.1))
    np.testing.assert_allclose(learner.residual, [0.3, 0.0], atol=1e-12)


def test_q_learner_holds_where_the_transition_was_predicted_not_measured():
    # Vehicle 2's uplink message was lost: its "transition" is the controller's own prediction
    # (error 3 here) and must neither move its residual nor enter the learner's data.
    learner = _q_learner()
    u = np.full(2, 12.0)
    learner.command(u, _state(np.full(2, 10.0), np.zeros(2)))
    learner.observe(
        _state(np.full(2, 10.0), np.zeros(2)),
        u,
        u,
        _state(np.full(2, 10.0), np.array([2.0, -2.0]), 0.1),  # realised 11 and 9
        executed=u,
        measured=np.array([True, False]),
    )
    np.testing.assert_allclose(learner.error, [1.0, 0.0], atol=1e-12)
    learner.command(u, _state(np.full(2, 10.0), np.zeros(2), 0.1))
    np.testing.assert_allclose(learner.residual, [0.3, 0.0], atol=1e-12)
    assert [len(row[2]) for row in learner._batch] == [1]  # one measured transition kept


def test_q_learner_does_not_wind_up_while_the_command_is_at_the_speed_floor():
    # A follower stands at a red light while the MPC asks for -2 m/s (a speed no vehicle can
    # take): realised 0, error -2 every step. Learning from that would wind the residual down
    # by a_min dt = 0.5 m/s a step to -5 m/s, and the first 1.5 m/s of the green would be sent
    # as 0: the follower would stay put while its leader drives off.
    learner = _q_learner(n=1)
    stopped = _state(np.zeros(1), np.zeros(1))
    for k in range(20):
        sent = learner.command(np.array([-2.0]), stopped)
        assert sent[0] == 0.0
        learner.observe(stopped, np.array([-2.0]), sent, _state(np.zeros(1), np.zeros(1), k))
    assert learner.residual == [0.0]
    assert learner.command(np.array([1.5]), stopped)[0] == 1.5
    # An error above the floor is learned: a residual of -2 that holds a green's 1.5 m/s at 0
    # (realised 0, error +1.5) is lifted.
    learner.residual = [-2.0]
    sent = learner.command(np.array([1.5]), stopped)
    assert sent[0] == 0.0
    learner.observe(stopped, np.array([1.5]), sent, _state(np.zeros(1), np.zeros(1), 21))
    learner.command(np.array([1.5]), stopped)
    assert learner.residual[0] > -2.0


def test_q_learner_learns_where_the_vehicle_limits_clipped_the_acceleration():
    # Both followers realised 11 of a sent 12 m/s; follower 1's acceleration was clipped by its
    # limits. The clip is most often the actuation error's own doing, so unlike the MLP the
    # fuzzy-Q learner learns it: both errors of 1 are measured and both residuals move.
    learner = _q_learner()
    u = np.full(2, 12.0)
    learner.command(u, _state(np.full(2, 10.0), np.zeros(2)))
    learner.observe(
        _state(np.full(2, 10.0), np.zeros(2)),
        u,
        u,
        _state(np.full(2, 10.0), np.full(2, 2.0), 0.1),  # realised 11 each
        limited=np.array([True, False]),
    )
    np.testing.assert_allclose(learner.error, [1.0, 1.0], atol=1e-12)
    learner.command(u, _state(np.full(2, 10.0), np.zeros(2), 0.1))
    np.testing.assert_allclose(learner.residual, [0.3, 0.3], atol=1e-12)


def test_mlp_leaves_out_the_steps_the_vehicle_limits_clipped():
    # Two followers, one step: follower 1 was clipped by its limits, follower 2 was not and
    # was not measured either: no pair to learn from; then follower 2 alone gives one pair.
    m = MLPResidual(
        MLPConfig(), VehicleModel(0.1, Dynamics()), 0.0, 40.0, 20, np.random.default_rng(0)
    )
    before, after = _state(np.full(2, 10.0), np.zeros(2)), _state(np.full(2, 10.0), np.ones(2))
    u = np.full(2, 12.0)
    m.observe(
        before,
        u,
        u,
        after,
        executed=u,
        measured=np.array([True, False]),
        limited=np.array([True, False]),
    )
    assert m.pairs()[0].size == 0
    m.observe(
        before,
        u,
        u,
        after,
        executed=u,
        measured=np.array([True, True]),
        limited=np.array([True, False]),
    )
    x, y = m.pairs()
    assert x.size == y.size == 1  # none from the first step, one from the second
    # the pair kept: realised 10 + 1 x 0.5 = 10.5 m/s -> sent 12 m/s, scaled by (u - 20) / 20
    assert x[0] == pytest.approx(-0.475) and y[0] == pytest.approx(-0.4)


def _fed_mlp(max_pairs, steps, followers=3, seed=0):
    # one update every 10 steps; the command sent at step k by follower i is 100 k + i [m/s]
    # (before scaling): each pair names its step and follower
    cfg = MLPConfig(max_pairs=max_pairs, epochs_per_update=1)
    m = MLPResidual(cfg, VehicleModel(0.1, Dynamics()), -1.0, 1.0, 10, np.random.default_rng(seed))
    fits = []
    m.net.fit = lambda x, y, iterations, lr: fits.append(y.copy())
    state = _state(np.zeros(followers), np.zeros(followers))
    for k in range(steps):
        sent = 100.0 * k + np.arange(followers)
        m.observe(state, sent, sent, state)
    return fits


def test_mlp_fits_on_every_pair_in_arrival_order_until_the_set_is_full():
    fits = _fed_mlp(max_pairs=100, steps=30)  # 90 pairs: never full
    assert len(fits) == 3
    np.testing.assert_array_equal(fits[-1], (100.0 * np.arange(30)[:, None] + np.arange(3)).ravel())
    np.testing.assert_array_equal(_fed_mlp(None, 30)[-1], fits[-1])


def test_mlp_training_set_is_a_bounded_uniform_sample_of_the_whole_run():
    fits = _fed_mlp(max_pairs=100, steps=1000)  # 3000 pairs seen, 100 kept
    kept = fits[-1]
    assert kept.size == 100 and np.unique(kept).size == 100
    step, follower = np.divmod(kept, 100.0)
    assert set(follower) <= {0.0, 1.0, 2.0} and step.min() >= 0 and step.max() <= 999
    # uniform over the run (algorithm R): the kept steps' mean is near the run's middle, and
    # the sample reaches both ends (a sliding window or no replacement would not)
    assert 400 <= step.mean() <= 600 and step.min() < 200 and step.max() > 800
    np.testing.assert_array_equal(_fed_mlp(100, 1000)[-1], kept)  # seeded: the same sample
    assert not np.array_equal(_fed_mlp(100, 1000, seed=1)[-1], kept)
    assert _fed_mlp(None, 1000)[-1].size == 3000  # no limit: every pair
