"""The MPC's QP solver interface: an adapter set up once from the QP, a hard and a soft solve.

An adapter is made from the platoon's :class:`~perl_sumo.control.qp.PlatoonQP` (its Hessian,
its rows, ``mpc`` settings such as the slack weight and tolerances) and, each step, solves the
step's :class:`~perl_sumo.control.step_qp.StepQP`:

* :meth:`QPSolver.hard`: min 1/2 dU' 2H dU + q' dU subject to lo <= A_dU dU <= hi (condensed;
  an adapter may solve the same QP in another formulation, as OSQP does with the sparse one);
* :meth:`QPSolver.soft`: the same with the spacing, speed and cut-in rows relaxed by slacks
  s >= 0 at the exact penalty rho s + rho s^2 (rho = ``mpc.slack_weight``), and the
  acceleration rows hard down to the emergency deceleration (``lo_soft``); written out with
  explicit slacks by :class:`~perl_sumo.control.soft_qp.SoftQP`.

Both return a :class:`Solution`: the minimiser dU only if the solver converged to it, else None.
The adapters are registered by name in :mod:`perl_sumo.control.solvers`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from perl_sumo.control.step_qp import StepQP


@dataclass(slots=True)
class Solution:
    """One solve's answer (made on every solve: not frozen, whose assignments are slower)."""

    du: np.ndarray | None
    """The minimiser dU_{k..k+N-1} (I N,) [m/s], None if infeasible or not converged."""
    time_s: float
    """The solver's own reported time of the solve (data update included) [s]."""
    iterations: int
    """The solver's iterations [-]."""


class QPSolver(Protocol):
    """A QP solver adapter: made as ``cls(qp)`` from a
    :class:`~perl_sumo.control.qp.PlatoonQP`, then given each step's QP."""

    own_active_set: bool
    """Whether the solver warm-starts from its own last active set (DAQP): the MPC's shortcut
    then tries only the unconstrained minimiser, not the last active set moved a step."""

    def hard(self, step: StepQP) -> Solution:
        """The hard QP of ``step``."""
        ...

    def soft(self, step: StepQP) -> Solution:
        """The soft QP of ``step`` (module docstring)."""
        ...

    def reset(self) -> None:
        """Forget what the last run left (warm-start data) before a new run."""
        ...
