"""The MPC's QP: its rows, its two formulations, its data at each step, and exact solutions.

The QP of eqs. (12)-(28) over the command changes dU (the indexing: :mod:`perl_sumo.control.mpc`).
Its inequality rows (spacing, speed, acceleration and, with traffic, cut-in rows; which exist,
their bounds and expressions) are laid out by :mod:`perl_sumo.control.qp_rows`. Rows no command
can reach (spacing and speed at k+1 follow from the measured state alone) are left out: they
could only make the QP infeasible.

Two formulations of the same QP (same minimiser; ``mpc.formulation``):

* ``condensed``: the paper's eqs. (12)-(28), the states eliminated (variables dU, I N of them).
  The vehicles' predictions are decoupled, so Gamma is block-diagonal per vehicle (Gamma_1 (x)
  E_I when all are the same; :mod:`perl_sumo.control.prediction`); its Hessian and constraint
  rows still couple all N steps, so the cost per solve grows like I N^2.
* ``sparse``: the states kept as variables with the dynamics as equality rows (variables dU and
  z_k = [X_k, U_{k-1}], 5 I N of them); every row touches one or two steps, so the cost grows
  like I N.

``auto`` picks by the size of the problem (:func:`choose_formulation`, measured by
``benchmarks/run.py``). Whatever the formulation, :meth:`PlatoonQP.exact` works on the condensed
form, where (2H)^-1 (block-diagonal per vehicle, (2 H_1)^-1 (x) E_I) is cheap
(:mod:`perl_sumo.control.active_set`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from perl_sumo.control import active_set
from perl_sumo.control.active_set import ActiveSet
from perl_sumo.control.prediction import Homogeneous, make_prediction
from perl_sumo.control.qp_rows import INF, QPRows  # noqa: F401 (INF re-exported)
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.settings import MPCConfig

_all = np.logical_and.reduce  # ndarray.all without its Python wrapper


def spacing_matrix(n: int) -> np.ndarray:
    """D with (D p)_i = p_{i-1} - p_i for followers i >= 2 and (D p)_1 = -p_1 (leader added)."""
    return np.eye(n, k=-1) - np.eye(n)


def choose_formulation(n_followers: int, horizon: int) -> str:
    """``auto``'s choice: the condensed QP up to N = 20, the sparse one beyond.

    Measured by ``benchmarks/run.py`` (OSQP 1.1, paper-s2 with the affine error, every step
    through OSQP, median per step): up to N = 20 the condensed QP is faster for every I in
    4..64 (N = 20: I = 4 256 vs 308 us, I = 64 3.7 vs 4.3 ms) and it detects an infeasible QP in
    far fewer iterations; at N = 40 the sparse one is faster for every I (I = 4 579 vs 780 us,
    I = 64 10.5 vs 15.5 ms), its cost growing like I N against the condensed one's I N^2.
    """
    return "sparse" if horizon > 20 else "condensed"


class PlatoonQP(QPRows):
    """The QP of a platoon of ``n_followers``: its fixed matrices and its per-step data.

    ``models`` (one per follower) gives each follower the MPC's own model of it; by default all
    are ``model``. When they are all equal the QP is the homogeneous one, arithmetic and all,
    unless ``per_vehicle`` is True (:func:`~perl_sumo.control.prediction.make_prediction`)."""

    def __init__(
        self,
        cfg: MPCConfig,
        model: VehicleModel,
        n_followers: int,
        cutin_rows: bool = False,
        formulation: str | None = None,
        models: Sequence[VehicleModel] | None = None,
        per_vehicle: bool | None = None,
    ):
        self.cfg = cfg
        self.n = n = n_followers
        self.N = N = cfg.horizon
        self.model = model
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
        self._layout(cfg, pred.reach(), n, N, cutin_rows)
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
        A.data[np.abs(A.data) < 1e-14] = 0.0
        A.eliminate_zeros()
        self.A_dU = A
        """The condensed inequality rows on dU (the condensed QP's A; the shortcut's rows)."""
        self._A_dense = A.toarray() if A.shape[0] * A.shape[1] <= 400_000 else None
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
        self._E = np.empty((N, 3, n))  # free_flow's F - R
        self._E_rows = self._E.reshape(3 * N, n)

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
        return self._bounds(np.zeros(self.n_eq), self._lo, self._hi)

    @staticmethod
    def _bounds(eq: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate([eq, lo]), np.concatenate([eq, hi])

    def free(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The free response F = Phi X_k + lam U_{k-1} as (N, 3, I)."""
        return self.pred.free(x, u_prev)

    def vectors(
        self,
        x: np.ndarray,
        u_prev: np.ndarray,
        ref: np.ndarray,
        F: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of this formulation's QP at state ``x`` with U_{k-1} = ``u_prev``, free
        response ``F`` (:meth:`free`) and the bounds of :meth:`bounds_at`."""
        if self.n_eq == 0:  # condensed: the rows' free part moves into the bounds
            return self.condensed_vectors(F, ref, lo, hi)
        n = self.n
        # sparse: X_k enters the first dynamics rows, the reference q
        q = self._q0.copy()
        q[self._x_slots] = self._q_ref * ref.ravel()
        eq = self._zeros_eq.copy()
        eq[: 4 * n] = self.pred.z_next(np.vstack([x.reshape(3, n), u_prev]))
        return (q, *self._bounds(eq, lo, hi))

    def condensed_vectors(
        self, F: np.ndarray, ref: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of the condensed QP (min 1/2 dU' 2H dU + q' dU, l <= A_dU dU <= u) whatever
        the formulation: the rows' free part (free response ``F``) moved into the bounds."""
        n, N = self.n, self.N
        free = self.rows(F)
        q = self.pred.gradient((F - ref.reshape(N, 3, n)).reshape(3 * N, n))
        return q, lo - free, hi - free

    def unconstrained(
        self, F: np.ndarray, ref: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, ActiveSet] | None:
        """The unconstrained minimiser (and the empty active set) if it meets every row: then
        it is the QP's exact solution; else None."""
        n, N = self.n, self.N
        E = (F - ref.reshape(N, 3, n)).reshape(3 * N, n)
        du, response = self.pred.minimiser_and_response(E)
        r = self.rows(response + F)
        if _all(r >= lo) and _all(r <= hi):
            return du, active_set.EMPTY
        return None

    def free_flow(
        self, F: np.ndarray, ref: np.ndarray, leader_p: np.ndarray
    ) -> tuple[np.ndarray, ActiveSet] | None:
        """:meth:`unconstrained` on a step without a cut-in, its bounds never built (the rows'
        test is :meth:`within`); ``ref`` as (N, 3, I)."""
        np.subtract(F, ref, out=self._E)  # E = F - R into a buffer seen as (3N, I) by _E_rows
        du, response = self.pred.minimiser_and_response(self._E_rows)
        return (du, active_set.EMPTY) if self.within(response, F, leader_p) else None

    def exact(
        self,
        F: np.ndarray,
        ref: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        guess: ActiveSet,
        soft: bool = False,
    ) -> tuple[np.ndarray, ActiveSet] | None:
        """The hard (or soft) QP's exact minimiser from the active set ``guess``, and its
        active set, or None; see :mod:`perl_sumo.control.active_set`. ``F`` is the free response,
        ``lo`` and ``hi`` the bounds of :meth:`bounds_at`."""
        n, N = self.n, self.N
        E = (F - ref.reshape(N, 3, n)).reshape(3 * N, n)
        pred = self.pred
        du_unc, response = pred.minimiser_and_response(E)

        def rows_of(dU: np.ndarray) -> np.ndarray:
            return self.rows(pred.response(dU) + F)

        if not soft and guess.rows.size == 0:  # the common case, kept cheap
            r = self.rows(response + F)
            if _all(r >= lo) and _all(r <= hi):
                return du_unc, guess
        if not soft:
            return active_set.solve(guess, du_unc, rows_of, self.A_rows, pred.K, lo, hi, self.twin)
        return active_set.solve(
            guess,
            du_unc,
            rows_of,
            self.A_rows,
            pred.K,
            self.soft_lo(lo),
            hi,
            self.twin,
            self.is_soft,
            self.cfg.slack_weight,
        )

    def A_rows(self, S: np.ndarray) -> np.ndarray:
        """Rows S of the condensed constraint matrix (on dU), dense."""
        if self._A_dense is not None:
            return self._A_dense[S]
        return self.A_dU[S].toarray()

    def active_from(
        self,
        dU: np.ndarray,
        F: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        soft: bool,
        tol: float = 1e-4,
    ) -> ActiveSet:
        """The active set an (OSQP) solution shows: rows at or beyond a bound (to ``tol``)."""
        r = self.rows(self.pred.response(dU) + F)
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
