"""Centralised platoon MPC: each step's command from the QP of :mod:`perl_sumo.control.qp`.

Indexing (NOTES item 6): the cost weighs the predicted states X_{k+1..k+N} with Q and the
changes dU_{k..k+N-1} with q4; the constraints (20)-(22) hold on X_{k+1..k+N}. The spacing
constraint covers every follower, the first against the leader's predicted positions (NOTES
item 4). The applied command is U_{k-1} + dU*_{k|k} (NOTES item 5).

Each step, in order (the path chosen by ``benchmarks/run.py``'s ``qp`` section):

1. the exact shortcut (``mpc.shortcut``): with DAQP, the unconstrained minimiser if it meets
   every row (most steps in free flow); with OSQP, the last step's active set, moved one step,
   kept if the KKT conditions prove it optimal (:mod:`perl_sumo.control.active_set`). Measured
   (``benchmarks/run.py``, section ``qp``): the active-set shortcut is far faster than OSQP at
   I = 64, but slower than DAQP's own warm-started active set at I = 4, most of all on steps
   with many active or violated rows (:attr:`PlatoonMPC.active_set_shortcut`);
2. the hard QP through the step's solver (``mpc.solver``, :func:`choose_solver`): DAQP on the
   condensed QP for small platoons (:mod:`perl_sumo.control.dense_qp`), OSQP (set up once,
   warm-started from the shifted plan and multipliers, tolerance ``eps_abs``/``eps_rel``) on
   the ``formulation``'s QP for large ones; right after a soft step it goes straight to 3;
3. if the hard QP is infeasible: the soft QP (spacing, speed and cut-in rows relaxed by slacks
   s >= 0 with the exact penalty rho s + rho s^2, rho = ``slack_weight``; acceleration rows
   hard, braking allowed down to ``a_emergency_mps2``), by the shortcut, then the same solver,
   solved to optimality (status ``soft``, or ``solved`` when no slack is used; DAQP's own soft
   constraints, weighted to the same penalty, :mod:`perl_sumo.control.dense_qp`);
4. if that fails too, or the data are not finite, the previous plan shifted by one step
   (status ``fallback``), and with no previous plan the previous command held.

Only converged solutions are used: no unconverged iterate is ever accepted.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from perl_sumo.control.active_set import ActiveSet
from perl_sumo.control.dense_qp import DenseQP
from perl_sumo.control.qp import INF, PlatoonQP, choose_formulation  # noqa: F401 (re-exported)
from perl_sumo.control.step_data import StepData
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.settings import Dynamics, MPCConfig

_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
DAQP_MAX_VARIABLES = 320
"""``auto`` solver: DAQP up to this many condensed variables I N, OSQP beyond. Measured by
``benchmarks/run.py`` (section ``mpc``, paper-s2, affine, the solver on every step, median per
step, load average 6-9 on 2 cores): DAQP 27 / 47 us against OSQP's 119 / 330 us at I = 4, N = 5
/ 20; 371 us against 980 us at I = 16, N = 20; 306 against 722 us at I = 64, N = 5; but 23.6 ms
against 8.0 ms at I = 64, N = 20, where the dense solver's cost grows with (I N)^2 and OSQP,
with the active-set shortcut in front (median 62 us, p99 1.8 ms), is the path."""


def choose_solver(n_followers: int, horizon: int) -> str:
    """``auto``'s solver: ``daqp`` (dense, condensed) while I N <= ``DAQP_MAX_VARIABLES``, else
    ``osqp``."""
    return "daqp" if n_followers * horizon <= DAQP_MAX_VARIABLES else "osqp"


@dataclass(frozen=True)
class MPCStep:
    """One MPC solve."""

    u: np.ndarray
    """Speed command of each follower, U_{k-1} + dU*_{k|k} [m/s], shape ``(I,)``."""
    status: str
    """``solved``, ``soft`` or ``fallback``."""
    solve_time_s: float
    """Wall time of the whole step: QP vectors, update, solve, command [s]."""
    qp_time_s: float = float("nan")
    """The solver's own reported time of the step's solve(s) [s] (0: the shortcut)."""
    iterations: int = 0
    """Solver iterations of the step (hard and soft QP together; 0: the shortcut)."""


@dataclass(frozen=True)
class RecordedQP:
    """One step's QP as the MPC met it, in condensed form (Hessian ``qp.H`` and rows
    ``qp.A_dU`` of the MPC's :class:`~perl_sumo.control.qp.PlatoonQP`), with its answer."""

    q: np.ndarray
    """Linear term of 1/2 dU' 2H dU + q' dU."""
    lo: np.ndarray
    """Lower bounds of the hard QP's rows A_dU dU."""
    hi: np.ndarray
    """Upper bounds of the rows (hard and soft QP)."""
    lo_soft: np.ndarray
    """Lower bounds of the soft QP's rows (emergency braking allowed)."""
    status: str
    """The MPC's status of the step."""
    du: np.ndarray
    """The MPC's plan dU_{k..k+N-1} (its first I entries are the applied move) [m/s]."""
    solve_time_s: float
    """The MPC's wall time of the step [s]."""
    cpu_time_s: float = float("nan")
    """The CPU time this thread spent in the step [s]: below ``solve_time_s`` by the time the
    process waited for a core (a shared machine's load), which no solver can shorten."""


