"""The MPC's per-step shortcuts give bit for bit what the plain arithmetic gives: the QP rows
from the states, the unconstrained minimiser and its response from one product, the bounds
without a cut-in, the shared empty active set."""

import numpy as np
import pytest

from perl_sumo.control.active_set import EMPTY, ActiveSet
from perl_sumo.control.qp import INF, PlatoonQP
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.settings import Dynamics, MPCConfig


def _qp(n: int, cutin_rows: bool, horizon: int = 20, per_vehicle: bool = False) -> PlatoonQP:
    cfg = MPCConfig(horizon=horizon)
    model = VehicleModel(0.1, cfg.model)
    models = [VehicleModel(0.1, Dynamics(tau_s=0.4 + 0.1 * i)) for i in range(n)]
    return PlatoonQP(cfg, model, n, cutin_rows, models=models if per_vehicle else None)


def _rows_plain(qp: PlatoonQP, X: np.ndarray) -> np.ndarray:
    """The rows as the QP's definition reads: spacing p_{i-1} - p_i (-p_1 for the first
    follower, the leader in its bound), speed, acceleration, cut-in -p_i; kept rows only."""
    p = X[:, 0]
    spacing = -p
    spacing[:, 1:] = -p[:, 1:] + p[:, :-1]
    parts = [spacing, X[:, 1], X[:, 2]] + ([-p] if qp._n_kinds == 4 else [])
    return np.stack(parts, axis=1).reshape(-1)[qp._keep_idx]


@pytest.mark.parametrize("n, cutin_rows", [(1, False), (4, False), (4, True), (7, True)])
def test_rows_are_bit_for_bit_the_plain_expressions(n, cutin_rows):
    qp = _qp(n, cutin_rows)
    rng = np.random.default_rng(3)
    X = rng.normal(0.0, 50.0, size=(qp.N, 3, n))
    X[0, :, 0] = 0.0
    X[1, :, 0] = -0.0  # signed zeros keep their sign where the plain arithmetic keeps it
    X[2, 0, :] = X[2, 0, 0]  # equal positions: spacing exactly +0
    got, want = qp.rows(X), _rows_plain(qp, X)
    assert got.tobytes() == want.tobytes()
    assert got.size == qp.A_dU.shape[0]


@pytest.mark.parametrize("per_vehicle", [False, True])
def test_minimiser_and_response_equal_the_two_products_bit_for_bit(per_vehicle):
    qp = _qp(4, True, per_vehicle=per_vehicle)
    pred = qp.pred
    rng = np.random.default_rng(5)
    for _ in range(200):
        E = rng.normal(0.0, rng.choice([1e-3, 1.0, 30.0]), size=(3 * qp.N, qp.n))
        du, response = pred.minimiser_and_response(E)
        assert du.tobytes() == pred.minimiser(E).tobytes()
        assert response.tobytes() == pred.minimiser_response(E).tobytes()
        assert response.shape == (qp.N, 3, qp.n)


def test_bounds_without_a_cut_in_are_those_of_no_ahead_rows():
    qp = _qp(4, True)
    lead = 300.0 + 15.0 * 0.1 * np.arange(1, qp.N + 1)
    nan = np.full((qp.N, qp.n), np.nan)
    lo0, hi0 = qp.bounds_at(lead, None)
    lo1, hi1 = qp.bounds_at(lead, nan)
    assert lo0.tobytes() == lo1.tobytes() and hi0.tobytes() == hi1.tobytes()
    # the leader's predicted positions moved into the first follower's spacing rows
    rows = qp._lead_rows
    assert np.array_equal(lo0[rows], qp.cfg.limits.d_min_m - lead[qp._lead_steps])
    assert np.array_equal(hi0[rows], qp.cfg.limits.d_max_m - lead[qp._lead_steps])
    # a cut-in ahead of follower 3: its cut-in rows bound, its d_max lifted, others untouched
    ahead = nan.copy()
    ahead[:, 2] = 250.0
    lo2, hi2 = qp.bounds_at(lead, ahead)
    cut = qp._cutin[qp._row_follower[qp._cutin] == 2]
    assert np.array_equal(lo2[cut], np.full(cut.size, qp.cfg.limits.d_min_m - 250.0))
    lifted = (qp.row_kind == "spacing") & (qp._row_follower == 2)
    assert np.all(hi2[lifted] == INF) and not np.any(hi0[lifted] == INF)
    other = np.ones(lo0.size, dtype=bool)
    other[cut] = False
    assert np.array_equal(lo2[other], lo0[other])
    assert np.array_equal(hi2[~lifted], hi0[~lifted])


