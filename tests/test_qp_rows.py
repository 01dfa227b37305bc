"""The QP's rows against the constraints they stand for: their expressions, their bounds (the
leader and a cut-in moved in), the one row test against a plain test of the predicted states,
the condensed prediction against its plain products."""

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


def _meets(qp: PlatoonQP, X: np.ndarray, lead: np.ndarray, ahead=None) -> bool:
    """The constraints (20)-(22) on the predicted states X (N, 3, I) written out: gaps to the
    predecessor (the leader, or a vehicle cut in ahead, which lifts d_max) in [d_min, d_max],
    speeds and accelerations in their limits, at every step some command reaches."""
    lim, n = qp.cfg.limits, qp.n
    reach = qp.pred.reach()  # (N, 3): which states a command reaches
    p = X[:, 0]
    gap = np.column_stack([lead, p[:, :-1]]) - p
    ok_gap = gap >= lim.d_min_m
    lifted = np.zeros(n, dtype=bool)
    if ahead is not None:
        seen = np.isfinite(ahead)
        lifted = seen.any(axis=0)
        ok_gap &= ~seen | (np.where(seen, ahead, 0.0) - p >= lim.d_min_m)
    ok_gap &= lifted | (gap <= lim.d_max_m)
    ok_v = (X[:, 1] >= lim.v_min_mps) & (X[:, 1] <= lim.v_max_mps)
    ok_a = (X[:, 2] >= lim.a_min_mps2) & (X[:, 2] <= lim.a_max_mps2)
    ok = np.stack([ok_gap, ok_v, ok_a], axis=1)  # (N, 3, I)
    return bool(ok[np.broadcast_to(reach[:, :, None], ok.shape)].all())


