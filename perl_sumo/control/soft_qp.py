"""The soft QP written out with explicit slacks: its matrices once, its vectors each step.

Variables [w, s]: the QP's own variables w (dU in the condensed formulation) and one slack
s >= 0 per soft (spacing, speed, cut-in) row, with the exact penalty rho s + rho s^2
(rho = ``mpc.slack_weight``, :mod:`perl_sumo.control.solver`). Rows, in this order:

    lo_s <= A_s w + s,    A_s w - s <= hi_s,    lo_h <= A_h w <= hi_h,    s >= 0

where A_s are the soft rows, A_h the hard ones (the acceleration rows, their lower bounds down to
the emergency deceleration, and the sparse formulation's dynamics rows). OSQP solves it
(:mod:`perl_sumo.control.osqp_solver`), and so do the benchmark's other candidates.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from perl_sumo.control.qp_rows import INF


class SoftQP:
    """The soft QP of a QP with Hessian ``P`` (as the solver takes it: upper triangle for
    OSQP) and rows ``A`` over variables w, soft rows ``soft_rows`` and hard rows ``hard_rows``
    (indices into A's rows), penalty weight ``rho``."""

    def __init__(
        self,
        P: sp.spmatrix,
        A: sp.spmatrix,
        soft_rows: np.ndarray,
        hard_rows: np.ndarray,
        rho: float,
    ):
        A = sp.csr_matrix(A)
        self.soft_rows, self.hard_rows, self.rho = soft_rows, hard_rows, rho
        self.ns = ns = soft_rows.size
        """Slack variables: one per soft row."""
        self.nw = nw = A.shape[1]
        """The QP's own variables w."""
        self.A_soft = A[soft_rows]
        """The soft rows of A (csr)."""
        I_s = sp.identity(ns, format="csr")
        self.A = sp.vstack(
            [
                sp.hstack([self.A_soft, I_s]),  # A w + s >= lo
                sp.hstack([self.A_soft, -I_s]),  # A w - s <= hi
                sp.hstack([A[hard_rows], sp.csr_matrix((hard_rows.size, ns))]),
                sp.hstack([sp.csr_matrix((ns, nw)), I_s]),  # s >= 0
            ],
            format="csc",
        )
        """The stacked rows (4 blocks, module docstring), csc."""
        self.P = sp.block_diag([P, 2.0 * rho * sp.identity(ns)], format="csc")
        """The Hessian of [w, s], csc."""
        self._inf = np.full(ns, INF)
        self._zeros = np.zeros(ns)
        self._rho = np.full(ns, rho)

    def vectors(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of the stacked QP from the QP's linear term ``q`` and its rows' soft-QP
        bounds ``lo`` (emergency braking allowed), ``hi``; absent bounds as ``INF``."""
        s, h, inf = self.soft_rows, self.hard_rows, self._inf
        lower = np.concatenate([lo[s], -inf, lo[h], self._zeros])
        upper = np.concatenate([inf, hi[s], hi[h], inf])
        return np.concatenate([q, self._rho]), lower, upper

    def slacks(self, w: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """The least slacks s >= 0 that make a point ``w`` feasible (a warm start)."""
        r = self.A_soft @ w
        s = self.soft_rows
        return np.maximum(0.0, np.maximum(lo[s] - r, r - hi[s]))
