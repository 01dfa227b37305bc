"""Centralised platoon MPC: the condensed QP of eqs. (12)-(28) over the command changes dU.

Indexing (NOTES item 6): the cost weighs the predicted states X_{k+1..k+N} with Q and the
changes dU_{k..k+N-1} with q4; the constraints (20)-(22) hold on X_{k+1..k+N}. The spacing
constraint covers every follower, the first against the leader's predicted positions (NOTES
item 4). The applied command is U_{k-1} + dU*_{k|k} (NOTES item 5).

OSQP is set up once (P and A are constant); each step updates only q, l and u and warm-starts.
If the hard-constrained QP is infeasible or fails, a soft QP (spacing and speed rows relaxed by
slacks with an exact-penalty weight; acceleration rows hard, braking allowed down to the
emergency deceleration ``a_emergency_mps2``; tolerance 1e-4; an unconverged iterate is accepted
if it keeps those limits) is solved instead (status ``soft``);
if that fails too, or the data are not finite, the previous plan is shifted by one step (status
``fallback``), and with no previous plan the previous command is held.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from perl_sumo.config import MPCConfig
from perl_sumo.model import VehicleModel, condensed_prediction

_OK = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


@dataclass(frozen=True)
class MPCStep:
    """One MPC solve."""

    u: np.ndarray
    """Speed command of each follower, U_{k-1} + dU*_{k|k} [m/s], shape ``(I,)``."""
    status: str
    """``solved``, ``inaccurate``, ``soft`` or ``fallback``."""
    solve_time_s: float
    """Wall time of the vector update and solve [s]."""


def spacing_matrix(n: int) -> np.ndarray:
    """D with (D p)_i = p_{i-1} - p_i for followers i >= 2 and (D p)_1 = -p_1 (leader added)."""
    return np.eye(n, k=-1) - np.eye(n)


class PlatoonMPC:
    """Condensed centralised MPC for ``n_followers`` vehicles; see the module docstring."""

    def __init__(self, cfg: MPCConfig, dt_s: float, n_followers: int, cutin_rows: bool = False):
        self.cfg = cfg
        self.n = n = n_followers
        self.N = N = cfg.horizon
        self.model = VehicleModel(dt_s, cfg.model)
        Phi, lam, Gamma = condensed_prediction(self.model, n, N)
        qdiag = np.concatenate([np.full(n, cfg.q_position), np.full(n, cfg.q_velocity),
                                np.full(n, cfg.q_acceleration)])
        Omega = np.tile(qdiag, N)  # diagonal of blockdiag(Q, ..., Q)
        H = Gamma.T @ (Omega[:, None] * Gamma) + cfg.q_control_change * np.eye(n * N)
        self.H = H
        GO = 2.0 * Gamma.T * Omega  # 2 Gamma' Omega
        self._q_x, self._q_u, self._q_ref = GO @ Phi, GO @ lam, GO
        kinds = ["spacing", "speed", "accel"] + (["cutin"] if cutin_rows else [])
        m = len(kinds) * n  # constraint rows per horizon step
        G = np.zeros((m, 3 * n))
        G[:n, :n] = spacing_matrix(n)
        G[n:3 * n, n:] = np.eye(2 * n)
        if cutin_rows:  # -p_i, offset by the cut-in vehicle's predicted front position
            G[3 * n:, :n] = -np.eye(n)
        Gbar = np.kron(np.eye(N), G)
        A_full = Gbar @ Gamma
        # Rows no command can influence (spacing and speed at k+1 follow from the measured
        # state alone) are dropped: they could only make the QP infeasible.
        keep = np.abs(A_full).max(axis=1) > 1e-12
        self._A = A_full[keep]
        self._c_x, self._c_u = (Gbar @ Phi)[keep], (Gbar @ lam)[keep]
        lim = cfg.limits
        ones = np.ones(n)
        lo = [lim.d_min_m * ones, lim.v_min_mps * ones, lim.a_min_mps2 * ones]
        hi = [lim.d_max_m * ones, lim.v_max_mps * ones, lim.a_max_mps2 * ones]
        if cutin_rows:  # inactive until a vehicle cuts in
            lo.append(-np.inf * ones)
            hi.append(np.inf * ones)
        self._lo = np.tile(np.concatenate(lo), N)[keep]
        self._hi = np.tile(np.concatenate(hi), N)[keep]
        leader = np.zeros((m * N, N))  # first-follower spacing rows get the leader's p
        leader[np.arange(N) * m, np.arange(N)] = 1.0
        self._c_leader = leader[keep]
        kind = np.tile(np.repeat(np.array(kinds), n), N)[keep]
        self.row_kind = kind
        """Which constraint each QP row is: ``spacing``, ``speed``, ``accel`` or ``cutin``."""
        self._row_follower = np.tile(np.arange(n), len(kinds) * N)[keep]
        self._row_step = np.repeat(np.arange(N), m)[keep]
        self._cutin = np.flatnonzero(kind == "cutin")
        self._cutin_spacing = np.flatnonzero(kind == "spacing")
        self._soft_rows = np.flatnonzero(kind != "accel")
        self._hard_rows = np.flatnonzero(kind == "accel")
        self._settings = dict(verbose=False, eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel,
                              max_iter=cfg.max_iter, polishing=False, warm_starting=True)
        self._hard = osqp.OSQP()
        zeros = np.zeros(n * N)
        self._hard.setup(sp.triu(sp.csc_matrix(2.0 * H), format="csc"), zeros,
                         sp.csc_matrix(self._A), self._lo.copy(), self._hi.copy(),
                         **self._settings)
        self._soft: osqp.OSQP | None = None
        self.u_prev = np.zeros(n)
        self.plan: np.ndarray | None = None

    def reset(self, u_prev: np.ndarray) -> None:
        """Start a run with U_{-1} = ``u_prev`` and no previous plan."""
        self.u_prev = np.asarray(u_prev, dtype=float).copy()
        self.plan = None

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
        q = self._q_x @ x + self._q_u @ self.u_prev - self._q_ref @ ref.reshape(-1)
        free = self._c_x @ x + self._c_u @ self.u_prev + self._c_leader @ leader_p
        lo, hi = self._lo - free, self._hi - free
        if ahead_p is not None and self._cutin.size:
            rows = self._cutin
            p_ahead = ahead_p[self._row_step[rows], self._row_follower[rows]]
            present = np.isfinite(p_ahead)
            lo[rows] = np.where(present, self.cfg.limits.d_min_m - p_ahead - free[rows], -np.inf)
            cut = np.isfinite(ahead_p).any(axis=0)  # followers with a cut-in this step
            lifted = self._cutin_spacing[cut[self._row_follower[self._cutin_spacing]]]
            hi[lifted] = np.inf
        return q, lo, hi

    def step(self, x: np.ndarray, ref: np.ndarray, leader_p: np.ndarray,
             ahead_p: np.ndarray | None = None) -> MPCStep:
        """Solve at measured state ``x`` and return the command; updates U_{k-1}."""
        t0 = time.perf_counter()
        q, lo, hi = self.qp_vectors(x, ref, leader_p, ahead_p)
        dU, status = None, "fallback"
        if np.all(np.isfinite(q)) and not np.any(np.isnan(lo)) and not np.any(np.isnan(hi)) \
                and np.all(np.isfinite(x)):
            self._hard.update(q=q, l=lo, u=hi)
            res = self._hard.solve(raise_error=False)
            if res.info.status_val in _OK and np.all(np.isfinite(res.x)):
                dU = res.x
                ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
                status = "solved" if ok else "inaccurate"
            else:
                dU = self._solve_soft(q, lo, hi)
                status = "soft"
        if dU is None:
            status = "fallback"  # non-finite data, or both QPs failed
            dU = (np.concatenate([self.plan[self.n:], np.zeros(self.n)])
                  if self.plan is not None else np.zeros(self.n * self.N))
        self.plan = dU
        u = self.u_prev + dU[:self.n]
        self.u_prev = u
        return MPCStep(u=u, status=status, solve_time_s=time.perf_counter() - t0)

    def _solve_soft(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
        """Soft-constrained QP: spacing and speed rows get slacks s >= 0, acceleration is hard."""
        soft_rows, hard_rows = self._soft_rows, self._hard_rows
        ns, nz = soft_rows.size, self.n * self.N
        rho = self.cfg.slack_weight
        if self._soft is None:
            A_soft = self._A[soft_rows]
            I_s = sp.eye(ns)
            A = sp.vstack([
                sp.hstack([sp.csc_matrix(A_soft), I_s]),          # A dU + s >= lo
                sp.hstack([sp.csc_matrix(A_soft), -I_s]),         # A dU - s <= hi
                sp.hstack([sp.csc_matrix(self._A[hard_rows]), sp.csc_matrix((hard_rows.size, ns))]),
                sp.hstack([sp.csc_matrix((ns, nz)), I_s]),        # s >= 0
            ], format="csc")
            P = sp.block_diag([sp.csc_matrix(2.0 * self.H), 2.0 * rho * sp.eye(ns)], format="csc")
            self._soft = osqp.OSQP()
            m = A.shape[0]
            # The fallback needs the hard acceleration rows met, not 1e-6 optimality.
            settings = {**self._settings, "eps_abs": max(self.cfg.eps_abs, 1e-4),
                        "eps_rel": max(self.cfg.eps_rel, 1e-4)}
            self._soft.setup(sp.triu(P, format="csc"), np.zeros(nz + ns), A, -np.inf * np.ones(m),
                             np.inf * np.ones(m), **settings)
        inf = np.full(ns, np.inf)
        lim = self.cfg.limits
        lo_accel = lo[hard_rows] + (lim.a_emergency_mps2 - lim.a_min_mps2)  # emergency braking
        l_all = np.concatenate([lo[soft_rows], -inf, lo_accel, np.zeros(ns)])
        u_all = np.concatenate([inf, hi[soft_rows], hi[hard_rows], inf])
        self._soft.update(q=np.concatenate([q, np.full(ns, rho)]), l=l_all, u=u_all)
        res = self._soft.solve(raise_error=False)
        if res.x is None or not np.all(np.isfinite(res.x)):
            return None
        dU = res.x[:nz]
        if res.info.status_val in _OK:
            return dU
        # An unconverged iterate is still usable if it keeps the acceleration limits.
        a = self._A[hard_rows] @ dU
        tol = 1e-3
        if np.all(a >= lo_accel - tol) and np.all(a <= hi[hard_rows] + tol):
            return dU
        return None
