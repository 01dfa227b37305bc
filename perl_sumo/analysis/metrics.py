"""Table 1's metrics and the safety counts, as pure functions of a step log.

CAE sums |error| over all followers and all logged times t_0..t_K; MAE is the *maximum* absolute
error over the same samples (NOTES, Table 1). Gap = (E - E_ref) / E x 100, E_ref being M+Q's.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from perl_sumo.scenario.settings import Limits

METRICS = ("CAE_p", "CAE_v", "MAE_p", "MAE_v")
OK_STATUSES = ("solved", "inaccurate")


def run_metrics(steps: pd.DataFrame, limits: Limits) -> dict[str, float]:
    """Metrics of one run from its step log (followers only: ``vehicle >= 1``)."""
    f = steps[steps["vehicle"] >= 1]
    ep = (f["p_m"] - f["p_ref_m"]).abs().to_numpy()
    ev = (f["v_mps"] - f["v_ref_mps"]).abs().to_numpy()
    spacing = f["spacing_m"].to_numpy()
    per_step = steps[steps["vehicle"] == 1]
    status = per_step["solver_status"]
    solved = status[status.fillna("") != ""]
    tol = 1e-9
    return {
        "CAE_p": float(ep.sum()),
        "CAE_v": float(ev.sum()),
        "MAE_p": float(ep.max()),
        "MAE_v": float(ev.max()),
        "min_spacing_m": float(spacing.min()),
        "spacing_violations": int(
            np.sum((spacing < limits.d_min_m - tol) | (spacing > limits.d_max_m + tol))
        ),
        "solver_failures": int((~solved.isin(OK_STATUSES)).sum()),
        "fallback_steps": int((solved == "fallback").sum()),
        "solve_time_median_s": float(per_step["solve_time_s"].median())
        if per_step["solve_time_s"].notna().any()
        else float("nan"),
    }


def gap(error: float, reference: float) -> float:
    """The paper's Gap [%]: (E - E_ref) / E x 100; NaN when E is 0."""
    return float("nan") if error == 0 else (error - reference) / error * 100.0
