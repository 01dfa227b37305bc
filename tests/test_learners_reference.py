"""The learners against their reference forms (``tests/reference_learners.py``): the same
numbers to rounding, the same random draws, and the MLP's arithmetic free of BLAS."""

import numpy as np
import pytest
from reference_learners import VectorisedFuzzyQ, memberships, mlp_loss_and_grad, textbook_adam

from perl_sumo.control.residual.fuzzy_q import FuzzyQResidual, sparse_memberships
from perl_sumo.control.residual.mlp import MLP, MLPResidual
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.settings import Dynamics, FuzzyQConfig, MLPConfig


def _dense(rows, labels):
    out = np.zeros((len(rows), labels))
    for i, row in enumerate(rows):
        for j, w in row:
            out[i, j] = w
    return out


def test_sparse_memberships_are_the_dense_formula():
    rng = np.random.default_rng(5)
    centres = np.linspace(0.0, 1.0, 7)
    exact = np.arctanh(centres[:-1])  # errors squashed onto the centres
    e = np.concatenate(
        [
            rng.normal(scale=2.0, size=20000),
            rng.normal(scale=1e-6, size=200),
            exact,
            -exact,
            np.nextafter(exact, 1.0),
            [0.0, -0.0, 40.0, -np.inf, np.inf],
        ]
    )
    for labels, scale in ((7, 1.0), (2, 0.5), (5, 0.3), (11, 2.0)):
        dense = memberships(e, labels, scale)
        rows = sparse_memberships(e, labels, scale)
        np.testing.assert_allclose(_dense(rows, labels), dense, rtol=0, atol=1e-15)
        assert all(w > 0.0 for row in rows for _, w in row)  # only the active rules
        assert all(len(row) <= 2 for row in rows[:20000])
        np.testing.assert_allclose(_dense(rows, labels).sum(axis=1), 1.0, atol=1e-12)
    nan = sparse_memberships(np.array([np.nan]), 7, 1.0)[0]
    assert [j for j, _ in nan] == list(range(7)) and all(np.isnan(w) for _, w in nan)


def _state(v, a, t=0.0):
    return PlatoonState(t, np.array([0.0, 15.0, 0.0]), -20.0 * np.arange(1, v.size + 1), v, a)


@pytest.mark.parametrize("greedy_prob", [0.7, 0.93])
@pytest.mark.parametrize("link, nan_at", [(False, None), (True, None), (False, 300), (True, 300)])
def test_fuzzy_q_is_the_vectorised_rule(link, nan_at, greedy_prob):
    """Hundreds of random transitions (noisy errors, stale and lost messages over a link, a NaN
    measurement): the commands, residuals, errors and Q table of the reference to rounding,
    with the same exploration draws (the generators end in the same state)."""
    cfg = FuzzyQConfig(greedy_prob=greedy_prob)
    n, model = 4, VehicleModel(0.1, Dynamics())
    lib = FuzzyQResidual(cfg, n, model, -5.0, 3.0, 7, np.random.default_rng(11))
    ref = VectorisedFuzzyQ(cfg, n, model, lib.actions, -5.0, 3.0, 7, np.random.default_rng(11))
    data = np.random.default_rng(2)
    close = {"rtol": 1e-12, "atol": 1e-12, "equal_nan": True}
    for k in range(400):
        u = data.uniform(0.0, 30.0, n)
        u[0] = 0.0 if k % 50 == 0 else u[0]  # the command clipped at 0
        state = _state(data.uniform(0.0, 30.0, n), data.normal(size=n), 0.1 * k)
        out = lib.command(u, state)
        np.testing.assert_allclose(out, ref.command(u), **close)
        np.testing.assert_allclose(lib.residual, ref.residual, **close)
        nxt = _state(state.v, data.normal(scale=3.0, size=n), 0.1 * (k + 1))
        if k == nan_at:
            nxt.a[1] = np.nan  # from here on NaN spreads through the learner
        if link:
            executed = np.where(data.random(n) < 0.2, data.uniform(0.0, 30.0, n), out)
            measured = data.random(n) < 0.7
            measured[1] |= k == nan_at  # the NaN is measured
            limited = data.random(n) < 0.05  # clipped by the vehicle's limits
            lib.observe(state, u, out, nxt, executed=executed, measured=measured, limited=limited)
            ref.observe(state, u, out, nxt, executed=executed, measured=measured, limited=limited)
        else:
            lib.observe(state, u, out, nxt)
            ref.observe(state, u, out, nxt)
        np.testing.assert_allclose(lib.error, ref.error, **close)
        np.testing.assert_allclose(lib.q, ref.q, **close)
        if k == 299:
            assert np.abs(lib.q).max() > 0.1  # the table did learn
    assert np.isnan(lib.q).any() == (nan_at is not None)
    # The library drew whole blocks of steps ahead; the reference, drawing for those steps
    # too, ends with its generator in the same state: the same draws were made.
    while lib._ahead:
        lib._ahead.pop()
        ref.command(np.zeros(n))
    assert lib.rng.random() == ref.rng.random()