class PlatoonMPC:
    """Centralised MPC for ``n_followers`` vehicles; see the module docstring. Its QP (rows,
    formulation, per-step data) is :attr:`qp`. With ``record`` (a list), every step's QP is
    appended to it as a :class:`RecordedQP` (for the benchmark; off by default).

    ``dynamics`` (one per follower, e.g. ``Scenario.mpc_dynamics()``) is the MPC's model of each
    follower; by default every follower is ``cfg.model`` (the homogeneous platoon, unchanged).
    ``per_vehicle`` forces the per-vehicle prediction even for equal models (tests, benchmarks).
    """

    def __init__(
        self,
        cfg: MPCConfig,
        dt_s: float,
        n_followers: int,
        cutin_rows: bool = False,
        formulation: str | None = None,
        record: list | None = None,
        dynamics: Sequence[Dynamics] | None = None,
        per_vehicle: bool | None = None,
    ):
        self.cfg = cfg
        self.n = n_followers
        self.N = cfg.horizon
        self.model = VehicleModel(dt_s, cfg.model)
        models = None if dynamics is None else [VehicleModel(dt_s, d) for d in dynamics]
        self.qp = qp = PlatoonQP(
            cfg, self.model, n_followers, cutin_rows, formulation, models, per_vehicle
        )
        self.formulation = qp.formulation
        self.solver = (
            choose_solver(n_followers, cfg.horizon) if cfg.solver == "auto" else cfg.solver
        )
        self.record = record
        self.active_set_shortcut = self.solver == "osqp"
        """With ``mpc.shortcut``: try the last step's active set (True) or only the unconstrained
        minimiser (False: DAQP's own warm start does better, as measured)."""
        self._dense = DenseQP(qp, cfg.slack_weight) if self.solver == "daqp" else None
        self._settings = dict(
            verbose=False,
            eps_abs=cfg.eps_abs,
            eps_rel=cfg.eps_rel,
            max_iter=cfg.max_iter,
            polishing=False,
            warm_starting=True,
            check_termination=cfg.check_termination,
        )
        self._hard: osqp.OSQP | None = None
        if self._dense is None:
            self._hard = osqp.OSQP()
            self._hard.setup(
                qp.P, np.zeros(qp.P.shape[0]), qp.A, *qp.initial_bounds(), **self._settings
            )
        self._soft = None if self._dense is not None else self._setup_osqp_soft()
        self._y: np.ndarray | None = None
        self._last_soft = False
        self._active = ActiveSet.empty()
        self._is_accel = np.zeros(qp.is_soft.size, dtype=bool)
        self._is_accel[qp.accel_in] = True
        self.u_prev = np.zeros(n_followers)
        self.plan: np.ndarray | None = None
        self._data = StepData(n_followers, cfg.horizon)
        self._free_flow = cfg.shortcut and not self.active_set_shortcut
        """DAQP's shortcut, the unconstrained minimiser, tried first by :meth:`PlatoonQP.free_flow`
        (steps without a cut-in): it needs no bounds when it holds, most steps in free flow."""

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

    def step(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        leader_p: np.ndarray,
        ahead_p: np.ndarray | None = None,
    ) -> MPCStep:
        """Solve at measured state ``x`` and return the command; updates U_{k-1}. The order of
        the paths is the module docstring's."""
        t0 = time.perf_counter()
        c0 = time.thread_time() if self.record is not None else 0.0
        n = self.n
        dU, status, qp_time, iters = None, "fallback", 0.0, 0
        data = self._data
        finite = data.load(x, self.u_prev, ref, leader_p)  # one check of all four
        if finite:
            qp = self.qp
            F = qp.free(data.x, data.u_prev)
            cond = None  # the condensed q, l, u: computed once, for the dense solver and record
            shortcut = self.cfg.shortcut and self.active_set_shortcut
            free_flow = self._free_flow and not qp.cut_in(ahead_p)
            found = qp.free_flow(F, data.ref, data.leader_p) if free_flow else None
            if found is None or self.record is not None:  # (qp.free_flow needs no bounds)
                lo, hi = qp.bounds_at(leader_p, ahead_p)
            if shortcut:
                found = self._exact(F, ref, lo, hi)
            elif self.cfg.shortcut and not free_flow:  # DAQP's shortcut on a cut-in step
                found = qp.unconstrained(F, ref, lo, hi)
            if found is not None:
                (dU, self._active), status = found, "solved"
            else:
                if self._dense is not None:
                    cond = qp.condensed_vectors(F, ref, lo, hi)
                if not self._last_soft:  # else infeasible last step: likely again, go soft
                    dU, qp_time, iters = self._solve_hard(x, ref, F, lo, hi, cond)
                    if dU is not None:
                        status = "solved"
                        if self.active_set_shortcut:  # the next step's guess
                            self._active = qp.active_from(dU, F, lo, hi, soft=False)
                if dU is None:
                    found = self._exact(F, ref, lo, hi, soft=True) if shortcut else None
                    if found is None:
                        dU, t_soft, it_soft = self._solve_soft(x, ref, F, lo, hi, cond)
                        qp_time, iters = qp_time + t_soft, iters + it_soft
                        self._active = (
                            ActiveSet.empty()
                            if dU is None
                            else qp.active_from(dU, F, lo, hi, soft=True, tol=1e-6)
                        )
                    else:
                        dU, self._active = found
                    if dU is not None:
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
        wall = time.perf_counter() - t0
        cpu = time.thread_time() - c0 if self.record is not None else 0.0
        if self.record is not None and finite:
            q, lo_c, hi_c = cond if cond is not None else qp.condensed_vectors(F, ref, lo, hi)
            lo_s = self.qp.soft_lo(lo) - (lo - lo_c)
            self.record.append(RecordedQP(q, lo_c, hi_c, lo_s, status, dU.copy(), wall, cpu))
        self.u_prev = u
        return MPCStep(u, status, wall, qp_time, iters)

    def _soft_used(self, active: ActiveSet) -> bool:
        """Whether a soft solution leaves the hard QP: a row violated, or braking held at the
        emergency deceleration (beyond a_min)."""
        return bool(active.violated.any() or self._is_accel[active.rows[active.side < 0]].any())

    def _solve_hard(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        F: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        cond: tuple | None = None,
    ) -> tuple[np.ndarray | None, float, int]:
        """The hard QP through the step's solver: (dU or None, solver time, iterations);
        ``cond``: the step's condensed q, l, u (the dense solver's data)."""
        qp = self.qp
        if self._dense is not None:
            return self._dense.hard(*(cond or qp.condensed_vectors(F, ref, lo, hi)))
        q, l_all, u_all = qp.vectors(x, self.u_prev, ref, F, lo, hi)
        prob = self._hard
        prob.update(q=q, l=l_all, u=u_all)
        if self.plan is not None:
            self._warm_start(x)
        res = prob.solve(raise_error=False)
        info = res.info
        t, it = info.update_time + info.solve_time, int(info.iter)
        if int(info.status_val) != _SOLVED or not np.isfinite(res.x.sum()):
            return None, t, it
        self._y = res.y
        return res.x[: self.n * self.N], t, it

    def _warm_start(self, x: np.ndarray) -> None:
        """Warm-start OSQP's hard QP from the shifted plan and the last multipliers, shifted."""
        n = self.n
        qp = self.qp
        y = np.zeros(qp.A.shape[0])
        if self._y is not None:  # the last OSQP multipliers; none after the shortcut
            src, ne = qp.shift_src, qp.n_eq
            y[ne:] = np.where(src >= 0, self._y[ne:][src], 0.0)
            if ne:
                y[: ne - 4 * n] = self._y[4 * n : ne]
        self._hard.warm_start(x=qp.warm_point(x, self.u_prev, self.plan), y=y)

    def _setup_osqp_soft(self) -> osqp.OSQP:
        """OSQP's soft QP (variables [w, s], module docstring step 3), set up once in
        ``__init__``: on the first soft step its set-up and factorisation would lie inside that
        step."""
        qp = self.qp
        soft_rows, hard_rows = qp.soft_rows, qp.hard_rows
        ns, nw = soft_rows.size, qp.P.shape[0]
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
        P = sp.block_diag([qp.P, 2.0 * self.cfg.slack_weight * sp.identity(ns)], format="csc")
        soft = osqp.OSQP()
        m = A.shape[0]
        soft.setup(P, np.zeros(nw + ns), A, np.full(m, -INF), np.full(m, INF), **self._settings)
        return soft

    def _solve_soft(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        F: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        cond: tuple | None = None,
    ) -> tuple[np.ndarray | None, float, int]:
        """The soft QP (module docstring, step 3) solved to optimality through the step's
        solver: (dU or None, solver time, iterations); ``cond`` as in :meth:`_solve_hard`."""
        qp = self.qp
        if self._dense is not None:
            q, lo_c, hi_c = cond or qp.condensed_vectors(F, ref, lo, hi)
            dU, t, it = self._dense.soft(q, qp.soft_lo(lo) - (lo - lo_c), hi_c)
            return dU, t, it
        q, lo, hi = qp.vectors(x, self.u_prev, ref, F, lo, hi)
        soft_rows, hard_rows = qp.soft_rows, qp.hard_rows
        ns = soft_rows.size
        rho = self.cfg.slack_weight
        inf = np.full(ns, INF)
        lo_braking = lo.copy()
        lo_braking[qp.accel_rows] += qp.emergency_mps2  # emergency braking allowed
        l_all = np.concatenate([lo[soft_rows], -inf, lo_braking[hard_rows], np.zeros(ns)])
        u_all = np.concatenate([inf, hi[soft_rows], hi[hard_rows], inf])
        self._soft.update(q=np.concatenate([q, np.full(ns, rho)]), l=l_all, u=u_all)
        if self.plan is not None:  # from the shifted plan, its slacks, no multipliers
            w0 = qp.warm_point(x, self.u_prev, self.plan)
            r = self._A_soft @ w0
            s0 = np.maximum(0.0, np.maximum(lo[soft_rows] - r, r - hi[soft_rows]))
            self._soft.warm_start(x=np.concatenate([w0, s0]), y=np.zeros(l_all.size))
        res = self._soft.solve(raise_error=False)
        info = res.info
        t, it = info.update_time + info.solve_time, int(info.iter)
        if int(info.status_val) != _SOLVED or not np.isfinite(res.x.sum()):
            return None, t, it
        return res.x[: self.n * self.N], t, it
