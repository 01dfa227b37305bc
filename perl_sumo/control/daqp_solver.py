"""DAQP (a dual active-set solver for small dense QPs) on the MPC's condensed hard and soft QPs.

DAQP is given each step's QP in z = dU - dU_unc, the command changes less the unconstrained
minimiser (:attr:`StepQP.margins <perl_sumo.control.step_qp.StepQP.margins>`): the same QP,
whose linear term is zero and whose bounds are the rows' margins over that minimiser, which the
MPC's shortcut computes anyway. Its Hessian and rows are constant, so both QPs are set up once in
the constructor without a linear term (DAQP then skips its per-update product of the rows with
the transformed linear term, most of an update's cost), and each step updates only the bounds;
DAQP starts from its last working set (its own warm start). The soft QP is DAQP's own soft
constraints on the spacing, speed and cut-in rows, weighted to the same exact penalty
rho s + rho s^2 (``mpc.slack_weight``) as the explicit slacks of
:class:`~perl_sumo.control.soft_qp.SoftQP` (a row's violation is the same in z as in dU); the
acceleration rows stay hard, their lower bounds down to the emergency deceleration.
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


def workspaces(qp: PlatoonQP, linear: bool = False) -> tuple[daqp.Model, daqp.Model]:
    """DAQP's workspaces of the condensed hard and soft QPs of ``qp`` (the soft one's rows
    weighted as the module docstring says), set up without a linear term unless ``linear``
    (then each update must give one: the QP in dU, as the benchmark hands DAQP the recorded
    condensed QP)."""
    rho = qp.cfg.slack_weight
    H, A = qp.pred.hessian2_dense(), qp.A_dU.toarray()
    m = A.shape[0]
    f = np.zeros(H.shape[0]) if linear else None  # None: DAQP keeps no transformed one
    hard = _setup(H, f, A, np.zeros(m, dtype=np.int32))
    soft = _setup(H, f, A, np.where(qp.is_soft, SOFT, 0).astype(np.int32))
    # DAQP's penalty of a violation s is w s + s^2 / (2 rho_soft): w = rho, rho_soft = 1/(2 rho)
    inv, w = np.full(m, 0.5 / rho), np.full(m, rho)
    soft.soft_weights(rho_l=inv, rho_u=inv, w_l=w, w_u=w)
    return hard, soft


def _setup(H: np.ndarray, f: np.ndarray | None, A: np.ndarray, sense: np.ndarray) -> daqp.Model:
    m = A.shape[0]
    model = daqp.Model()
    flag, _ = model.setup(H, f, A, np.full(m, INF), np.full(m, -INF), sense)
    if flag < 0:
        raise RuntimeError(f"DAQP set-up failed (exit flag {flag})")
    return model


class DaqpSolver:
    """DAQP's workspaces of the condensed hard and soft QPs of ``qp`` in z
    (:mod:`perl_sumo.control.solver`'s interface)."""

    own_active_set = True

    def __init__(self, qp: PlatoonQP):
        self.qp = qp
        self._hard, self._soft = workspaces(qp)

    def reset(self) -> None:
        """Nothing to forget: DAQP's working set is only its warm start."""

    def hard(self, step: StepQP) -> Solution:
        margins = step.margins
        return self._solve(self._hard, step, margins[0], margins[1])

    def soft(self, step: StepQP) -> Solution:
        return self._solve(self._soft, step, step.margins_soft_lo, step.margins[1])

    @staticmethod
    def _solve(model: daqp.Model, step: StepQP, lo: np.ndarray, hi: np.ndarray) -> Solution:
        model.update(bupper=hi, blower=lo)
        z, _, flag, info = model.solve()  # z: DAQP's own copy
        du = np.add(z, step.unconstrained_du, out=z) if flag in OPTIMAL else None
        return Solution(du, info["solve_time"], int(info["iterations"]))