@pytest.mark.parametrize("hidden", [(16, 16), (8,), (5, 7, 3), (1,), (16, 16, 16)])
def test_mlp_gradient_and_adam_are_the_textbooks(hidden):
    """The gradient equals the BLAS textbook's to rounding, and a short fit (Adam's state
    carried over growing sets of odd sizes) stays within 1e-9 of textbook Adam: a longer one
    may drift further, as two summation orders do under full-batch Adam."""
    data = np.random.default_rng(5)
    net = MLP(hidden, np.random.default_rng(3))
    params = [p.copy() for p in net.params]
    x = data.uniform(-1.0, 1.0, 333)
    y = 1.1 * x + data.normal(scale=0.05, size=x.size)
    loss, grads = net.loss_and_grad(x, y)
    want_loss, want = mlp_loss_and_grad(params, x, y)
    assert loss == pytest.approx(want_loss, rel=1e-13)
    for g, w in zip(grads, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-10, atol=1e-15)
    state = None
    for n in (1, 2, 17, 64, 81, 333):
        x = data.uniform(-1.0, 1.0, n)
        y = 1.1 * x + data.normal(scale=0.05, size=n)
        got = net.fit(x, y, 5, 0.01)
        expected, state = textbook_adam(params, x, y, 5, 0.01, state)
        assert got == pytest.approx(expected, rel=1e-9)
        for p, q in zip(net.params, params, strict=True):
            np.testing.assert_allclose(p, q, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(net.forward(x), mlp_forward(params, x), rtol=1e-12, atol=1e-14)
    assert np.isnan(net.fit(x, y, 0, 0.01))


def mlp_forward(params, x):
    h = x[:, None]
    layers = len(params) // 2
    for j in range(layers):
        h = h @ params[2 * j] + params[2 * j + 1]
        if j < layers - 1:
            h = np.maximum(h, 0.0)
    return h[:, 0]


def test_mlp_residual_refits_on_every_pair_it_kept():
    """A run's worth of steps (some pairs left out over a link): the training set is the
    measured pairs in arrival order, and each refit is a fit on exactly that set."""
    model, cfg = VehicleModel(0.1, Dynamics()), MLPConfig(pretrain_epochs=50, epochs_per_update=20)
    lib = MLPResidual(cfg, model, 0.0, 40.0, 5, np.random.default_rng(6))
    ref = MLP(cfg.hidden, np.random.default_rng(6))
    grid = np.linspace(-1.0, 1.0, 201)
    ref.fit(grid, grid, 50, cfg.learning_rate)
    xs, ys, data = [], [], np.random.default_rng(8)
    for k in range(1, 121):
        v, a, u = data.uniform(5, 30, 4), data.normal(size=4), data.uniform(5, 30, 4)
        measured = data.random(4) < 0.8
        lib.observe(_state(v, a), u, u, _state(v, a), executed=u, measured=measured)
        xs.append((model.realised_command(v, a)[measured] - 20.0) / 20.0)
        ys.append((u[measured] - 20.0) / 20.0)
        if k % 5 == 0:
            ref.fit(np.concatenate(xs), np.concatenate(ys), 20, 0.01)
            np.testing.assert_allclose(lib.net.flat, ref.flat, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lib.pairs()[0], np.concatenate(xs), rtol=1e-15)
    np.testing.assert_allclose(lib.pairs()[1], np.concatenate(ys), rtol=1e-15)


def test_learners_of_one_seed_start_from_the_same_pretrained_network():
    """The identity pre-training is a function of the drawn network alone: two learners of
    one seed start alike, and training one leaves the other (and a third) untouched."""
    model = VehicleModel(0.1, Dynamics())
    cfg = MLPConfig(pretrain_epochs=200)
    a, b = (MLPResidual(cfg, model, 0.0, 40.0, 5, np.random.default_rng(42)) for _ in range(2))
    np.testing.assert_array_equal(a.net.flat, b.net.flat)
    np.testing.assert_array_equal(a.net.moments, b.net.moments)
    assert a.pretrain_loss == b.pretrain_loss and a.net.adam_steps == b.net.adam_steps == 200
    before = b.net.flat.copy()
    a.net.fit(np.linspace(-1, 1, 50), np.linspace(0, 1, 50), 30, 0.01)
    np.testing.assert_array_equal(b.net.flat, before)
    c = MLPResidual(cfg, model, 0.0, 40.0, 5, np.random.default_rng(42))
    np.testing.assert_array_equal(c.net.flat, before)
    other = MLPResidual(cfg, model, 0.0, 40.0, 5, np.random.default_rng(43))
    assert not np.array_equal(other.net.flat, before)
