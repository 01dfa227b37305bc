"""OSQP (ADMM) on the MPC's QP in its formulation: set up once, warm-started each step.

Both the hard QP and the soft one (:class:`~perl_sumo.control.soft_qp.SoftQP`, explicit slacks)
are set up in the constructor: on the first soft step its set-up and factorisation would lie
inside that step. Each step updates q and the bounds; the hard QP starts from the last plan
shifted by one step and from OSQP's last multipliers, shifted the same way; the soft QP from the
shifted plan, its least slacks, and no multipliers. Tolerances and limits: ``mpc.eps_abs``,
``eps_rel``, ``max_iter``, ``check_termination``. Only a solution OSQP reports as solved is
returned.
"""

from __future__ import annotations

import numpy as np
import osqp

from perl_sumo.control.qp import INF, PlatoonQP
from perl_sumo.control.soft_qp import SoftQP
from perl_sumo.control.solver import Solution
from perl_sumo.control.step_qp import StepQP, formulation_vectors

SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
"""OSQP's status value of a converged solve."""


class OsqpSolver:
    """OSQP's hard and soft QPs of ``qp`` (:mod:`perl_sumo.control.solver`'s interface)."""

    own_active_set = False

    def __init__(self, qp: PlatoonQP):
        cfg = qp.cfg
        self.qp = qp
        self._nu = qp.n * qp.N
        settings = dict(
            verbose=False,
            eps_abs=cfg.eps_abs,
            eps_rel=cfg.eps_rel,
            max_iter=cfg.max_iter,
            polishing=False,
            warm_starting=True,
            check_termination=cfg.check_termination,
        )
        self._hard = osqp.OSQP()
        self._hard.setup(qp.P, np.zeros(qp.P.shape[0]), qp.A, *qp.initial_bounds(), **settings)
        self._soft_qp = soft = SoftQP(qp.P, qp.A, qp.soft_rows, qp.hard_rows, cfg.slack_weight)
        self._soft = osqp.OSQP()
        m = soft.A.shape[0]
        self._soft.setup(
            soft.P, np.zeros(soft.P.shape[0]), soft.A, np.full(m, -INF), np.full(m, INF), **settings
        )
        self._y: np.ndarray | None = None
        self._y0 = np.zeros(qp.A.shape[0])
        self._y0_soft = np.zeros(m)

    def reset(self) -> None:
        self._y = None

    def hard(self, step: StepQP) -> Solution:
        q, lo, hi = formulation_vectors(self.qp, step)
        self._hard.update(q=q, l=lo, u=hi)
        if step.plan is not None:
            self._hard.warm_start(x=self._warm_point(step), y=self._shifted_y())
        sol = self._solve(self._hard)
        if sol.du is not None:
            self._y = self._last_y
        return sol

    def soft(self, step: StepQP) -> Solution:
        soft = self._soft_qp
        q, lo, hi = formulation_vectors(self.qp, step, soft=True)
        q_s, lo_s, hi_s = soft.vectors(q, lo, hi)
        self._soft.update(q=q_s, l=lo_s, u=hi_s)
        if step.plan is not None:  # from the shifted plan, its slacks, no multipliers
            w0 = self._warm_point(step)
            x0 = np.concatenate([w0, soft.slacks(w0, lo, hi)])
            self._soft.warm_start(x=x0, y=self._y0_soft)
        return self._solve(self._soft)

    def _solve(self, prob: osqp.OSQP) -> Solution:
        res = prob.solve(raise_error=False)
        info = res.info
        t, it = info.update_time + info.solve_time, int(info.iter)
        if int(info.status_val) != SOLVED or not np.isfinite(res.x.sum()):
            return Solution(None, t, it)
        self._last_y = res.y
        return Solution(res.x[: self._nu], t, it)

    def _warm_point(self, step: StepQP) -> np.ndarray:
        assert step.plan is not None  # (warm starts only with a last plan)
        return self.qp.warm_point(step.x, step.u_prev, step.plan)

    def _shifted_y(self) -> np.ndarray:
        """OSQP's last multipliers of the hard QP moved one step (none: zeros)."""
        qp = self.qp
        y = self._y0.copy()
        if self._y is not None:  # none yet, or only shortcut steps so far
            src, ne, n = qp.shift_src, qp.n_eq, qp.n
            y[ne:] = np.where(src >= 0, self._y[ne:][src], 0.0)
            if ne:
                y[: ne - 4 * n] = self._y[4 * n : ne]
        return y
