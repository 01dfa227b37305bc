"""Centralised platoon MPC: each step's command from the QP of :mod:`perl_sumo.control.qp`.

Indexing (NOTES item 6): the cost weighs the predicted states X_{k+1..k+N} with Q and the
changes dU_{k..k+N-1} with q4; the constraints (20)-(22) hold on X_{k+1..k+N}. The spacing
constraint covers every follower, the first against the leader's predicted positions (NOTES
item 4). The applied command is U_{k-1} + dU*_{k|k} (NOTES item 5).

Each step, in order: the exact shortcut (``mpc.shortcut``: the last step's active set, moved
one step, proved optimal by the KKT conditions; :mod:`perl_sumo.control.active_set`); OSQP, set up
once (P and A are constant), with only q, l and u updated and warm-started from the shifted
plan and multipliers, stopping at ``OSQP_CHECKPOINTS`` for the exact solver to try its
iterate's active set. If the hard-constrained QP is infeasible or fails, the soft QP (spacing,
speed and cut-in rows relaxed by slacks with an exact-penalty weight; acceleration and dynamics
rows hard, braking allowed down to the emergency deceleration ``a_emergency_mps2``; OSQP
tolerance 1e-4; an unconverged iterate is accepted if its predicted accelerations keep those
limits) is solved the same way (status ``soft``); right after an infeasible step the hard QP
goes straight to the soft one. If that fails too, or the data are not finite, the previous plan
is shifted by one step (status ``fallback``), and with no previous plan the previous command is
held.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from perl_sumo.control.active_set import ActiveSet
from perl_sumo.control.model import VehicleModel
from perl_sumo.control.qp import INF, PlatoonQP, choose_formulation  # noqa: F401 (re-exported)
from perl_sumo.scenario.settings import MPCConfig

_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_OK = (_SOLVED, int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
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


class PlatoonMPC:
    """Centralised MPC for ``n_followers`` vehicles; see the module docstring. Its QP (rows,
    formulation, per-step data) is :attr:`qp`."""

    def __init__(
        self,
        cfg: MPCConfig,
        dt_s: float,
        n_followers: int,
        cutin_rows: bool = False,
        formulation: str | None = None,
    ):
        self.cfg = cfg
        self.n = n_followers
        self.N = cfg.horizon
        self.model = VehicleModel(dt_s, cfg.model)
        self.qp = qp = PlatoonQP(cfg, self.model, n_followers, cutin_rows, formulation)
        self.formulation = qp.formulation
        self._settings = dict(
            verbose=False,
            eps_abs=cfg.eps_abs,
            eps_rel=cfg.eps_rel,
            max_iter=cfg.max_iter,
            polishing=False,
            warm_starting=True,
            check_termination=cfg.check_termination,
        )
        self._hard = osqp.OSQP()
        self._hard.setup(
            qp.P, np.zeros(qp.P.shape[0]), qp.A, *qp.initial_bounds(), **self._settings
        )
        self._solver = getattr(self._hard, "_solver", None)  # osqp's C object: no per-call copies
        self._soft: osqp.OSQP | None = None
        self._y: np.ndarray | None = None
        self._last_soft = False
        self._active = ActiveSet.empty()
        self.u_prev = np.zeros(n_followers)
        self.plan: np.ndarray | None = None

    def reset(self, u_prev: np.ndarray) -> None:
        """Start a run with U_{-1} = ``u_prev`` and no previous plan."""
        self.u_prev = np.asarray(u_prev, dtype=float).copy()
        self.plan = None
        self._y = None
        self._last_soft = False
        self._active = ActiveSet.empty()

    def qp_vectors(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        leader_p: np.ndarray,
        ahead_p: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of the QP at state ``x`` (3I,), references ``ref`` (N, 3I) of X_{k+1..k+N}
        and leader positions ``leader_p`` (N,) at t_{k+1..k+N}.

        ``ahead_p`` (N, I), NaN where none: predicted front positions of vehicles that cut in
        ahead of a follower (needs ``cutin_rows``). Such a vehicle becomes the follower's
        predecessor in the spacing constraint: d_min to it holds, and d_max to the platoon
        predecessor is lifted while it is there.
        """
        qp = self.qp
        return qp.vectors(
            x, self.u_prev, ref, qp.free(x, self.u_prev), *qp.bounds_at(leader_p, ahead_p)
        )

    def _exact(
        self,
        F: np.ndarray,
        ref: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        soft: bool = False,
        guess: ActiveSet | None = None,
    ) -> tuple[np.ndarray, ActiveSet] | None:
        """The exact minimiser from ``guess``, by default the last active set moved a step."""
        if guess is None:
            guess = self._active.moved(self.qp.shift_dst, keep_violated=soft, extend=self.qp.extend)
        return self.qp.exact(F, ref, lo, hi, guess, soft)

    def _dual(self) -> np.ndarray:
        """The hard QP's last multipliers y (OSQP's sign: > 0 at an upper bound)."""
        if self._solver is not None:
            return self._solver.solution.y
        return self._hard.solve(raise_error=False).y  # public API: re-solves warm (rare path)

    def _run(
        self, prob: osqp.OSQP, solver, q, lo, hi, max_iter: int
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
        return (
            (x if ok else None),
            int(info.status_val),
            info.update_time + info.solve_time,
            int(info.iter),
        )

    def _solve(
        self,
        prob: osqp.OSQP,
        solver,
        q,
        lo,
        hi,
        polish: Callable[[np.ndarray], tuple[np.ndarray, ActiveSet] | None] | None = None,
    ) -> tuple[np.ndarray | None, int, float, int, tuple[np.ndarray, ActiveSet] | None]:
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

    def _polisher(
        self, F: np.ndarray, ref: np.ndarray, lo: np.ndarray, hi: np.ndarray, soft: bool
    ) -> Callable[[np.ndarray], tuple[np.ndarray, ActiveSet] | None]:
        """The exact solver started from the active set an unconverged OSQP iterate shows."""
        nu = self.n * self.N

        def polish(w: np.ndarray) -> tuple[np.ndarray, ActiveSet] | None:
            guess = self.qp.active_from(w[:nu], F, lo, hi, soft, tol=1e-2)
            return self._exact(F, ref, lo, hi, soft, guess)

        return polish

    def step(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        leader_p: np.ndarray,
        ahead_p: np.ndarray | None = None,
    ) -> MPCStep:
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
            qp = self.qp
            F = qp.free(x, self.u_prev)
            lo, hi = qp.bounds_at(leader_p, ahead_p)
            shortcut = self.cfg.shortcut
            found = self._exact(F, ref, lo, hi) if shortcut else None
            if found is not None:
                (dU, self._active), status = found, "solved"
            else:
                q, l_all, u_all = qp.vectors(x, self.u_prev, ref, F, lo, hi)
                if self.plan is not None:
                    self._warm_start(x)
                if not self._last_soft:  # else infeasible last step: likely again, go soft
                    w, code, qp_time, iters, found = self._solve(
                        self._hard,
                        self._solver,
                        q,
                        l_all,
                        u_all,
                        self._polisher(F, ref, lo, hi, False) if shortcut else None,
                    )
                    if found is not None:
                        (dU, self._active), status = found, "solved"
                    elif w is not None and code in _OK:
                        dU = w[: n * self.N]
                        status = "solved" if code == _SOLVED else "inaccurate"
                        self._y = self._dual()
                        self._active = qp.active_from(dU, F, lo, hi, soft=False)
                if dU is None:
                    found = self._exact(F, ref, lo, hi, soft=True) if shortcut else None
                    if found is None:
                        polish = self._polisher(F, ref, lo, hi, True) if shortcut else None
                        dU, t_soft, it_soft, meets_hard, found = self._solve_soft(
                            x, q, l_all, u_all, polish
                        )
                        qp_time, iters = qp_time + t_soft, iters + it_soft
                        # a soft solution inside the hard limits is the hard QP's (at 1e-4)
                        status = "inaccurate" if meets_hard else "soft"
                        self._active = (
                            ActiveSet.empty()
                            if dU is None
                            else qp.active_from(dU, F, lo, hi, soft=True)
                        )
                    if found is not None:
                        dU, self._active = found
                        status = "soft" if self._soft_used(self._active) else "solved"
                self._last_soft = status == "soft"
        if dU is None:
            status = "fallback"  # non-finite data, or both QPs failed
            dU = (
                np.concatenate([self.plan[n:], np.zeros(n)])
                if self.plan is not None
                else np.zeros(n * self.N)
            )
            self._active = ActiveSet.empty()
        self.plan = dU
        u = self.u_prev + dU[:n]
        self.u_prev = u
        return MPCStep(u, status, time.perf_counter() - t0, qp_time, iters)

    def _soft_used(self, active: ActiveSet) -> bool:
        """Whether an exact soft solution leaves the hard QP: a row violated, or braking held
        at the emergency deceleration (beyond a_min)."""
        return bool(
            active.violated.any() or np.isin(active.rows[active.side < 0], self.qp.accel_in).any()
        )

    def _warm_start(self, x: np.ndarray) -> None:
        """Warm-start the hard QP from the shifted plan and the last multipliers, shifted."""
        n = self.n
        qp = self.qp
        y = np.zeros(qp.A.shape[0])
        if self._y is not None:  # the last OSQP multipliers; none after the shortcut
            src, ne = qp.shift_src, qp.n_eq
            y[ne:] = np.where(src >= 0, self._y[ne:][src], 0.0)
            if ne:
                y[: ne - 4 * n] = self._y[4 * n : ne]
        self._hard.warm_start(x=qp.warm_point(x, self.u_prev, self.plan), y=y)

    def _solve_soft(
        self,
        x: np.ndarray,
        q: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        polish: Callable[[np.ndarray], tuple[np.ndarray, ActiveSet] | None] | None = None,
    ) -> tuple[np.ndarray | None, float, int, bool, tuple[np.ndarray, ActiveSet] | None]:
        """Soft-constrained QP: spacing, speed and cut-in rows get slacks s >= 0; acceleration
        (and dynamics) rows are hard. Returns (dU or None, OSQP time, iterations, whether the
        converged solution meets the hard QP's rows to 1e-4: then it is that QP's solution too,
        as the objectives agree there and the soft feasible set contains the hard one)."""
        qp = self.qp
        soft_rows, hard_rows = qp.soft_rows, qp.hard_rows
        ns, nw = soft_rows.size, qp.P.shape[0]
        rho = self.cfg.slack_weight
        if self._soft is None:
            A = qp.A.tocsr()
            self._A_soft = A[soft_rows]
            I_s = sp.identity(ns, format="csr")
            A = sp.vstack(
                [
                    sp.hstack([A[soft_rows], I_s]),  # A w + s >= lo
                    sp.hstack([A[soft_rows], -I_s]),  # A w - s <= hi
                    sp.hstack([A[hard_rows], sp.csr_matrix((hard_rows.size, ns))]),
                    sp.hstack([sp.csr_matrix((ns, nw)), I_s]),  # s >= 0
                ],
                format="csc",
            )
            P = sp.block_diag([qp.P, 2.0 * rho * sp.identity(ns)], format="csc")
            self._soft = osqp.OSQP()
            m = A.shape[0]
            # The fallback needs the hard acceleration rows met, not 1e-6 optimality.
            settings = {
                **self._settings,
                "eps_abs": max(self.cfg.eps_abs, 1e-4),
                "eps_rel": max(self.cfg.eps_rel, 1e-4),
            }
            self._soft.setup(P, np.zeros(nw + ns), A, np.full(m, -INF), np.full(m, INF), **settings)
        inf = np.full(ns, INF)
        lim = self.cfg.limits
        lo_braking = lo.copy()
        lo_braking[qp.accel_rows] += qp.emergency_mps2  # emergency braking allowed
        l_all = np.concatenate([lo[soft_rows], -inf, lo_braking[hard_rows], np.zeros(ns)])
        u_all = np.concatenate([inf, hi[soft_rows], hi[hard_rows], inf])
        if self.plan is not None:  # from the shifted plan, its slacks, no multipliers
            w0 = qp.warm_point(x, self.u_prev, self.plan)
            r = self._A_soft @ w0
            s0 = np.maximum(0.0, np.maximum(lo[soft_rows] - r, r - hi[soft_rows]))
            self._soft.warm_start(x=np.concatenate([w0, s0]), y=np.zeros(l_all.size))
        w, code, t, iters, found = self._solve(
            self._soft,
            getattr(self._soft, "_solver", None),
            np.concatenate([q, np.full(ns, rho)]),
            l_all,
            u_all,
            polish,
        )
        if found is not None:
            return found[0], t, iters, False, found
        if w is None:
            return None, t, iters, False, None
        dU = w[: self.n * self.N]
        if code in _OK:
            r = qp.A @ w[:nw]
            return dU, t, iters, bool(np.all(r >= lo - 1e-4) and np.all(r <= hi + 1e-4)), None
        # An unconverged iterate is still usable if its accelerations keep the hard limits.
        a = qp.predicted_accelerations(x, self.u_prev, dU)
        tol = 1e-3
        if a.min() >= lim.a_emergency_mps2 - tol and a.max() <= lim.a_max_mps2 + tol:
            return dU, t, iters, False, None
        return None, t, iters, False, None
