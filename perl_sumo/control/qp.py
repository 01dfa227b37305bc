"""The MPC's QP: its matrices in two formulations, its vectors at a step, its active rows.

The QP of eqs. (12)-(28) over the command changes dU (the indexing: :mod:`perl_sumo.control.mpc`).
Its inequality rows (spacing, speed, acceleration and, with traffic, cut-in rows; which exist,
their bounds and expressions) are laid out by :mod:`perl_sumo.control.qp_rows`. Rows no command
can reach (spacing and speed at k+1 follow from the measured state alone) are left out: they
could only make the QP infeasible.

Two formulations of the same QP (same minimiser; ``mpc.formulation``, for OSQP):

* ``condensed``: the paper's eqs. (12)-(28), the states eliminated (variables dU, I N of them).
  The vehicles' predictions are decoupled, so Gamma is block-diagonal per vehicle (Gamma_1 (x)
  E_I when all are the same; :mod:`perl_sumo.control.prediction`); its Hessian and constraint
  rows still couple all N steps, so the cost per solve grows like I N^2.
* ``sparse``: the states kept as variables with the dynamics as equality rows (variables dU and
  z_k = [X_k, U_{k-1}], 5 I N of them); every row touches one or two steps, so the cost grows
  like I N.

``auto`` picks by the size of the problem (:func:`choose_formulation`). Whatever the
formulation, a step's QP is also given in condensed form (:class:`~perl_sumo.control.step_qp.
StepQP`: DAQP's data, and the shortcut's, where (2H)^-1, block-diagonal per vehicle, is cheap).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from perl_sumo.control.active_set import ActiveSet
from perl_sumo.control.prediction import Homogeneous, make_prediction
from perl_sumo.control.qp_rows import INF, SOFT_TOL, QPRows  # noqa: F401 (re-exported)
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.mpc_bounds import FollowerBounds
from perl_sumo.scenario.settings import MPCConfig

SPARSITY_CUT = 1e-14
"""Entries of the condensed rows A_dU below this in magnitude are round-off of the Kronecker
products (exact zeros of Gamma), dropped [the row's unit per m/s of command]."""
DENSE_ROWS_MAX = 400_000
"""A_dU is also kept dense (the active-set shortcut reads its rows) up to this many entries
(3.2 MB of float64) [-]."""
SPARSE_HORIZON = 20
"""``auto`` formulation: condensed up to this horizon N, sparse beyond [steps]."""
ACTIVE_TOL = 1e-4
"""A row of an OSQP solution within this of a bound counts as active (OSQP's tolerance 1e-6
leaves rows about this far off) [the row's unit: m, m/s or m/s^2]."""


def spacing_matrix(n: int) -> np.ndarray:
    """D with (D p)_i = p_{i-1} - p_i for followers i >= 2 and (D p)_1 = -p_1 (leader added)."""
    return np.eye(n, k=-1) - np.eye(n)


def choose_formulation(n_followers: int, horizon: int) -> str:
    """``auto``'s choice: the condensed QP up to N = :data:`SPARSE_HORIZON`, the sparse one
    beyond (measured by ``benchmarks/run.py``, section ``mpc``: the condensed QP is the faster
    for every I up to N = 20 and detects an infeasible QP in fewer iterations; at N = 40 the
    sparse one is, its cost growing like I N against the condensed one's I N^2)."""
    return "sparse" if horizon > SPARSE_HORIZON else "condensed"


class PlatoonQP(QPRows):
    """The QP of a platoon of ``n_followers``: its fixed matrices and its per-step data.

    ``models`` (one per follower) gives each follower the MPC's own model of it; by default all
    are ``model``. When they are all equal the QP is the homogeneous one, arithmetic and all,
    unless ``per_vehicle`` is True (:func:`~perl_sumo.control.prediction.make_prediction`).
    ``bounds``: each follower's acceleration bounds and braking margin on a plant with vehicle
    limits (:mod:`perl_sumo.scenario.mpc_bounds`); None: ``cfg.limits`` for all."""

    def __init__(
        self,
        cfg: MPCConfig,
        model: VehicleModel,
        n_followers: int,
        cutin_rows: bool = False,
        formulation: str | None = None,
        models: Sequence[VehicleModel] | None = None,
        per_vehicle: bool | None = None,
        bounds: FollowerBounds | None = None,
    ):
        self.cfg = cfg
        self.n = n = n_followers
        self.N = N = cfg.horizon
        self.model = model
        self.bounds = bounds
        """The followers' bounds it was built with (None: ``cfg.limits``)."""
        form = formulation or cfg.formulation
        self.formulation = choose_formulation(n, N) if form == "auto" else form
        self._w1 = np.tile([cfg.q_position, cfg.q_velocity, cfg.q_acceleration], N)
        if models is None:
            models = [model] * n
        if len(models) != n:
            raise ValueError(f"models: expected {n} vehicle models, got {len(models)}")
        self.pred = pred = make_prediction(models, N, self._w1, cfg.q_control_change, per_vehicle)
        """The condensed prediction, per vehicle or shared (:mod:`perl_sumo.control.prediction`)."""
        self.per_vehicle = not isinstance(pred, Homogeneous)
        """Whether the followers have models of their own (the per-vehicle path)."""
        if isinstance(pred, Homogeneous):
            self.H1 = pred.H1
            """Per-vehicle condensed Hessian of a homogeneous platoon: H = H_1 (x) E_I."""
        self._step_model = pred.step_model()
        self.ones_of_inputs = np.ones(4 * n + 3 * n * N + N)
        """Ones over a step's inputs [X_k, U_{k-1}, R, leader_p]: their sum as one product."""
        self.step_inputs = 4 * n + 3 * n * N
        """The inputs [X_k, U_{k-1}, R] of a step's products (:meth:`Homogeneous.step_products`)."""
        self._layout(cfg, pred.reach(), n, N, cutin_rows, bounds)
        kind, keep, m = self.row_kind, self._keep, self._n_kinds * n
        # The QP's constraint matrix over its variables: first n_eq dynamics rows (sparse only),
        # then the inequality rows (QPRows).
        G = sp.lil_matrix((m, 3 * n))
        G[:n, :n] = spacing_matrix(n)
        G[n : 3 * n, n:] = sp.eye(2 * n)
        if cutin_rows:  # -p_i, offset by the cut-in vehicle's predicted front position
            G[3 * n :, :n] = -sp.eye(n)
        self._G = G.tocsr()
        Gbar = sp.kron(sp.identity(N), self._G, format="csr")
        A = (Gbar @ pred.gamma_matrix()).tocsr()[keep]
        A.data[np.abs(A.data) < SPARSITY_CUT] = 0.0
        A.eliminate_zeros()
        self.A_dU = A
        """The condensed inequality rows on dU (the condensed QP's A; the shortcut's rows)."""
        self._A_dense = A.toarray() if A.shape[0] * A.shape[1] <= DENSE_ROWS_MAX else None
        if self.formulation == "condensed":
            P, A = self._condensed()
        elif self.formulation == "sparse":
            P, A = self._sparse()
        else:
            raise ValueError(f"mpc.formulation must be auto, condensed or sparse, got '{form}'")
        self.P, self.A = P, A
        """OSQP's P (upper triangle) and A of the hard QP."""
        ineq = self.n_eq + np.arange(kind.size)
        self.soft_rows = ineq[kind != "accel"]
        self.hard_rows = np.concatenate([np.arange(self.n_eq), ineq[kind == "accel"]])
        self.accel_rows = ineq[kind == "accel"]

    # --- the two formulations --------------------------------------------------------------

    def _condensed(self) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        P = self.pred.hessian2()
        self.n_eq = 0
        self._zeros_eq = np.zeros(0)
        return sp.triu(P, format="csc"), self.A_dU.tocsc()

    def _sparse(self) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        n, N = self.n, self.N
        nu, nx = n * N, 4 * n * N  # dU, then z_k = [p, v, a, U_{k-1}] for k = 1..N
        Az, Bz = self.pred.z_matrices()
        # z_k - Az z_{k-1} - Bz dU_{k-1} = 0 (k >= 2); = Az z_0 for k = 1.
        A_eq = sp.hstack(
            [
                -sp.kron(sp.identity(N), Bz),
                sp.identity(nx) - sp.kron(sp.eye(N, k=-1), Az),
            ]
        )
        Gz = sp.hstack([self._G, sp.csr_matrix((self._G.shape[0], n))])
        A_in = sp.hstack(
            [sp.csr_matrix((N * Gz.shape[0], nu)), sp.kron(sp.identity(N), Gz)]
        ).tocsr()[self._keep]
        w = np.tile(np.repeat(np.r_[self._w1[:3], 0.0], n), N)
        P = sp.diags(np.r_[np.full(nu, 2.0 * self.cfg.q_control_change), 2.0 * w], format="csc")
        self.n_eq = nx
        self._zeros_eq = np.zeros(nx)
        self._x_slots = nu + (4 * n * np.arange(N)[:, None] + np.arange(3 * n)).ravel()
        self._q_ref = -2.0 * np.tile(np.repeat(self._w1[:3], n), N)
        self._q0 = np.zeros(nu + nx)
        return P, sp.vstack([A_eq, A_in], format="csc")

    @property
    def H(self) -> np.ndarray:
        """Hessian of the condensed QP in dU (eq. 23 as 1/2 dU' 2H dU + q' dU), dense."""
        if self.formulation != "condensed":
            raise AttributeError("H exists for the condensed formulation only")
        return 0.5 * self.pred.hessian2_dense()

    def initial_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """l, u for OSQP's set-up: the limits, the dynamics rows (sparse) at zero."""
        eq = np.zeros(self.n_eq)
        return np.concatenate([eq, self._lo]), np.concatenate([eq, self._hi])

    def free(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The free response F = Phi X_k + lam U_{k-1} as (N, 3, I)."""
        return self.pred.free(x, u_prev)

    def sparse_vectors(
        self, x: np.ndarray, u_prev: np.ndarray, ref: np.ndarray, bounds: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of the sparse QP at state ``x`` (3I,) with U_{k-1} = ``u_prev``, references
        ``ref`` (N, 3, I) and the rows' ``bounds`` (2, m): X_k enters the first dynamics rows,
        the references q."""
        n = self.n
        q = self._q0.copy()
        q[self._x_slots] = self._q_ref * ref.ravel()
        eq = self._zeros_eq.copy()
        eq[: 4 * n] = self.pred.z_next(np.vstack([x.reshape(3, n), u_prev]))
        lo, hi = bounds
        return q, np.concatenate([eq, lo]), np.concatenate([eq, hi])

    def condensed_rows(self, dU: np.ndarray) -> np.ndarray:
        """A_dU dU (m,): the condensed rows at ``dU`` (without their free part)."""
        return self._A_dense @ dU if self._A_dense is not None else self.A_dU @ dU

    def A_rows(self, S: np.ndarray) -> np.ndarray:
        """Rows S of the condensed constraint matrix (on dU), dense."""
        if self._A_dense is not None:
            return self._A_dense[S]
        return self.A_dU[S].toarray()

    def active_from(
        self,
        dU: np.ndarray,
        F: np.ndarray,
        bounds: np.ndarray,
        soft: bool,
        tol: float = ACTIVE_TOL,
    ) -> ActiveSet:
        """The active set a solver's solution ``dU`` shows, with free response ``F`` and the
        rows' ``bounds`` (:meth:`bounds_at`): rows at or beyond a bound (to ``tol``), and for
        the soft QP the soft rows beyond it (violated)."""
        r = self.rows(self.pred.response(dU) + F)
        lo, hi = bounds
        if soft:
            lo = self.soft_lo(lo)
        up, down = r > hi - tol, r < lo + tol
        rows = np.flatnonzero(up | down)
        side = np.where(up[rows], 1, -1)
        beyond = np.where(side > 0, r[rows] - hi[rows], lo[rows] - r[rows]) > tol
        return ActiveSet(rows, side, beyond & self.is_soft[rows] if soft else np.zeros_like(beyond))

    def warm_point(self, x: np.ndarray, u_prev: np.ndarray, plan: np.ndarray) -> np.ndarray:
        """The last ``plan`` shifted by one step (its tail is what this step's QP would choose
        if nothing had changed), as this formulation's variables."""
        n, N = self.n, self.N
        w = np.concatenate([plan[n:], np.zeros(n)])
        if self.n_eq:  # the states that plan predicts, as z_k = [X_k, U_{k-1}]
            X = self.free(x, u_prev) + self.pred.response(w)
            U = u_prev + np.cumsum(w.reshape(N, n), axis=0)
            w = np.concatenate([w, np.concatenate([X, U[:, None]], axis=1).ravel()])
        return w

    def predicted_accelerations(
        self, x: np.ndarray, u_prev: np.ndarray, dU: np.ndarray
    ) -> np.ndarray:
        """a_{k+1..k+N} (N, I) under the plan ``dU`` from state ``x`` and U_{k-1} = ``u_prev``,
        through the MPC's model."""
        n = self.n
        p, v, a, u = x[:n], x[n : 2 * n], x[2 * n :], u_prev.copy()
        out = []
        for j in range(self.N):
            u = u + dU[j * n : (j + 1) * n]
            p, v, a = self._step_model.step(p, v, a, u)
            out.append(a)
        return np.array(out)
