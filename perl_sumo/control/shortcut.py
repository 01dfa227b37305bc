"""The MPC's shortcut, a pre-step before the solver: the QP's exact minimiser without it.

* :class:`FreeFlow` (with a solver that warm-starts its own active set, DAQP): the
  unconstrained minimiser, if it meets every row (:meth:`StepQP.unconstrained_meets`; most
  steps in free flow).
* :class:`LastActiveSet` (with OSQP): the last step's active set, moved one step, solved as a
  linear (KKT) system and kept only if the KKT conditions prove it optimal
  (:mod:`perl_sumo.control.active_set`), for the hard and, after the hard QP failed, the soft
  QP. It learns each step's active set, also from the solver's solutions.
* :class:`NoShortcut` (``mpc.shortcut: false``): the solver on every step.

Which one suits which solver was measured by ``benchmarks/run.py``, section ``qp``: the
active-set shortcut is far faster than OSQP, but slower than DAQP's own warm-started active set,
most of all on steps with many active or violated rows.
"""

from __future__ import annotations

import numpy as np

from perl_sumo.control import active_set
from perl_sumo.control.active_set import EMPTY, ActiveSet
from perl_sumo.control.qp import ACTIVE_TOL, SOFT_TOL, PlatoonQP
from perl_sumo.control.step_qp import StepQP

Found = tuple[np.ndarray, ActiveSet]
"""An exact minimiser dU (I N,) and its active set."""


class NoShortcut:
    """No shortcut: every step goes to the solver."""

    def hard(self, step: StepQP) -> np.ndarray | None:
        """The hard QP's exact minimiser, or None: the solver must solve it."""
        return None

    def soft(self, step: StepQP) -> Found | None:
        """The soft QP's exact minimiser and its active set, or None."""
        return None

    def solved(self, step: StepQP, dU: np.ndarray, soft: bool) -> None:
        """The solver's minimiser ``dU`` of the hard (or ``soft``) QP of ``step``."""

    def reset(self) -> None:
        """Forget the last active set (a new run, or a step that fell back)."""


class FreeFlow(NoShortcut):
    """The unconstrained minimiser if it meets every row: then it is the QP's solution."""

    def __init__(self, qp: PlatoonQP):
        self.qp = qp

    def hard(self, step: StepQP) -> np.ndarray | None:
        return step.unconstrained_du if step.unconstrained_meets() else None


class LastActiveSet(NoShortcut):
    """The last step's active set moved a step, proved optimal by the KKT conditions."""

    def __init__(self, qp: PlatoonQP):
        self.qp = qp
        self.active = EMPTY
        """The active set of the last step's solution (the next step's guess)."""

    def hard(self, step: StepQP) -> np.ndarray | None:
        found = self._exact(step, soft=False)
        if found is None:
            return None
        dU, self.active = found
        return dU

    def soft(self, step: StepQP) -> Found | None:
        found = self._exact(step, soft=True)
        if found is not None:
            self.active = found[1]
        return found

    def solved(self, step: StepQP, dU: np.ndarray, soft: bool) -> None:
        self.active = step.active_from(dU, soft, SOFT_TOL if soft else ACTIVE_TOL)

    def reset(self) -> None:
        self.active = EMPTY

    def _exact(self, step: StepQP, soft: bool) -> Found | None:
        """The exact minimiser from the last active set moved a step (the soft QP keeps its
        violated rows), or None."""
        qp = self.qp
        guess = self.active.moved(qp.shift_dst, keep_violated=soft, extend=qp.extend)
        du_unc = step.unconstrained[0]
        lo, hi = step.bounds
        if not soft and guess.rows.size == 0:  # the common case, kept cheap
            if step.unconstrained_meets():
                return du_unc, guess
        pred, F = qp.pred, step.F

        def rows_of(dU: np.ndarray) -> np.ndarray:
            return qp.rows(pred.response(dU) + F)

        if not soft:
            return active_set.solve(guess, du_unc, rows_of, qp.A_rows, pred.K, lo, hi, qp.twin)
        return active_set.solve(
            guess,
            du_unc,
            rows_of,
            qp.A_rows,
            pred.K,
            qp.soft_lo(lo),
            hi,
            qp.twin,
            qp.is_soft,
            qp.cfg.slack_weight,
        )


def make_shortcut(qp: PlatoonQP, enabled: bool, own_active_set: bool) -> NoShortcut:
    """The shortcut for ``qp``: none unless ``enabled`` (``mpc.shortcut``); :class:`FreeFlow`
    for a solver with its ``own_active_set``, else :class:`LastActiveSet`."""
    if not enabled:
        return NoShortcut()
    return FreeFlow(qp) if own_active_set else LastActiveSet(qp)
