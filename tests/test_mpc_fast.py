"""The MPC's per-step shortcuts give bit for bit what the plain arithmetic gives: the QP rows
from the states, the unconstrained minimiser and its response from one product, the bounds
without a cut-in, the shared empty active set."""

import numpy as np
import pytest

from perl_sumo.control.active_set import EMPTY, ActiveSet
from perl_sumo.control.model import VehicleModel
from perl_sumo.control.qp import INF, PlatoonQP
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
