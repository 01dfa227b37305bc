"""Centralised platoon MPC: the QP of eqs. (12)-(28) over the command changes dU, solved by OSQP.

Indexing (NOTES item 6): the cost weighs the predicted states X_{k+1..k+N} with Q and the
changes dU_{k..k+N-1} with q4; the constraints (20)-(22) hold on X_{k+1..k+N}. The spacing
constraint covers every follower, the first against the leader's predicted positions (NOTES
item 4). The applied command is U_{k-1} + dU*_{k|k} (NOTES item 5). Rows no command can reach
(spacing and speed at k+1 follow from the measured state alone) are left out: they could only
make the QP infeasible.

Two formulations of the same QP (same minimiser, same commands; ``mpc.formulation``):

* ``condensed``: the paper's eqs. (12)-(28), the states eliminated (variables dU, I N of them).
  The vehicles' predictions are decoupled, so Gamma = Gamma_1 (x) E_I and the data are built
  from the single-vehicle prediction; its Hessian and constraint rows still couple all N steps,
  so the cost per solve grows like I N^2.
* ``sparse``: the states kept as variables with the dynamics as equality rows (variables dU and
  z_k = [X_k, U_{k-1}], 5 I N of them); every row touches one or two steps, so the cost grows
  like I N.

``auto`` picks by the size of the problem (measured by ``benchmarks/run.py``; see
:func:`choose_formulation`). OSQP is set up once (P and A are constant); each step updates only
q, l and u and warm-starts. If the hard-constrained QP is infeasible or fails, a soft QP
(spacing, speed and cut-in rows relaxed by slacks with an exact-penalty weight; acceleration and
dynamics rows hard, braking allowed down to the emergency deceleration ``a_emergency_mps2``;
tolerance 1e-4; an unconverged iterate is accepted if its predicted accelerations keep those
limits) is solved instead (status ``soft``); if that fails too, or the data are not finite, the
previous plan is shifted by one step (status ``fallback``), and with no previous plan the
previous command is held.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from perl_sumo import active_set
from perl_sumo.active_set import ActiveSet
from perl_sumo.config import MPCConfig
from perl_sumo.model import VehicleModel, condensed_prediction

_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_OK = (_SOLVED, int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
INF = 1e30
"""OSQP's infinity (``OSQP_INFTY``): bounds at or beyond it are absent."""
OSQP_CHECKPOINTS = (100, 300, 1000, 3000)
"""With the shortcut: OSQP iteration counts at which its iterate's active set is tried exactly."""


@dataclass(frozen=True)
class MPCStep:
    """One MPC solve."""

    u: np.ndarray
    """Speed command of each follower, U_{k-1} + dU*_{k|k} [m/s], shape ``(I,)``."""
    status: str
    """``solved``, ``inaccurate``, ``soft`` or ``fallback``."""
    solve_time_s: float
    """Wall time of the whole step: QP vectors, update, solve, command [s]."""
    qp_time_s: float = float("nan")
    """OSQP's own reported time of the step's update and solve(s) [s]."""
    iterations: int = 0
    """OSQP iterations of the step (hard and soft QP together)."""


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


