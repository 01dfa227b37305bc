"""The learners' fast paths equal the straightforward NumPy arithmetic bit for bit.

The reference implementations below are the learners as they were written before the per-step
work moved to Python floats (fuzzy-Q) and preallocated buffers (MLP); the fast paths must give
exactly the same numbers, random draws included.
"""

import numpy as np
import pytest
import threadpoolctl

from perl_sumo.control.residual.fuzzy_q import (
    EXPLORE_BLOCK,
    FuzzyQResidual,
    memberships,
    sparse_memberships,
)
from perl_sumo.control.residual.mlp import MLP, MLPResidual
from perl_sumo.platoon.model import Dynamics, VehicleModel
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.settings import FuzzyQConfig, MLPConfig


class _VectorisedFuzzyQ:
    """The fuzzy-Q learner's command/observe/update in NumPy, as first written."""

    def __init__(self, cfg, n, model, a_min, a_max, every, rng):
        self.cfg, self.model, self.rng, self.every = cfg, model, rng, every
        self.actions = FuzzyQResidual(cfg, n, model, a_min, a_max, every, rng).actions
        self.bounds = (a_min * model.dt_s, a_max * model.dt_s)
        self.q = np.zeros((cfg.labels, self.actions.size))
        self.tie = -1e-9 * self.actions
        self.greedy = np.argmax(self.q + self.tie, axis=1)
        self.residual, self.error = np.zeros(n), np.zeros(n)
        self.stale, self.pending, self.batch, self.steps = None, None, [], 0

    def alpha(self, e):
        return memberships(e, self.cfg.labels, self.cfg.error_scale_mps)

    def command(self, u_mpc):
        alpha = self.alpha(self.error)
        chosen = np.repeat(self.greedy[None, :], self.error.size, axis=0)
        explore = self.rng.random(chosen.shape) >= self.cfg.greedy_prob
        if explore.any():
            chosen[explore] = self.rng.integers(0, self.actions.size, size=int(explore.sum()))
        gain = (alpha * self.actions[chosen]).sum(axis=1)
        lo, hi = self.bounds
        inc = np.minimum(np.maximum(gain * self.error, lo), hi)
        if self.stale is not None:
            inc = np.where(self.stale, 0.0, inc)
        b = self.cfg.max_residual_mps
        self.residual = np.minimum(np.maximum(self.residual + inc, -b), b)
        self.pending = (alpha, chosen, self.stale)
        return np.maximum(np.asarray(u_mpc, dtype=float) + self.residual, 0.0)

    def observe(self, state, u_mpc, u_cmd, next_state, executed=None, measured=None):
        realised = self.model.realised_command(state.v, next_state.a)
        alpha, chosen, stale = self.pending
        if executed is None and measured is None:
            error = u_mpc - realised
            self.batch.append((alpha, chosen, -np.abs(error), self.alpha(error)))
        else:
            if executed is not None:
                realised = realised + (u_cmd - executed)
            error = u_mpc - realised
            fresh = np.ones(error.shape, bool) if measured is None else measured
            keep = fresh if stale is None else fresh & ~stale
            self.batch.append(
                (alpha[keep], chosen[keep], -np.abs(error[keep]), self.alpha(error[keep]))
            )
            error = np.where(fresh, error, self.error)
            self.stale = None if fresh.all() else ~fresh
        self.error, self.pending = error, None
        self.steps += 1
        if self.steps % self.every == 0:
            self.update()

    def update(self):
        eta, gamma = self.cfg.learning_rate, self.cfg.discount
        q = self.q.tolist()
        best = [max(row) for row in q]
        for alpha, chosen, reward, alpha_next in self.batch:
            for a, c, r, a_next in zip(
                alpha.tolist(), chosen.tolist(), reward.tolist(), alpha_next.tolist(), strict=True
            ):
                active = [j for j, w in enumerate(a) if w != 0.0]
                q_sa = 0.0
                for j in active:
                    q_sa += a[j] * q[j][c[j]]
                v_next = 0.0
                for j, w in enumerate(a_next):
                    if w != 0.0:
                        v_next += w * best[j]
                delta = r + gamma * v_next - q_sa
                for j in active:
                    row = q[j]
                    row[c[j]] += eta * delta * a[j]
                    best[j] = max(row)
        self.q = np.array(q)
        self.greedy = np.argmax(self.q + self.tie, axis=1)
        self.batch.clear()


