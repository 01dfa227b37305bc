"""One step's QP: the MPC's data at step k and what the shortcut and the solvers read of it.

A :class:`StepQP` is made once per control step from the measured state, U_{k-1}, the
references and the leader's (and intruders') predicted positions, copied into one array. One
product maps them to the unconstrained minimiser and its predicted states
(:meth:`Homogeneous.step_products`), whose rows are read from it in one take
(:meth:`QPRows.step_rows`). The rest (the rows' bounds, their margins over those rows: the row
test's data and DAQP's; the free response F and the condensed QP's q, another product of the
same inputs; the condensed bounds, the soft QP's) is computed the first time it is asked for,
and kept. Its arrays are its own, so a recorded step stays as it was.
"""

from __future__ import annotations

import math

import numpy as np

from perl_sumo.control.active_set import ActiveSet
from perl_sumo.control.qp import ACTIVE_TOL, PlatoonQP


class StepQP:
    """The QP of ``qp`` at one step: measured state ``x`` (3I,), U_{k-1} ``u_prev`` (I,),
    references ``ref`` (N, 3I) of X_{k+1..k+N}, the leader's predicted positions ``leader_p``
    (N,) at t_{k+1..k+N}, ``ahead_p`` (N, I) the predicted front positions of vehicles that
    cut in ahead of a follower (NaN where none; None: no traffic), and ``plan`` the last step's
    plan dU (I N,) for warm starts (None: none)."""

    __slots__ = (
        "Y",
        "_bounds",
        "_cond",
        "_free",
        "_lo_soft",
        "_margins",
        "_margins_soft_lo",
        "ahead_p",
        "cut_in",
        "data",
        "finite",
        "plan",
        "qp",
    )

    def __init__(
        self,
        qp: PlatoonQP,
        x: np.ndarray,
        u_prev: np.ndarray,
        ref: np.ndarray,
        leader_p: np.ndarray,
        ahead_p: np.ndarray | None = None,
        plan: np.ndarray | None = None,
    ):
        self.data = data = np.concatenate((x, u_prev, ref, leader_p, qp.refs_tail), axis=None)
        """The inputs in one copy, [X_k, U_{k-1}, R, leader_p], then 0 and INF
        (:meth:`QPRows.bounds_for`'s references extended)."""
        self.finite = math.isfinite(np.dot(data[:-2], qp.ones_of_inputs))  # a cheap sum
        """Whether every entry of the four inputs is finite (a NaN or inf makes their sum so)."""
        self.qp = qp
        self.ahead_p = ahead_p
        self.plan = plan
        self.cut_in = qp.cut_in(ahead_p)
        """The followers a vehicle cut in ahead of (its bounds move), or None."""
        self._bounds: np.ndarray | None = None
        self._cond: np.ndarray | None = None
        self._lo_soft: np.ndarray | None = None
        self._margins: np.ndarray | None = None
        self._margins_soft_lo: np.ndarray | None = None
        self._free: np.ndarray | None = None
        if self.finite:
            self.Y = qp.pred.step_products(data[: qp.step_inputs].reshape(-1, qp.n))
            """The step's products (:meth:`Homogeneous.step_products`): the unconstrained
            minimiser's states and dU, rows (4N + 1, I)."""

    @property
    def x(self) -> np.ndarray:
        """X_k (3I,): positions, speeds, accelerations."""
        return self.data[: 3 * self.qp.n]

    @property
    def u_prev(self) -> np.ndarray:
        """U_{k-1} (I,)."""
        n = self.qp.n
        return self.data[3 * n : 4 * n]

    @property
    def ref(self) -> np.ndarray:
        """The references of X_{k+1..k+N} as (N, 3, I)."""
        n, N = self.qp.n, self.qp.N
        return self.data[4 * n : 4 * n + 3 * n * N].reshape(N, 3, n)

    @property
    def leader_p(self) -> np.ndarray:
        """The leader's predicted positions at t_{k+1..k+N} (N,)."""
        return self.data[self.qp.step_inputs : -2]

    def _free_products(self) -> np.ndarray:
        """The free response F and q, rows (4N + 1, I) (:meth:`Homogeneous.free_products`):
        what only the condensed vectors and the active-set shortcut read."""
        if self._free is None:
            qp = self.qp
            self._free = qp.pred.free_products(self.data[: qp.step_inputs].reshape(-1, qp.n))
        return self._free

    @property
    def F(self) -> np.ndarray:
        """The free response Phi X_k + lam U_{k-1} as (N, 3, I)."""
        n, N = self.qp.n, self.qp.N
        return self._free_products()[: 3 * N].reshape(N, 3, n)

    @property
    def q(self) -> np.ndarray:
        """The condensed QP's linear term q (I N,) of 1/2 dU' 2H dU + q' dU."""
        N = self.qp.N
        return self._free_products()[3 * N : 4 * N].reshape(-1)

    def inputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """The step's inputs as :meth:`PlatoonMPC.step` takes them: x, ref (N, 3I), leader_p,
        ahead_p (U_{k-1} is :attr:`u_prev`)."""
        return self.x, self.ref.reshape(self.qp.N, -1), self.leader_p, self.ahead_p

    def vectors(self, soft: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of the hard (or ``soft``) QP in its QP's formulation
        (:func:`formulation_vectors`)."""
        return formulation_vectors(self.qp, self, soft)

    def leaves_hard(self, dU: np.ndarray) -> bool:
        """Whether a solver's soft solution ``dU`` leaves the hard QP
        (:meth:`QPRows.leaves_hard`, on the condensed rows of dU less the unconstrained
        minimiser, against the :attr:`margins`)."""
        return self.soft_outcome(dU)[0]

    def soft_outcome(self, dU: np.ndarray) -> tuple[bool, bool]:
        """Whether a solver's soft solution ``dU`` leaves the hard QP, and whether it needs the
        soft QP's own relief (:meth:`QPRows.leaves_hard`, :meth:`QPRows.at_soft_limit`), from
        one product of the condensed rows: A_dU (dU - dU_unc) against the :attr:`margins` (the
        same rows as A_dU dU against the condensed bounds, each moved by A_dU dU_unc)."""
        r = self.qp.condensed_rows(dU - self.unconstrained_du)
        return self.qp.soft_outcome(r, self.margins_soft_lo, self.margins[1])

    def active_from(self, dU: np.ndarray, soft: bool, tol: float = ACTIVE_TOL) -> ActiveSet:
        """The active set of a solver's solution ``dU`` (:meth:`PlatoonQP.active_from`)."""
        return self.qp.active_from(dU, self.F, self.bounds, soft, tol)

    @property
    def unconstrained(self) -> tuple[np.ndarray, np.ndarray]:
        """The unconstrained minimiser dU (I N,) and its predicted states F + Gamma dU
        (N, 3, I)."""
        n, N = self.qp.n, self.qp.N
        return self.Y[3 * N : 4 * N].reshape(-1), self.Y[: 3 * N].reshape(N, 3, n)

    @property
    def unconstrained_du(self) -> np.ndarray:
        """The unconstrained minimiser dU_unc (I N,) (:attr:`unconstrained`'s first)."""
        N = self.qp.N
        return self.Y[3 * N : 4 * N].reshape(-1)

    @property
    def bounds(self) -> np.ndarray:
        """The rows' bounds (2, m): lower, upper (:meth:`PlatoonQP.bounds_at`)."""
        if self._bounds is None:
            refs = self.data[4 * self.qp.n :]
            self._bounds = self.qp.bounds_for(refs, self.ahead_p, self.cut_in)
        return self._bounds

    @property
    def margins(self) -> np.ndarray:
        """The rows' bounds less the rows of the unconstrained minimiser's states (2, m):
        lo - r, hi - r. The row test's data (:meth:`QPRows.meets`), and the bounds of the QP
        in z = dU - dU_unc, lo - r <= A_dU z <= hi - r, whose linear term is zero (the same QP:
        1/2 dU' 2H dU + q' dU is 1/2 z' 2H z plus a constant, as 2H dU_unc = -q): DAQP's
        data (:mod:`perl_sumo.control.daqp_solver`)."""
        if self._margins is None:
            self._margins = self.bounds - self.qp.step_rows(self.Y)  # [lo - r; hi - r]
        return self._margins

    @property
    def margins_soft_lo(self) -> np.ndarray:
        """The soft QP's lower bounds in z (m,): :attr:`margins`' lower ones with braking
        allowed down to the emergency deceleration (:meth:`QPRows.soft_lo`)."""
        if self._margins_soft_lo is None:
            self._margins_soft_lo = self.qp.soft_lo(self.margins[0])
        return self._margins_soft_lo

    def unconstrained_meets(self) -> bool:
        """Whether the unconstrained minimiser meets every row (:meth:`QPRows.meets` on the
        :attr:`margins`): then it is the QP's solution."""
        return self.qp.meets(self.margins)

    def _condensed(self) -> np.ndarray:
        if self._cond is None:
            free = self.qp.step_rows(self._free_products())
            self._cond = self.bounds - free  # the rows' free part moved into the bounds
        return self._cond

    @property
    def lo(self) -> np.ndarray:
        """Lower bounds of the condensed hard QP's rows A_dU dU (m,)."""
        return self._condensed()[0]

    @property
    def hi(self) -> np.ndarray:
        """Upper bounds of the condensed rows (m,), hard and soft QP."""
        return self._condensed()[1]

    @property
    def lo_soft(self) -> np.ndarray:
        """Lower bounds of the condensed soft QP's rows (m,): emergency braking allowed."""
        if self._lo_soft is None:
            self._lo_soft = self.qp.soft_lo(self.lo)  # (the rows' free part is in lo)
        return self._lo_soft


def formulation_vectors(
    qp: PlatoonQP, step: StepQP, soft: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, l, u of ``step``'s hard (or ``soft``) QP in ``qp``'s formulation (OSQP's data): the
    condensed vectors, or the sparse QP's (the soft one's acceleration rows down to the
    emergency deceleration)."""
    if qp.n_eq == 0:
        return step.q, step.lo_soft if soft else step.lo, step.hi
    bounds = step.bounds
    if soft:
        bounds = np.stack([qp.soft_lo(bounds[0]), bounds[1]])
    return qp.sparse_vectors(step.x, step.u_prev, step.ref, bounds)
