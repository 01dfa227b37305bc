"""The run loop's part timings, from the clock stamps it takes in every control step.

The loop keeps one tuple of eight ``time.perf_counter`` stamps per step (start, after the
references, after the MPC, after the residual's command, after the downlink and the injected
error, after the step log's writes of the commands, after ``plant.step``, after the residual's
learning) and nothing else; the sums and the per-step figures are worked out here, once, after
the run.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Stamps = tuple[float, float, float, float, float, float, float, float]
"""One control step's clock stamps [s] (module doc)."""
PARTS = ("reference", "mpc", "residual", "actuation", "log", "plant")
"""The parts of a control step, in :attr:`perl_sumo.experiments.runner.RunResult.timing`."""


def loop_timing(
    stamps: Sequence[Stamps], end_s: float, dt_s: float
) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """The parts summed over the steps (plus ``steps``, ``worst_step_s`` and
    ``worst_step_time_s``) and the same parts per step [s], with ``other``: the rest of each
    step's iteration until the next one starts (``end_s`` after the last), i.e. the logging of
    the new state and the loop's bookkeeping."""
    t = np.array(stamps, dtype=float).reshape(-1, 8)
    t0, t1, t2, t3, t4, t5, t6, t7 = t.T
    per_step = {
        "reference": t1 - t0,
        "mpc": t2 - t1,
        "residual": (t3 - t2) + (t7 - t6),
        "actuation": t4 - t3,
        "log": t5 - t4,
        "plant": t6 - t5,
    }
    iteration = np.append(t0[1:], end_s) - t0
    per_step["other"] = iteration - sum(per_step[p] for p in PARTS)
    sums = {p: float(per_step[p].sum()) for p in PARTS}
    sums["steps"] = float(t.shape[0])
    control = t7 - t0 - (t6 - t5)  # the control step: all but plant.step
    worst = int(np.argmax(control)) if control.size and control.max() > 0.0 else -1
    sums["worst_step_s"] = float(control[worst]) if worst >= 0 else 0.0
    sums["worst_step_time_s"] = max(worst, 0) * dt_s
    return sums, per_step