def _dense(rows, labels):
    out = np.zeros((len(rows), labels))
    for i, row in enumerate(rows):
        for j, w in row:
            out[i, j] = w
    return out


def test_sparse_memberships_equal_the_dense_formula_bit_for_bit():
    rng = np.random.default_rng(5)
    centres = np.linspace(0.0, 1.0, 7)
    exact = np.arctanh(centres[:-1])  # errors squashed exactly onto the centres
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
        assert np.array_equal(_dense(rows, labels), dense)  # bit for bit (no NaN here)
        assert all(w != 0.0 for row in rows for _, w in row)  # only the active rules
        assert all(len(row) <= 2 for row in rows[:20000])
    nan = sparse_memberships(np.array([np.nan]), 7, 1.0)[0]
    assert [j for j, _ in nan] == list(range(7)) and all(np.isnan(w) for _, w in nan)
    assert np.isnan(memberships(np.array([np.nan]), 7, 1.0)).all()


def _state(v, a, t=0.0):
    return PlatoonState(t, np.array([0.0, 15.0, 0.0]), -20.0 * np.arange(1, v.size + 1), v, a)


@pytest.mark.parametrize("greedy_prob", [0.7, 0.93])
@pytest.mark.parametrize("link, nan_at", [(False, None), (True, None), (False, 300), (True, 300)])
def test_fuzzy_q_command_observe_update_equal_the_vectorised_form(link, nan_at, greedy_prob):
    """Hundreds of random transitions (noisy errors, stale and lost messages over a link, a NaN
    measurement): the same commands, residuals, errors, Q table and generator state, bit for
    bit. At greedy_prob 0.7 most steps draw more than 3 exploring gains (one call with size),
    at 0.93 most draw 3 or fewer (scalar calls): both must draw what the vectorised form does."""
    cfg = FuzzyQConfig(greedy_prob=greedy_prob)
    n, model = 4, VehicleModel(0.1, Dynamics())
    fast = FuzzyQResidual(cfg, n, model, -5.0, 3.0, 7, np.random.default_rng(11))
    slow = _VectorisedFuzzyQ(cfg, n, model, -5.0, 3.0, 7, np.random.default_rng(11))
    data = np.random.default_rng(2)
    for k in range(400):
        u = data.uniform(0.0, 30.0, n)
        u[0] = 0.0 if k % 50 == 0 else u[0]  # the command clipped at 0
        state = _state(data.uniform(0.0, 30.0, n), data.normal(size=n), 0.1 * k)
        out_fast, out_slow = fast.command(u, state), slow.command(u)
        assert np.array_equal(out_fast, out_slow, equal_nan=True)
        assert np.array_equal(np.array(fast.residual), slow.residual, equal_nan=True)
        nxt = _state(state.v, data.normal(scale=3.0, size=n), 0.1 * (k + 1))
        if k == nan_at:
            nxt.a[1] = np.nan  # from here on NaN spreads through the learner, alike in both
        if link:
            executed = np.where(data.random(n) < 0.2, data.uniform(0.0, 30.0, n), out_fast)
            measured = data.random(n) < 0.7
            measured[1] |= k == nan_at  # the NaN is measured
            fast.observe(state, u, out_fast, nxt, executed=executed, measured=measured)
            slow.observe(state, u, out_slow, nxt, executed=executed, measured=measured)
        else:
            fast.observe(state, u, out_fast, nxt)
            slow.observe(state, u, out_slow, nxt)
        assert np.array_equal(np.array(fast.error), slow.error, equal_nan=True)
        assert np.array_equal(fast.q, slow.q, equal_nan=True)
        if k == 299:
            assert np.abs(fast.q).max() > 0.1  # the table did learn
    assert np.isnan(fast.q).any() == (nan_at is not None)
    # The same draws were made: the fast learner drew its exploration for whole blocks of
    # steps; the vectorised one, drawing for those steps too, ends in the same state.
    assert 0 < len(fast._ahead) < EXPLORE_BLOCK
    for _ in fast._ahead:
        slow.command(np.zeros(n))
    assert fast.rng.random() == slow.rng.random()


