"""Table 1's metrics (CAE, MAE, Gap) from a step log, and a run's headline metrics.

CAE sums |error| over all followers and all logged times t_0..t_K; MAE is the *maximum* absolute
error over the same samples (NOTES, Table 1). Gap = (E - E_ref) / E x 100, E_ref being M+Q's.
Every other metric (spacing, solver, safety) is defined once, in :mod:`perl_sumo.analysis.safety`.
"""

from __future__ import annotations

import pandas as pd

from perl_sumo.analysis import safety
from perl_sumo.scenario.settings import Limits

METRICS = ("CAE_p", "CAE_v", "MAE_p", "MAE_v")


def table1_metrics(steps: pd.DataFrame) -> dict[str, float]:
    """CAE_p [m], CAE_v [m/s], MAE_p [m], MAE_v [m/s] of one run (followers: ``vehicle >= 1``)."""
    f = steps[steps["vehicle"] >= 1]
    ep = (f["p_m"] - f["p_ref_m"]).abs().to_numpy()
    ev = (f["v_mps"] - f["v_ref_mps"]).abs().to_numpy()
    return {
        "CAE_p": float(ep.sum()),
        "CAE_v": float(ev.sum()),
        "MAE_p": float(ep.max()),
        "MAE_v": float(ev.max()),
    }


def run_metrics(steps: pd.DataFrame, limits: Limits) -> dict[str, float]:
    """A run's headline metrics: Table 1's, the minimum spacing, the spacing violations of
    ``limits`` and the solver counts (the latter from :mod:`perl_sumo.analysis.safety`)."""
    solver = safety.solver_stats(steps)
    return {
        **table1_metrics(steps),
        "min_spacing_m": safety.min_spacing_m(steps),
        "spacing_violations": safety.spacing_violations(steps, limits.d_min_m, limits.d_max_m),
        "solver_failures": solver["solver_failures"],
        "fallback_steps": solver["fallback_steps"],
        "solve_time_median_s": solver["solve_time_median_s"],
    }


def gap(error: float, reference: float) -> float:
    """The paper's Gap [%]: (E - E_ref) / E x 100; NaN when E is 0."""
    return float("nan") if error == 0 else (error - reference) / error * 100.0
