"""DAQP (a dual active-set solver for small dense QPs) on the MPC's condensed hard and soft QPs.

Both QPs are set up once (their Hessians and rows are constant); each step updates only the
linear term and the bounds, and DAQP starts from its last working set (its own warm start).
The soft QP has explicit slack variables s >= 0, one per spacing, speed and cut-in row, with
the exact penalty rho s + rho s^2 of ``mpc.slack_weight`` (the same formulation as
:mod:`perl_sumo.control.active_set` and OSQP's soft QP in :mod:`perl_sumo.control.mpc`; DAQP's
own soft-constraint weighting is not used): variables [s, dU], rows lo <= a dU + s and
a dU - s <= hi for soft rows, the acceleration rows hard down to the emergency deceleration.
"""

from __future__ import annotations

import daqp
import numpy as np

from perl_sumo.control.qp import INF, PlatoonQP

SOFT = 8
"""DAQP's ``sense`` of a soft constraint."""
OPTIMAL = (1, 2)
"""DAQP's exit flags of an optimal solution (2: optimal with soft constraints violated)."""


class DenseQP:
    """The condensed hard and soft QPs of ``qp`` in DAQP workspaces, both built here: building
    the soft one on its first use put its set-up (about 1 ms at I = 4, N = 20) inside that
    step's solve, the corridor's slowest step on a quiet machine."""

    def __init__(self, qp: PlatoonQP, rho: float):
        self.qp = qp
        self.rho = rho
        self.nu = qp.n * qp.N
        self._H = qp.pred.hessian2_dense()
        self._A = qp.A_dU.toarray()
        self._hard = daqp.Model()
        m = self._A.shape[0]
        flag, _ = self._hard.setup(
            self._H, np.zeros(self.nu), self._A, np.full(m, INF), -INF * np.ones(m)
        )
        if flag < 0:
            raise RuntimeError(f"DAQP set-up failed (exit flag {flag})")
        self.soft_idx = np.flatnonzero(qp.is_soft)
        self.hard_idx = np.flatnonzero(~qp.is_soft)
        self._soft = self._setup_soft()

    def hard(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray | None, float, int]:
        """The hard QP's minimiser (None if infeasible or failed), DAQP's time and iterations,
        for condensed ``q`` and bounds ``lo <= A dU <= hi`` (the rows' free part moved in)."""
        self._hard.update(f=q, bupper=hi, blower=lo)
        x, _, flag, info = self._hard.solve()
        return (x if flag in OPTIMAL else None), info["solve_time"], int(info["iterations"])

    def _setup_soft(self) -> daqp.Model:
        m = self._A.shape[0]
        sense = np.where(self.qp.is_soft, SOFT, 0).astype(np.int32)
        model = daqp.Model()
        flag, _ = model.setup(
            self._H, np.zeros(self.nu), self._A, np.full(m, INF), np.full(m, -INF), sense
        )
        if flag < 0:
            raise RuntimeError(f"DAQP set-up failed (exit flag {flag})")
        # DAQP's penalty of a violation s is w s + s^2 / (2 rho_soft): w = rho, rho_soft = 1/(2 rho)
        inv = np.full(m, 0.5 / self.rho)
        w = np.full(m, self.rho)
        model.soft_weights(rho_l=inv, rho_u=inv, w_l=w, w_u=w)
        return model

    def soft(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray | None, float, int]:
        """The soft QP's minimiser dU (None if DAQP failed), DAQP's time and iterations;
        ``lo`` already allows emergency braking (:meth:`PlatoonQP.soft_lo`)."""
        self._soft.update(f=q, bupper=hi, blower=lo)
        x, _, flag, info = self._soft.solve()
        return (x if flag in OPTIMAL else None), info["solve_time"], int(info["iterations"])