def _fit_as_first_written(net: MLP, x, y, iterations, lr):
    """MLP.fit as first written: the gradient per parameter, concatenated every iteration."""
    b1, b2, eps = 0.9, 0.999, 1e-8
    diff = np.full(1, np.nan)
    p, m, v = net._flat, net._m, net._v
    for _ in range(iterations):
        diff, grads = net._residual_and_grad(x, y)
        g = np.concatenate([gj.ravel() for gj in grads])
        net._t += 1
        m *= b1
        m += (1 - b1) * g
        v *= b2
        v += (1 - b2) * g * g
        p -= lr * (m / (1 - b1**net._t)) / (np.sqrt(v / (1 - b2**net._t)) + eps)
    return 0.5 * float(np.mean(diff * diff))


@pytest.mark.parametrize("hidden", [(16, 16), (8,), (5, 7, 3)])
def test_mlp_fit_equals_the_concatenating_version_bit_for_bit(hidden):
    data = np.random.default_rng(4)
    fast, slow = MLP(hidden, np.random.default_rng(9)), MLP(hidden, np.random.default_rng(9))
    for n in (1, 7, 80, 333):  # a growing data set, refitted: Adam's state carries over
        x = data.uniform(-1.0, 1.0, n)
        y = 1.1 * x + data.normal(scale=0.05, size=n)
        assert fast.fit(x, y, 30, 0.01) == _fit_as_first_written(slow, x, y, 30, 0.01)
        assert np.array_equal(fast._flat, slow._flat)
        assert np.array_equal(fast._m, slow._m) and np.array_equal(fast._v, slow._v)
    assert np.array_equal(fast.forward(x), slow.forward(x))
    assert np.isnan(fast.fit(x, y, 0, 0.01))


def test_mlp_residual_on_its_growing_buffer_equals_refits_on_the_concatenated_pairs():
    """A run's worth of steps (some pairs left out over a link): the refits on the appended
    buffer give the network the concatenating learner gave it, bit for bit."""
    model, cfg = VehicleModel(0.1, Dynamics()), MLPConfig(pretrain_epochs=50, epochs_per_update=20)
    fast = MLPResidual(cfg, model, 0.0, 40.0, 5, np.random.default_rng(6))
    slow = MLP(cfg.hidden, np.random.default_rng(6))
    _fit_as_first_written(slow, *(2 * [np.linspace(-1.0, 1.0, 201)]), 50, cfg.learning_rate)
    xs, ys, data = [], [], np.random.default_rng(8)
    for k in range(1, 121):  # 120 steps x 4 followers: the buffer grows past 64 pairs thrice
        v, a, u = data.uniform(5, 30, 4), data.normal(size=4), data.uniform(5, 30, 4)
        measured = data.random(4) < 0.8
        fast.observe(_state(v, a), u, u, _state(v, a), executed=u, measured=measured)
        xs.append((model.realised_command(v, a)[measured] - 20.0) / 20.0)
        ys.append((u[measured] - 20.0) / 20.0)
        if k % 5 == 0:
            _fit_as_first_written(slow, np.concatenate(xs), np.concatenate(ys), 20, 0.01)
            assert np.array_equal(fast.net._flat, slow._flat)
    assert np.array_equal(fast.pairs()[0], np.concatenate(xs))
    assert np.array_equal(fast.pairs()[1], np.concatenate(ys))


def _bits(a):
    return np.asarray(a, dtype=float).view(np.uint64)


def _textbook_adam(net: MLP, x, y, iterations, lr):
    """Full-batch Adam on :meth:`MLP.loss_and_grad`, one parameter array at a time."""
    b1, b2, eps = 0.9, 0.999, 1e-8
    sizes = np.cumsum([0] + [q.size for q in net.params])
    loss = np.nan
    for _ in range(iterations):
        loss, grads = net.loss_and_grad(x, y)
        net._t += 1
        for q, g, i, j in zip(net.params, grads, sizes[:-1], sizes[1:], strict=True):
            m, v = net._m[i:j].reshape(q.shape), net._v[i:j].reshape(q.shape)
            m[...] = b1 * m + (1 - b1) * g
            v[...] = b2 * v + (1 - b2) * g * g
            q -= lr * (m / (1 - b1**net._t)) / (np.sqrt(v / (1 - b2**net._t)) + eps)
    return loss