class PlatoonMPC:
    """Centralised MPC for ``n_followers`` vehicles; see the module docstring."""

    KINDS = ("spacing", "speed", "accel", "cutin")

    def __init__(self, cfg: MPCConfig, dt_s: float, n_followers: int, cutin_rows: bool = False,
                 formulation: str | None = None):
        self.cfg = cfg
        self.n = n = n_followers
        self.N = N = cfg.horizon
        self.model = VehicleModel(dt_s, cfg.model)
        form = formulation or cfg.formulation
        self.formulation = choose_formulation(n, N) if form == "auto" else form
        Phi1, lam1, Gamma1 = condensed_prediction(self.model, 1, N)  # rows (step, p/v/a)
        self._Phi1, self._lam1, self._Gamma1 = Phi1, lam1, Gamma1
        self._w1 = np.tile([cfg.q_position, cfg.q_velocity, cfg.q_acceleration], N)
        G1w = Gamma1.T * self._w1  # Gamma_1' Omega_1
        self.H1 = G1w @ Gamma1 + cfg.q_control_change * np.eye(N)
        """Per-vehicle condensed Hessian: H = H_1 (x) E_I."""
        self._W1 = 2.0 * G1w  # q = (2 Gamma_1' Omega_1 (F - R)) per vehicle
        self._K2 = np.linalg.inv(2.0 * self.H1)  # (2H)^-1 = K2 (x) E_I
        self._M1 = -self._K2 @ self._W1  # the unconstrained minimiser per (F - R)
        self._L1 = Gamma1 @ self._M1  # and its predicted states
        kinds = self.KINDS if cutin_rows else self.KINDS[:3]
        self._n_kinds = len(kinds)
        state_of = {"spacing": 0, "speed": 1, "accel": 2, "cutin": 0}
        # A row at step n is kept if its state there depends on some dU.
        reach = np.abs(Gamma1).max(axis=1).reshape(N, 3) > 1e-12
        keep = np.repeat(reach[:, [state_of[k] for k in kinds]], n, axis=1).ravel()
        self._keep = keep
        self._keep_idx = np.flatnonzero(keep)
        self._buf = np.empty((N, len(kinds), n))
        # Row r at step s takes, one step later, the place of its row at step s + 1.
        row_of = np.full(N * len(kinds) * n, -1)
        row_of[self._keep_idx] = np.arange(self._keep_idx.size)
        row_of = row_of.reshape(N, len(kinds) * n)
        nxt = np.vstack([row_of[1:], np.full((1, len(kinds) * n), -1)])
        self._shift_src = nxt.reshape(-1)[self._keep_idx]
        self._shift_dst = np.full(self._keep_idx.size, -1)
        has_src = self._shift_src >= 0
        self._shift_dst[self._shift_src[has_src]] = np.flatnonzero(has_src)
        self._active = ActiveSet.empty()
        m = len(kinds) * n
        kind = np.tile(np.repeat(np.array(kinds), n), N)[keep]
        self.row_kind = kind
        """Which inequality each QP row is: ``spacing``, ``speed``, ``accel`` or ``cutin``."""
        self._is_soft = kind != "accel"
        self._accel_in = np.flatnonzero(kind == "accel")
        self._row_follower = np.tile(np.arange(n), len(kinds) * N)[keep]
        self._row_step = np.repeat(np.arange(N), m)[keep]
        lim = cfg.limits
        ones = np.ones(n)
        lo = [lim.d_min_m * ones, lim.v_min_mps * ones, lim.a_min_mps2 * ones]
        hi = [lim.d_max_m * ones, lim.v_max_mps * ones, lim.a_max_mps2 * ones]
        if cutin_rows:  # inactive until a vehicle cuts in
            lo.append(-INF * ones)
            hi.append(INF * ones)
        self._lo = np.tile(np.concatenate(lo), N)[keep]
        self._hi = np.tile(np.concatenate(hi), N)[keep]
        self._lead_rows = np.flatnonzero((kind == "spacing") & (self._row_follower == 0))
        # The first follower's spacing row (-p_1, the leader in its bound) and its cut-in row
        # (-p_1, the intruder in its bound) are the same expression: twins.
        self._twin = np.arange(kind.size)
        cut_1 = np.flatnonzero((kind == "cutin") & (self._row_follower == 0))
        by_step = dict(zip(self._row_step[self._lead_rows], self._lead_rows, strict=True))
        self._twin[cut_1] = [by_step[k] for k in self._row_step[cut_1]]
        self._lead_steps = self._row_step[self._lead_rows]
        self._cutin = np.flatnonzero(kind == "cutin")
        self._cutin_spacing = np.flatnonzero(kind == "spacing")
        # The QP's constraint matrix over its variables: first n_eq dynamics rows (sparse only),
        # then the inequality rows above.
        G = sp.lil_matrix((m, 3 * n))
        G[:n, :n] = spacing_matrix(n)
        G[n:3 * n, n:] = sp.eye(2 * n)
        if cutin_rows:  # -p_i, offset by the cut-in vehicle's predicted front position
            G[3 * n:, :n] = -sp.eye(n)
        self._G = G.tocsr()
        Gbar = sp.kron(sp.identity(N), self._G, format="csr")
        A = (Gbar @ sp.kron(Gamma1, sp.identity(n), format="csc")).tocsr()[keep]
        A.data[np.abs(A.data) < 1e-14] = 0.0
        A.eliminate_zeros()
        self._A_dU = A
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
        self._soft_rows = ineq[kind != "accel"]
        self._hard_rows = np.concatenate([np.arange(self.n_eq), ineq[kind == "accel"]])
        self._accel_rows = ineq[kind == "accel"]
        self._settings = dict(verbose=False, eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel,
                              max_iter=cfg.max_iter, polishing=False, warm_starting=True,
                              check_termination=cfg.check_termination)
        self._hard = osqp.OSQP()
        self._hard.setup(P, np.zeros(P.shape[0]), A, *self._bounds(np.zeros(self.n_eq),
                                                                    self._lo, self._hi),
                         **self._settings)
        self._solver = getattr(self._hard, "_solver", None)  # osqp's C object: no per-call copies
        self._soft: osqp.OSQP | None = None
        self._y: np.ndarray | None = None
        self._last_soft = False
        self.u_prev = np.zeros(n)
        self.plan: np.ndarray | None = None

    # --- the two formulations --------------------------------------------------------------

    def _condensed(self) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        n = self.n
        eye = sp.identity(n, format="csr")
        P = sp.kron(2.0 * self.H1, eye, format="csc")
        self.n_eq = 0
        self._zeros_eq = np.zeros(0)
        return sp.triu(P, format="csc"), self._A_dU.tocsc()

    def _sparse(self) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        n, N = self.n, self.N
        nu, nx = n * N, 4 * n * N  # dU, then z_k = [p, v, a, U_{k-1}] for k = 1..N
        A1, B1 = self.model.A, self.model.B
        Az1 = np.zeros((4, 4))
        Az1[:3, :3], Az1[:3, 3], Az1[3, 3] = A1, B1, 1.0
        self._Az1 = Az1
        Bz1 = np.r_[B1, 1.0][:, None]
        eye = sp.identity(n, format="csr")
        # z_k - Az z_{k-1} - Bz dU_{k-1} = 0 (k >= 2); = Az z_0 for k = 1.
        A_eq = sp.hstack([-sp.kron(sp.identity(N), sp.kron(Bz1, eye)),
                          sp.identity(nx) - sp.kron(sp.eye(N, k=-1), sp.kron(Az1, eye))])
        Gz = sp.hstack([self._G, sp.csr_matrix((self._G.shape[0], n))])
        A_in = sp.hstack([sp.csr_matrix((N * Gz.shape[0], nu)),
                          sp.kron(sp.identity(N), Gz)]).tocsr()[self._keep]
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
        return np.kron(self.H1, np.eye(self.n))

    # --- per step ---------------------------------------------------------------------------

    @staticmethod
    def _bounds(eq: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate([eq, lo]), np.concatenate([eq, hi])

    def reset(self, u_prev: np.ndarray) -> None:
        """Start a run with U_{-1} = ``u_prev`` and no previous plan."""
        self.u_prev = np.asarray(u_prev, dtype=float).copy()
        self.plan = None
        self._y = None
        self._last_soft = False
        self._active = ActiveSet.empty()

    def _bounds_at(self, leader_p: np.ndarray, ahead_p: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on the inequality rows' expressions (spacing without the leader's term, v, a,
        -p of the predicted states): the limits, the leader's predicted positions moved in,
        and the cut-in rows set from ``ahead_p``."""
        lead = leader_p[self._lead_steps]
        lo, hi = self._lo.copy(), self._hi.copy()
        lo[self._lead_rows] -= lead
        hi[self._lead_rows] -= lead
        if ahead_p is not None and self._cutin.size:
            rows = self._cutin
            p_ahead = ahead_p[self._row_step[rows], self._row_follower[rows]]
            lo[rows] = np.where(np.isfinite(p_ahead), self.cfg.limits.d_min_m - p_ahead, -INF)
            cut = np.isfinite(ahead_p).any(axis=0)  # followers with a cut-in this step
            lifted = self._cutin_spacing[cut[self._row_follower[self._cutin_spacing]]]
            hi[lifted] = INF
        return lo, hi

    def _rows(self, X: np.ndarray) -> np.ndarray:
        """The inequality rows' expressions of predicted states X (N, 3, I), in row order."""
        b = self._buf
        p = X[:, 0]
        np.negative(p, out=b[:, 0])
        b[:, 0, 1:] += p[:, :-1]
        b[:, 1:3] = X[:, 1:3]
        if self._n_kinds == 4:
            np.negative(p, out=b[:, 3])
        return b.reshape(-1).take(self._keep_idx)

    def _free(self, x: np.ndarray) -> np.ndarray:
        """The free response F = Phi X_k + lam U_{k-1} as (N, 3, I)."""
        n = self.n
        return (self._Phi1 @ x.reshape(3, n) + self._lam1 * self.u_prev).reshape(self.N, 3, n)

    def _vectors(self, x: np.ndarray, ref: np.ndarray, F: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of this formulation's QP, from the bounds of :meth:`_bounds_at`."""
        n, N = self.n, self.N
        if self.n_eq == 0:  # condensed: the rows' free part moves into the bounds
            free = self._rows(F)
            q = (self._W1 @ (F - ref.reshape(N, 3, n)).reshape(3 * N, n)).ravel()
            return q, lo - free, hi - free
        # sparse: X_k enters the first dynamics rows, the reference q
        q = self._q0.copy()
        q[self._x_slots] = self._q_ref * ref.ravel()
        eq = self._zeros_eq.copy()
        eq[:4 * n] = (self._Az1 @ np.vstack([x.reshape(3, n), self.u_prev])).ravel()
        return (q, *self._bounds(eq, lo, hi))

    def qp_vectors(self, x: np.ndarray, ref: np.ndarray, leader_p: np.ndarray,
                   ahead_p: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of the QP at state ``x`` (3I,), references ``ref`` (N, 3I) of X_{k+1..k+N}
        and leader positions ``leader_p`` (N,) at t_{k+1..k+N}.

        ``ahead_p`` (N, I), NaN where none: predicted front positions of vehicles that cut in
        ahead of a follower (needs ``cutin_rows``). Such a vehicle becomes the follower's
        predecessor in the spacing constraint: d_min to it holds, and d_max to the platoon
        predecessor is lifted while it is there.
        """
        return self._vectors(x, ref, self._free(x), *self._bounds_at(leader_p, ahead_p))

    def _exact(self, F: np.ndarray, ref: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               soft: bool = False, guess: ActiveSet | None = None
               ) -> tuple[np.ndarray, ActiveSet] | None:
        """The hard (or soft) QP's exact minimiser from ``guess`` (default: the last active
        set, moved one step), or None; see :mod:`perl_sumo.active_set`."""
        n, N = self.n, self.N
        E = (F - ref.reshape(N, 3, n)).reshape(3 * N, n)
        du_unc = (self._M1 @ E).ravel()

        def rows_of(dU: np.ndarray) -> np.ndarray:
            return self._rows((self._Gamma1 @ dU.reshape(N, n)).reshape(N, 3, n) + F)

        def grad(dU: np.ndarray) -> np.ndarray:  # 2H dU + q
            return (2.0 * self.H1 @ dU.reshape(N, n) + self._W1 @ E).ravel()

        if guess is None:
            guess = self._active.moved(self._shift_dst, keep_violated=soft)
        if not soft and guess.rows.size == 0:  # the common case, kept cheap
            r = self._rows((self._L1 @ E).reshape(N, 3, n) + F)
            if (r >= lo).all() and (r <= hi).all():
                return du_unc, guess
        if not soft:
            return active_set.solve(guess, du_unc, rows_of, self._A_rows, self._K2, lo, hi,
                                    self._twin, grad)
        return active_set.solve(guess, du_unc, rows_of, self._A_rows, self._K2,
                                self._soft_lo(lo), hi, self._twin, grad, self._is_soft,
                                self.cfg.slack_weight)

    def _soft_lo(self, lo: np.ndarray) -> np.ndarray:
        """Lower bounds of the soft QP: braking allowed down to the emergency deceleration."""
        lim = self.cfg.limits
        out = lo.copy()
        out[self._accel_in] += lim.a_emergency_mps2 - lim.a_min_mps2
        return out

    def _A_rows(self, S: np.ndarray) -> np.ndarray:
        """Rows S of the condensed constraint matrix (on dU), dense."""
        if self._A_dense is not None:
            return self._A_dense[S]
        return self._A_dU[S].toarray()

    def _active_from(self, dU: np.ndarray, F: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                     soft: bool, tol: float = 1e-4) -> ActiveSet:
        """The active set an (OSQP) solution shows: rows at or beyond a bound (to ``tol``)."""
        n, N = self.n, self.N
        r = self._rows((self._Gamma1 @ dU.reshape(N, n)).reshape(N, 3, n) + F)
        if soft:
            lo = self._soft_lo(lo)
        up, down = r > hi - tol, r < lo + tol
        rows = np.flatnonzero(up | down)
        side = np.where(up[rows], 1, -1)
        beyond = np.where(side > 0, r[rows] - hi[rows], lo[rows] - r[rows]) > tol
        return ActiveSet(rows, side, beyond & self._is_soft[rows] if soft else beyond & False)

    def _dual(self) -> np.ndarray:
        """The hard QP's last multipliers y (OSQP's sign: > 0 at an upper bound)."""
        if self._solver is not None:
            return self._solver.solution.y
        return self._hard.solve(raise_error=False).y  # public API: re-solves warm (rare path)

    def _run(self, prob: osqp.OSQP, solver, q, lo, hi, max_iter: int
             ) -> tuple[np.ndarray | None, int, float, int]:
        """Update (unless ``q`` is None: go on from the last iterate) and solve with at most
        ``max_iter`` iterations; (x, status, OSQP's update + solve time, iterations)."""
        if prob.settings.max_iter != max_iter:
            prob.settings.max_iter = max_iter
            if solver is not None:
                solver.update_settings(prob.settings)
            else:
                prob.update_settings(max_iter=max_iter)
        if solver is not None:
            if q is not None:
                solver.update_data_vec(q=q, l=lo, u=hi)
            solver.solve()
            info = solver.info
            x = solver.solution.x
        else:  # osqp's public interface (copies, checks)
            if q is not None:
                prob.update(q=q, l=lo, u=hi)
            res = prob.solve(raise_error=False)
            info, x = res.info, res.x
        ok = x is not None and np.isfinite(x.sum())
        return (x if ok else None), int(info.status_val), info.update_time + info.solve_time, \
            int(info.iter)

    def _solve(self, prob: osqp.OSQP, solver, q, lo, hi,
               polish: Callable[[np.ndarray], tuple[np.ndarray, ActiveSet] | None] | None = None
               ) -> tuple[np.ndarray | None, int, float, int,
                          tuple[np.ndarray, ActiveSet] | None]:
        """OSQP on the QP; with ``polish``, OSQP stops at the ``OSQP_CHECKPOINTS`` and the exact
        solver tries to prove the optimum from its iterate's active set before OSQP goes on
        (ADMM finds the active set long before it meets its tolerance). Returns (x, status,
        OSQP time, iterations, the exact solution or None)."""
        limit = self.cfg.max_iter
        stops = [k for k in OSQP_CHECKPOINTS if k < limit] + [limit] if polish else [limit]
        w, code, t, iters = self._run(prob, solver, q, lo, hi, stops[0])
        for stop in stops[1:]:
            # stopped at a checkpoint (max_iter, or 'inaccurate', which OSQP reports there)
            if code == _SOLVED or iters < stops[0] or w is None:
                break
            found = polish(w)  # type: ignore[misc]
            if found is not None:
                return w, code, t, iters, found
            w, code, t2, it2 = self._run(prob, solver, None, None, None, stop - iters)
            t, iters = t + t2, iters + it2
            if it2 < stop - (iters - it2):  # converged or gave up before the next checkpoint
                break
        return w, code, t, iters, None

    def _polisher(self, F: np.ndarray, ref: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  soft: bool) -> Callable[[np.ndarray], tuple[np.ndarray, ActiveSet] | None]:
        """The exact solver started from the active set an unconverged OSQP iterate shows."""
        nu = self.n * self.N

        def polish(w: np.ndarray) -> tuple[np.ndarray, ActiveSet] | None:
            guess = self._active_from(w[:nu], F, lo, hi, soft, tol=1e-2)
            return self._exact(F, ref, lo, hi, soft, guess)
        return polish

    def step(self, x: np.ndarray, ref: np.ndarray, leader_p: np.ndarray,
             ahead_p: np.ndarray | None = None) -> MPCStep:
        """Solve at measured state ``x`` and return the command; updates U_{k-1}.

        Order: the exact shortcut on the hard QP; OSQP on it (skipped right after an
        infeasible step); the exact shortcut on the soft QP; OSQP on it; the shifted plan.
        With the shortcut, an OSQP solve that has not converged at ``OSQP_CHECKPOINTS``
        hands its iterate's active set to the exact solver before it goes on.
        """
        t0 = time.perf_counter()
        n = self.n
        dU, status, qp_time, iters = None, "fallback", 0.0, 0
        if np.isfinite(x.sum() + ref.sum() + leader_p.sum() + self.u_prev.sum()):
            F = self._free(x)
            lo, hi = self._bounds_at(leader_p, ahead_p)
            shortcut = self.cfg.shortcut
            found = self._exact(F, ref, lo, hi) if shortcut else None
            if found is not None:
                (dU, self._active), status = found, "solved"
            else:
                q, l_all, u_all = self._vectors(x, ref, F, lo, hi)
                if self.plan is not None:
                    self._warm_start(x)
                if not self._last_soft:  # else infeasible last step: likely again, go soft
                    w, code, qp_time, iters, found = self._solve(
                        self._hard, self._solver, q, l_all, u_all,
                        self._polisher(F, ref, lo, hi, False) if shortcut else None)
                    if found is not None:
                        (dU, self._active), status = found, "solved"
                    elif w is not None and code in _OK:
                        dU = w[:n * self.N]
                        status = "solved" if code == _SOLVED else "inaccurate"
                        self._y = self._dual()
                        self._active = self._active_from(dU, F, lo, hi, soft=False)
                if dU is None:
                    found = self._exact(F, ref, lo, hi, soft=True) if shortcut else None
                    if found is None:
                        polish = self._polisher(F, ref, lo, hi, True) if shortcut else None
                        dU, t_soft, it_soft, meets_hard, found = self._solve_soft(
                            x, q, l_all, u_all, polish)
                        qp_time, iters = qp_time + t_soft, iters + it_soft
                        # a soft solution inside the hard limits is the hard QP's (at 1e-4)
                        status = "inaccurate" if meets_hard else "soft"
                        self._active = (ActiveSet.empty() if dU is None else
                                        self._active_from(dU, F, lo, hi, soft=True))
                    if found is not None:
                        dU, self._active = found
                        status = "soft" if self._soft_used(self._active) else "solved"
                self._last_soft = status == "soft"
        if dU is None:
            status = "fallback"  # non-finite data, or both QPs failed
            dU = (np.concatenate([self.plan[n:], np.zeros(n)])
                  if self.plan is not None else np.zeros(n * self.N))
            self._active = ActiveSet.empty()
        self.plan = dU
        u = self.u_prev + dU[:n]
        self.u_prev = u
        return MPCStep(u, status, time.perf_counter() - t0, qp_time, iters)

    def _soft_used(self, active: ActiveSet) -> bool:
        """Whether an exact soft solution leaves the hard QP: a row violated, or braking held
        at the emergency deceleration (beyond a_min)."""
        return bool(active.violated.any()
                    or np.isin(active.rows[active.side < 0], self._accel_in).any())

    def _warm_point(self, x: np.ndarray) -> np.ndarray:
        """The last plan shifted by one step (its tail is what this step's QP would choose if
        nothing had changed), as the hard QP's variables."""
        n, N = self.n, self.N
        w = np.concatenate([self.plan[n:], np.zeros(n)])
        if self.n_eq:  # the states that plan predicts, as z_k = [X_k, U_{k-1}]
            X = self._free(x) + (self._Gamma1 @ w.reshape(N, n)).reshape(N, 3, n)
            U = self.u_prev + np.cumsum(w.reshape(N, n), axis=0)
            w = np.concatenate([w, np.concatenate([X, U[:, None]], axis=1).ravel()])
        return w

    def _warm_start(self, x: np.ndarray) -> None:
        """Warm-start the hard QP from the shifted plan and the last multipliers, shifted."""
        n = self.n
        y = np.zeros(self.A.shape[0])
        if self._y is not None:  # the last OSQP multipliers; none after the shortcut
            src = self._shift_src
            y[self.n_eq:] = np.where(src >= 0, self._y[self.n_eq:][src], 0.0)
            if self.n_eq:
                y[:self.n_eq - 4 * n] = self._y[4 * n:self.n_eq]
        self._hard.warm_start(x=self._warm_point(x), y=y)

    def predicted_accelerations(self, x: np.ndarray, dU: np.ndarray) -> np.ndarray:
        """a_{k+1..k+N} (N, I) under the plan ``dU`` from state ``x``, through the MPC's model."""
        n = self.n
        p, v, a, u = x[:n], x[n:2 * n], x[2 * n:], self.u_prev.copy()
        out = []
        for j in range(self.N):
            u = u + dU[j * n:(j + 1) * n]
            p, v, a = self.model.step(p, v, a, u)
            out.append(a)
        return np.array(out)

    def _solve_soft(self, x: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    polish: Callable[[np.ndarray], tuple[np.ndarray, ActiveSet] | None] | None
                    = None) -> tuple[np.ndarray | None, float, int, bool,
                                     tuple[np.ndarray, ActiveSet] | None]:
        """Soft-constrained QP: spacing, speed and cut-in rows get slacks s >= 0; acceleration
        (and dynamics) rows are hard. Returns (dU or None, OSQP time, iterations, whether the
        converged solution meets the hard QP's rows to 1e-4: then it is that QP's solution too,
        as the objectives agree there and the soft feasible set contains the hard one)."""
        soft_rows, hard_rows = self._soft_rows, self._hard_rows
        ns, nw = soft_rows.size, self.P.shape[0]
        rho = self.cfg.slack_weight
        if self._soft is None:
            A = self.A.tocsr()
            self._A_soft = A[soft_rows]
            I_s = sp.identity(ns, format="csr")
            A = sp.vstack([
                sp.hstack([A[soft_rows], I_s]),                           # A w + s >= lo
                sp.hstack([A[soft_rows], -I_s]),                          # A w - s <= hi
                sp.hstack([A[hard_rows], sp.csr_matrix((hard_rows.size, ns))]),
                sp.hstack([sp.csr_matrix((ns, nw)), I_s]),                # s >= 0
            ], format="csc")
            P = sp.block_diag([self.P, 2.0 * rho * sp.identity(ns)], format="csc")
            self._soft = osqp.OSQP()
            m = A.shape[0]
            # The fallback needs the hard acceleration rows met, not 1e-6 optimality.
            settings = {**self._settings, "eps_abs": max(self.cfg.eps_abs, 1e-4),
                        "eps_rel": max(self.cfg.eps_rel, 1e-4)}
            self._soft.setup(P, np.zeros(nw + ns), A, np.full(m, -INF), np.full(m, INF),
                             **settings)
        inf = np.full(ns, INF)
        lim = self.cfg.limits
        lo_hard = lo[hard_rows].copy()
        is_accel = np.isin(hard_rows, self._accel_rows)
        lo_hard[is_accel] += lim.a_emergency_mps2 - lim.a_min_mps2  # emergency braking
        l_all = np.concatenate([lo[soft_rows], -inf, lo_hard, np.zeros(ns)])
        u_all = np.concatenate([inf, hi[soft_rows], hi[hard_rows], inf])
        if self.plan is not None:  # from the shifted plan, its slacks, no multipliers
            w0 = self._warm_point(x)
            r = self._A_soft @ w0
            s0 = np.maximum(0.0, np.maximum(lo[soft_rows] - r, r - hi[soft_rows]))
            self._soft.warm_start(x=np.concatenate([w0, s0]), y=np.zeros(l_all.size))
        w, code, t, iters, found = self._solve(
            self._soft, getattr(self._soft, "_solver", None),
            np.concatenate([q, np.full(ns, rho)]), l_all, u_all, polish)
        if found is not None:
            return found[0], t, iters, False, found
        if w is None:
            return None, t, iters, False, None
        dU = w[:self.n * self.N]
        if code in _OK:
            r = self.A @ w[:nw]
            return dU, t, iters, bool(np.all(r >= lo - 1e-4) and np.all(r <= hi + 1e-4)), None
        # An unconverged iterate is still usable if its accelerations keep the hard limits.
        a = self.predicted_accelerations(x, dU)
        tol = 1e-3
        if a.min() >= lim.a_emergency_mps2 - tol and a.max() <= lim.a_max_mps2 + tol:
            return dU, t, iters, False, None
        return None, t, iters, False, None
