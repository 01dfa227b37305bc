"""How fast a controller adapts to an error that changes: pure functions of a step log.

The spacing error of follower i is its spacing minus its reference spacing
(``p_ref_{i-1} - p_ref_i``). Its *moving RMS* at time t is the root mean square over all
followers and the trailing window of ``window_s`` (the samples in (t - window_s, t]). After a
change at ``change_s`` the controller has *re-converged* once the moving RMS is back within
``(1 + rel_tolerance) x pre + abs_tolerance_m`` of its pre-change level ``pre`` (the moving RMS
at the last sample before the change) and stays there to the end of the log.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from perl_sumo.analysis.safety import spacing_error_m

_EPS_S = 1e-9


def spacing_error(steps: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Times (T,) [s] and spacing errors (T, I) [m] of the followers, from a step log (the
    definition of :func:`perl_sumo.analysis.safety.spacing_error_m`)."""
    e = spacing_error_m(steps)
    return e.index.to_numpy(float), e.to_numpy(float)


def change_times_s(error: Mapping[str, Any]) -> list[float]:
    """When an error (a run record's resolved ``config.error``, or ``dataclasses.asdict`` of an
    :class:`~perl_sumo.scenario.schema.ErrorModel`) changes [s], ascending: each schedule
    segment's start and, if any drift rate is not 0, the drift's start. Empty: a fixed error."""
    times = [float(row[0]) for row in error.get("schedule") or ()]
    if any(error.get("drift_per_s") or ()):
        times.append(float(error.get("drift_start_s", 0.0)))
    return sorted(set(times))


def moving_rms(error: np.ndarray, window_steps: int) -> np.ndarray:
    """RMS over the columns and the trailing ``window_steps`` rows of ``error`` (T, I), shape
    (T,); the first rows use the samples there are."""
    sq = np.concatenate([[0.0], np.cumsum(np.mean(error * error, axis=1))])
    idx = np.arange(1, len(error) + 1)
    start = np.maximum(idx - window_steps, 0)
    return np.sqrt((sq[idx] - sq[start]) / (idx - start))


def reconvergence_time_s(
    steps: pd.DataFrame,
    change_s: float,
    window_s: float = 2.0,
    rel_tolerance: float = 0.2,
    abs_tolerance_m: float = 0.05,
) -> float:
    """Time [s] from ``change_s`` until the spacing error's moving RMS is back within the
    tolerance of its pre-change level for good: 0 if it never left, ``inf`` if it has not come
    back by the end of the log. Needs at least one sample before the change."""
    t, err = spacing_error(steps)
    dt = float(t[1] - t[0])
    rms = moving_rms(err, max(round(window_s / dt), 1))
    before = np.flatnonzero(t < change_s - _EPS_S)
    if before.size == 0:
        raise ValueError(f"no sample before the change at {change_s} s")
    band = (1.0 + rel_tolerance) * rms[before[-1]] + abs_tolerance_m
    after = t >= change_s - _EPS_S
    out = np.flatnonzero(after & (rms > band))
    if out.size == 0:
        return 0.0
    if out[-1] == len(t) - 1:
        return float("inf")
    return float(t[out[-1] + 1] - change_s)


def cae_after(steps: pd.DataFrame, change_s: float) -> dict[str, float]:
    """CAE of position and speed [m, m/s] over the followers and the samples at t >= change_s."""
    f = steps[(steps["vehicle"] >= 1) & (steps["time_s"] >= change_s - _EPS_S)]
    return {
        "CAE_p_after": float((f["p_m"] - f["p_ref_m"]).abs().sum()),
        "CAE_v_after": float((f["v_mps"] - f["v_ref_mps"]).abs().sum()),
    }