def test_the_empty_active_set_is_shared_and_read_only():
    assert ActiveSet.empty() is EMPTY and EMPTY.rows.size == 0
    with pytest.raises(ValueError):
        EMPTY.rows[...] = 1
    moved = EMPTY.moved(np.arange(5), extend=np.full(5, -1))
    assert moved.rows.size == 0 and moved.rows.flags.writeable


def _states_near_the_limits(qp: PlatoonQP, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Predicted states (N, 3, I) and leader positions on a grid of whole metres that holds
    the limits (15..30 m gaps, 0..40 m/s, -5..3 m/s^2) with many rows exactly at a bound; then
    one state moved by a metre or by the least a float can move, or NaN, or left."""
    lim, N, n = qp.cfg.limits, qp.N, qp.n
    lead = 300.0 + rng.integers(0, 50, N).astype(float)
    gaps = rng.integers(lim.d_min_m, lim.d_max_m + 1, (N, n)).astype(float)
    X = np.empty((N, 3, n))
    X[:, 0] = lead[:, None] - np.cumsum(gaps, axis=1)
    X[:, 1] = rng.integers(lim.v_min_mps, lim.v_max_mps + 1, (N, n))
    X[:, 2] = rng.integers(lim.a_min_mps2, lim.a_max_mps2 + 1, (N, n))
    s, k, i = rng.integers(N), rng.integers(3), rng.integers(n)
    y = X[s, k, i]
    X[s, k, i] = rng.choice(
        [y, y - 1.0, y + 1.0, np.nextafter(y, -INF), np.nextafter(y, INF), np.nan]
    )
    return X, lead


@pytest.mark.parametrize(
    "n, cutin_rows, per_vehicle",
    [(1, False, False), (4, False, False), (4, True, True), (7, True, False)],
)
def test_within_answers_as_the_plain_rows_and_bounds(n, cutin_rows, per_vehicle):
    qp = _qp(n, cutin_rows, per_vehicle=per_vehicle)
    rng = np.random.default_rng(11)
    answers = []
    for j in range(400):
        if j % 2:
            X, lead = _states_near_the_limits(qp, rng)
        else:  # anywhere: most such states break a row
            X, lead = rng.normal(0.0, 30.0, (qp.N, 3, n)), rng.normal(0.0, 30.0, qp.N)
        lo, hi = qp.bounds_at(lead, None)
        r = _rows_plain(qp, X)
        want = bool(np.all(lo <= r) and np.all(r <= hi))
        assert qp.within(X, np.zeros_like(X), lead) is want
        answers.append(want)
        # R as response + F: the rows of that sum (which rounds), as unconstrained() sees them
        F = rng.normal(0.0, 1.0, X.shape)
        r = qp.rows((X - F) + F)
        assert qp.within(X - F, F, lead) is bool(np.all(lo <= r) and np.all(r <= hi))
    assert 0.2 < np.mean(answers) < 0.8  # both answers, often


@pytest.mark.parametrize("per_vehicle", [False, True])
def test_free_flow_is_the_unconstrained_shortcut_bit_for_bit(per_vehicle):
    qp = _qp(4, True, per_vehicle=per_vehicle)
    rng = np.random.default_rng(7)
    t = 0.1 * np.arange(1, qp.N + 1)
    behind = 20.0 * np.arange(1, 5)
    found = []
    for _ in range(300):  # a platoon on its 20 m references, then disturbed
        scale = rng.choice([0.01, 0.3, 3.0])
        x = np.concatenate([300.0 - behind, np.full(4, 15.0), np.zeros(4)])
        x += rng.normal(0.0, scale, 12)
        u_prev = 15.0 + rng.normal(0.0, scale, 4)
        lead = 300.0 + 15.0 * t
        p = lead[:, None] - behind
        ref = np.hstack([p, np.full((qp.N, 4), 15.0), np.zeros((qp.N, 4))])
        F = qp.free(x, u_prev)
        want = qp.unconstrained(F, ref, *qp.bounds_at(lead, None))
        got = qp.free_flow(F, ref.reshape(qp.N, 3, 4), lead)
        assert (got is None) == (want is None)
        if got is not None:
            assert got[0].tobytes() == want[0].tobytes() and got[1] is want[1] is EMPTY
        found.append(got is not None)
    assert 0.2 < np.mean(found) < 0.95


@pytest.mark.parametrize("n", [1, 4, 7])
def test_free_response_is_the_plain_products_bit_for_bit(n):
    qp = _qp(n, False)
    pred = qp.pred
    rng = np.random.default_rng(2)
    for _ in range(100):
        x, u_prev = rng.normal(0.0, 100.0, 3 * n), rng.normal(0.0, 20.0, n)
        plain = (pred.Phi1 @ x.reshape(3, n) + pred.lam1 * u_prev).reshape(qp.N, 3, n)
        assert qp.free(x, u_prev).tobytes() == plain.tobytes()
