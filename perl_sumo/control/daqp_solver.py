"""DAQP (a dual active-set solver for small dense QPs) on the MPC's condensed hard and soft QPs.

Both QPs are set up once in the constructor (their Hessians and rows are constant; building the
soft one on its first use would put its set-up inside that step's solve); each step updates
only the linear term and the bounds, and DAQP starts from its last working set (its own warm
start). The soft QP is DAQP's own soft constraints on the spacing, speed and cut-in rows,
weighted to the same exact penalty rho s + rho s^2 (``mpc.slack_weight``) as the explicit
slacks of :class:`~perl_sumo.control.soft_qp.SoftQP`; the acceleration rows stay hard, their
lower bounds down to the emergency deceleration.
"""

from __future__ import annotations

import daqp
import numpy as np

from perl_sumo.control.qp import INF, PlatoonQP
from perl_sumo.control.solver import Solution
from perl_sumo.control.step_qp import StepQP

SOFT = 8
"""DAQP's ``sense`` of a soft constraint."""
OPTIMAL = (1, 2)
"""DAQP's exit flags of an optimal solution (2: optimal with soft constraints violated)."""


class DaqpSolver:
    """DAQP's workspaces of the condensed hard and soft QPs of ``qp``
    (:mod:`perl_sumo.control.solver`'s interface)."""

    own_active_set = True

    def __init__(self, qp: PlatoonQP):
        self.qp = qp
        self.rho = rho = qp.cfg.slack_weight
        H, A = qp.pred.hessian2_dense(), qp.A_dU.toarray()
        nu, m = H.shape[0], A.shape[0]
        self._hard = self._setup(H, A, np.zeros(m, dtype=np.int32))
        self._soft = self._setup(H, A, np.where(qp.is_soft, SOFT, 0).astype(np.int32))
        # DAQP's penalty of a violation s is w s + s^2 / (2 rho_soft): w = rho, rho_soft = 1/(2 rho)
        inv, w = np.full(m, 0.5 / rho), np.full(m, rho)
        self._soft.soft_weights(rho_l=inv, rho_u=inv, w_l=w, w_u=w)
        self.nu = nu

    @staticmethod
    def _setup(H: np.ndarray, A: np.ndarray, sense: np.ndarray) -> daqp.Model:
        m = A.shape[0]
        model = daqp.Model()
        flag, _ = model.setup(H, np.zeros(H.shape[0]), A, np.full(m, INF), np.full(m, -INF), sense)
        if flag < 0:
            raise RuntimeError(f"DAQP set-up failed (exit flag {flag})")
        return model

    def reset(self) -> None:
        """Nothing to forget: DAQP's working set is only its warm start."""

    def hard(self, step: StepQP) -> Solution:
        return self._solve(self._hard, step.q, step.lo, step.hi)

    def soft(self, step: StepQP) -> Solution:
        return self._solve(self._soft, step.q, step.lo_soft, step.hi)

    @staticmethod
    def _solve(model: daqp.Model, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Solution:
        model.update(f=q, bupper=hi, blower=lo)
        x, _, flag, info = model.solve()
        return Solution(x if flag in OPTIMAL else None, info["solve_time"], int(info["iterations"]))