def _states(qp: PlatoonQP, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Predicted states (N, 3, I) and leader positions inside the limits with a margin of at
    least 0.5 to every bound (gaps, speeds and accelerations on half-integers); then, half the
    time, one state moved a metre or more beyond its limits."""
    lim, N, n = qp.cfg.limits, qp.N, qp.n
    lead = 300.0 + rng.integers(0, 50, N).astype(float)
    half = lambda lo, hi, shape: rng.integers(lo, hi, shape) + 0.5  # noqa: E731
    gaps = half(lim.d_min_m, lim.d_max_m, (N, n))
    X = np.empty((N, 3, n))
    X[:, 0] = lead[:, None] - np.cumsum(gaps, axis=1)
    X[:, 1] = half(lim.v_min_mps, lim.v_max_mps, (N, n))
    X[:, 2] = half(lim.a_min_mps2, lim.a_max_mps2, (N, n))
    if rng.random() < 0.5:  # one state beyond its limits
        s, k, i = rng.integers(N), rng.integers(3), rng.integers(n)
        beyond = 1.0 + 10.0 * rng.random()
        if k == 0:  # a position: one of its two gaps leaves the band
            X[s, 0, i] += rng.choice([-1, 1]) * (lim.d_max_m - lim.d_min_m + beyond)
        else:
            lo, hi = ((lim.v_min_mps, lim.v_max_mps), (lim.a_min_mps2, lim.a_max_mps2))[k - 1]
            X[s, k, i] = lo - beyond if rng.random() < 0.5 else hi + beyond
    return X, lead


@pytest.mark.parametrize("n, cutin_rows", [(1, False), (4, False), (4, True), (7, True)])
def test_rows_are_the_constraint_expressions(n, cutin_rows):
    qp = _qp(n, cutin_rows)
    rng = np.random.default_rng(3)
    X = rng.normal(0.0, 50.0, size=(qp.N, 3, n))
    r = qp.rows(X)
    assert r.size == qp.A_dU.shape[0] == qp.row_kind.size
    p, i, s = X[:, 0], qp.row_follower, qp.row_step
    pred = np.where(i > 0, p[s, np.maximum(i - 1, 0)], 0.0)  # the leader is in the bounds
    want = {
        "spacing": pred - p[s, i],
        "speed": X[s, 1, i],
        "accel": X[s, 2, i],
        "cutin": -p[s, i],
    }
    for kind, expr in want.items():
        rows = qp.row_kind == kind
        np.testing.assert_allclose(r[rows], expr[rows], rtol=0, atol=1e-12)
    # the condensed rows are the rows of the predicted states: rows(F + Gamma dU) = rows(F) + A dU
    F = rng.normal(0.0, 50.0, size=(qp.N, 3, n))
    dU = rng.normal(0.0, 1.0, qp.n * qp.N)
    np.testing.assert_allclose(
        qp.rows(F + qp.pred.response(dU)), qp.rows(F) + qp.A_dU @ dU, rtol=0, atol=1e-10
    )


def test_bounds_move_the_leader_in_and_follow_a_cut_in():
    qp = _qp(4, True)
    lim = qp.cfg.limits
    lead = 300.0 + 15.0 * 0.1 * np.arange(1, qp.N + 1)
    nan = np.full((qp.N, qp.n), np.nan)
    lo0, hi0 = qp.bounds_at(lead, None)
    lo1, hi1 = qp.bounds_at(lead, nan)  # no vehicle ahead: the same bounds
    np.testing.assert_array_equal(lo0, lo1)
    np.testing.assert_array_equal(hi0, hi1)
    first = (qp.row_kind == "spacing") & (qp.row_follower == 0)
    steps = qp.row_step[first]
    np.testing.assert_allclose(lo0[first], lim.d_min_m - lead[steps], rtol=1e-15)
    np.testing.assert_allclose(hi0[first], lim.d_max_m - lead[steps], rtol=1e-15)
    # a cut-in ahead of follower 3: its cut-in rows bound, its d_max lifted, others untouched
    ahead = nan.copy()
    ahead[:, 2] = 250.0
    lo2, hi2 = qp.bounds_at(lead, ahead)
    cut = (qp.row_kind == "cutin") & (qp.row_follower == 2)
    np.testing.assert_allclose(lo2[cut], lim.d_min_m - 250.0)
    lifted = (qp.row_kind == "spacing") & (qp.row_follower == 2)
    assert np.all(hi2[lifted] == INF) and not np.any(hi0[lifted] == INF)
    np.testing.assert_array_equal(lo2[~cut], lo0[~cut])
    np.testing.assert_array_equal(hi2[~lifted], hi0[~lifted])


@pytest.mark.parametrize(
    "n, cutin_rows, per_vehicle",
    [(1, False, False), (4, False, False), (4, True, True), (7, True, False)],
)
def test_the_row_test_answers_as_the_constraints_away_from_their_bounds(n, cutin_rows, per_vehicle):
    qp = _qp(n, cutin_rows, per_vehicle=per_vehicle)
    rng = np.random.default_rng(11)
    answers = []
    for _ in range(400):
        X, lead = _states(qp, rng)
        want = _meets(qp, X, lead)
        assert qp.within(X, lead) is want
        assert qp.within(X, lead, qp.bounds_at(lead, None)) is want
        answers.append(want)
        if cutin_rows:  # a vehicle cut in ahead of one follower, some metres ahead
            ahead = np.full((qp.N, n), np.nan)
            i = rng.integers(n)
            ahead[:, i] = X[:, 0, i] + rng.choice([10.5, 20.5])
            want = _meets(qp, X, lead, ahead)
            assert qp.within(X, lead, qp.bounds_at(lead, ahead)) is want
    assert 0.2 < np.mean(answers) < 0.8  # both answers, often


@pytest.mark.parametrize("per_vehicle", [False, True])
def test_the_condensed_prediction_is_its_plain_products(per_vehicle):
    qp = _qp(4, True, per_vehicle=per_vehicle)
    pred, N, n = qp.pred, qp.N, qp.n
    Gamma = pred.gamma_matrix().toarray()  # rows (step, p/v/a, follower), columns (step, follower)
    H2 = pred.hessian2_dense()
    w = np.repeat(np.tile([1.0, 1.0, 0.1], N), n)  # the default Q, per state row
    rng = np.random.default_rng(5)
    for _ in range(50):  # a step's products from its inputs: F, the minimiser's states, dU, q
        x, u_prev = rng.normal(0.0, 100.0, 3 * n), rng.normal(0.0, 20.0, n)
        F = qp.free(x, u_prev)
        E = rng.normal(0.0, rng.choice([1e-3, 1.0, 30.0]), size=(3 * N, n))
        R = F.reshape(3 * N, n) - E
        inputs = np.concatenate([x, u_prev, R.ravel()]).reshape(-1, n)
        Y, Yf = pred.step_products(inputs), pred.free_products(inputs)
        du, X, grad = Y[3 * N : 4 * N].ravel(), Y[: 3 * N], Yf[3 * N : 4 * N].ravel()
        q = 2.0 * Gamma.T @ (w * E.ravel())  # q = 2 Gamma' Q (F - R)
        scale = 1.0 + np.abs(q).max()
        big = 1.0 + np.abs(F).max()  # the inputs' size: what their rounding scales with
        np.testing.assert_allclose(Yf[: 3 * N].ravel(), F.ravel(), rtol=0, atol=1e-12 * big)
        np.testing.assert_allclose(grad, q, rtol=0, atol=1e-12 * (scale + big))
        np.testing.assert_allclose(du, -np.linalg.solve(H2, q), rtol=0, atol=1e-10 * (scale + big))
        np.testing.assert_allclose(
            X.ravel() - F.ravel(), Gamma @ du, rtol=0, atol=1e-10 * (1 + big)
        )
    for _ in range(20):
        x, u_prev = rng.normal(0.0, 100.0, 3 * n), rng.normal(0.0, 20.0, n)
        dU = np.zeros(n * N)
        dU[:n] = rng.normal(0.0, 1.0, n)
        F = qp.free(x, u_prev)  # the states with U held at U_{k-1}, then the move's response
        X = qp.predicted_accelerations(x, u_prev, dU)
        np.testing.assert_allclose(
            (F + pred.response(dU))[:, 2], X, rtol=0, atol=1e-10 * (1 + np.abs(X).max())
        )


def test_the_empty_active_set_is_shared_and_read_only():
    assert ActiveSet.empty() is EMPTY and EMPTY.rows.size == 0
    with pytest.raises(ValueError):
        EMPTY.rows[...] = 1
    moved = EMPTY.moved(np.arange(5), extend=np.full(5, -1))
    assert moved.rows.size == 0 and moved.rows.flags.writeable


def test_a_soft_solution_leaves_the_hard_qp_when_it_brakes_beyond_a_min():
    """The soft QP's status: it leaves the hard QP where a soft row is beyond its bound or a
    follower brakes harder than a_min (into the emergency allowance), not only where braking
    is held at the emergency deceleration."""
    qp = _qp(2, cutin_rows=False)
    lim = qp.cfg.limits
    lo, hi = qp.bounds_at(np.full(qp.N, 100.0), None)
    lo_soft = qp.soft_lo(lo)
    accel = np.flatnonzero(qp.row_kind == "accel")
    spacing = np.flatnonzero(qp.row_kind == "spacing")
    inside = np.clip(0.5 * (lo + hi), -1e3, 1e3)  # every row within the hard QP
    inside[accel] = 0.0
    assert not qp.leaves_hard(inside, lo_soft, hi)
    between = inside.copy()
    between[accel[3]] = 0.5 * (lim.a_min_mps2 + lim.a_emergency_mps2)  # -7 of [-9, -5]
    assert qp.leaves_hard(between, lo_soft, hi)
    at_a_min = inside.copy()
    at_a_min[accel[3]] = lim.a_min_mps2  # at the hard bound: still inside
    assert not qp.leaves_hard(at_a_min, lo_soft, hi)
    violated = inside.copy()
    violated[spacing[0]] = lo[spacing[0]] - 0.1  # a spacing row beyond d_min
    assert qp.leaves_hard(violated, lo_soft, hi)


def test_a_soft_solution_needs_the_soft_qps_relief_only_at_its_own_limits():
    """The MPC's next-step guess: a soft solution is at the soft QP's own limits where a soft
    row is beyond its bound (below or above) or a follower brakes at the emergency deceleration;
    braking between a_min and the emergency deceleration leaves the hard QP (status ``soft``)
    but is not at those limits."""
    qp = _qp(2, cutin_rows=False)
    lim = qp.cfg.limits
    lo, hi = qp.bounds_at(np.full(qp.N, 100.0), None)
    lo_soft = qp.soft_lo(lo)
    accel = np.flatnonzero(qp.row_kind == "accel")
    speed = np.flatnonzero(qp.row_kind == "speed")
    inside = np.clip(0.5 * (lo + hi), -1e3, 1e3)
    inside[accel] = 0.0
    assert qp.soft_outcome(inside, lo_soft, hi) == (False, False)
    between = inside.copy()
    between[accel[3]] = 0.5 * (lim.a_min_mps2 + lim.a_emergency_mps2)
    assert qp.soft_outcome(between, lo_soft, hi) == (True, False)
    assert not qp.at_soft_limit(between, lo_soft, hi)
    at_emergency = inside.copy()
    at_emergency[accel[3]] = lim.a_emergency_mps2
    assert qp.soft_outcome(at_emergency, lo_soft, hi) == (True, True)
    above = inside.copy()
    above[speed[1]] = lim.v_max_mps + 0.1  # a speed row above v_max
    assert qp.soft_outcome(above, lo_soft, hi) == (True, True)
    assert qp.leaves_hard(above, lo_soft, hi) and qp.at_soft_limit(above, lo_soft, hi)
    below = inside.copy()
    below[speed[1]] = lim.v_min_mps - 0.1
    assert qp.soft_outcome(below, lo_soft, hi) == (True, True)