@pytest.mark.parametrize("hidden", [(16, 16), (8,), (5, 7, 3), (2,), (1,), (16, 16, 16)])
def test_mlp_fit_equals_textbook_adam_bit_for_bit(hidden):
    """Whichever gradient `fit` takes (the fused products or the buffered ones), its parameters,
    Adam's moments and the loss are the textbook's, bit for bit, on growing sets of odd sizes."""
    data = np.random.default_rng(5)
    fast, slow = MLP(hidden, np.random.default_rng(3)), MLP(hidden, np.random.default_rng(3))
    grid = np.linspace(-1.0, 1.0, 201)
    assert _bits(fast.fit(grid, grid, 40, 0.01)) == _bits(
        _textbook_adam(slow, grid, grid, 40, 0.01)
    )
    for n in (1, 2, 3, 17, 63, 64, 81, 333, 561, 1000):
        x = data.uniform(-1.0, 1.0, n)
        y = 1.1 * x + data.normal(scale=0.05, size=n)
        assert _bits(fast.fit(x, y, 7, 0.01)) == _bits(_textbook_adam(slow, x, y, 7, 0.01))
        assert np.array_equal(_bits(fast._flat), _bits(slow._flat))
        assert np.array_equal(_bits(fast._mv), _bits(slow._mv))
    assert np.array_equal(_bits(fast.forward(x)), _bits(slow.forward(x)))


def _numpy_blas_architecture():
    """The kernel family numpy's OpenBLAS runs (None: another BLAS)."""
    return next(
        (
            i.get("architecture")
            for i in threadpoolctl.threadpool_info()
            if i["internal_api"] == "openblas" and "numpy" in i["filepath"]
        ),
        None,
    )


class _CountedBufferedGradient:
    """MLP._buffered_gradient, recording the training-set size of each call."""

    def __init__(self, monkeypatch):
        self.sizes, real = [], MLP._buffered_gradient

        def counted(net, x, y):
            self.sizes.append(x.size)
            return real(net, x, y)

        monkeypatch.setattr(MLP, "_buffered_gradient", counted)


@pytest.mark.skipif(
    _numpy_blas_architecture() != "SkylakeX",
    reason="verified on OpenBLAS's SkylakeX kernels; its Haswell and Zen ones round otherwise",
)
def test_mlp_fit_takes_the_fast_gradient_for_the_papers_network(monkeypatch):
    """Where the results were made (OpenBLAS 0.3.31, AVX-512 kernels) the paper's 1 -> 16 -> 16
    -> 1 network refits the fast way from 64 pairs on (elsewhere it takes the buffered
    gradient: the same bits, slower)."""
    counted = _CountedBufferedGradient(monkeypatch)
    for n in (64, 80, 201, 561, 1000):
        MLP((16, 16), np.random.default_rng(0)).fit(np.linspace(-1.0, 1.0, n), np.zeros(n), 2, 0.01)
    assert counted.sizes == []


def test_mlp_fit_takes_the_buffered_gradient_where_the_fast_one_may_round_otherwise(monkeypatch):
    """Fewer than 64 pairs or a one-wide layer take the buffered gradient, and so does a fast
    gradient one rounding off, caught by the check against the plain one."""
    counted = _CountedBufferedGradient(monkeypatch)
    for hidden, n in [((16, 16), 63), ((16, 16), 1), ((1,), 80), ((16, 1, 16), 80)]:
        MLP(hidden, np.random.default_rng(0)).fit(np.linspace(-1.0, 1.0, n), np.zeros(n), 2, 0.01)
    assert counted.sizes == [63, 1, 80, 80]

    exact = MLP._fast_gradient

    def one_ulp_off(self, x, y):  # the fast gradient, one ulp off in one weight's entry
        g, diff, gradient = exact(self, x, y)

        def off():
            gradient()
            g[5] = np.nextafter(g[5], np.inf)

        return g, diff, off

    monkeypatch.setattr(MLP, "_fast_gradient", one_ulp_off)
    fast, slow = MLP((16, 16), np.random.default_rng(1)), MLP((16, 16), np.random.default_rng(1))
    x = np.linspace(-1.0, 1.0, 80)
    assert fast.fit(x, x, 5, 0.01) == _textbook_adam(slow, x, x, 5, 0.01)
    assert np.array_equal(_bits(fast._flat), _bits(slow._flat))
    assert counted.sizes == [63, 1, 80, 80, 80]
