"""Every metric but Table 1's (spacing, safety, comfort, string stability, solver), from a step log.

Each metric is defined here once (Table 1's CAE and MAE in :mod:`perl_sumo.analysis.metrics`);
the run executor and ``perl-sumo report`` both use these definitions.

Every function is a pure function of a step log (the schema of :mod:`perl_sumo.experiments.runner`:
one row per vehicle, 0 = leader and 1..I followers, and logged time t_0..t_K) and scalar parameters.
Notation: for follower i at logged time t_k, p_i, v_i, a_i are its position [m], speed [m/s] and
acceleration [m/s^2]; s_i = ``spacing_m`` = p_{i-1} - p_i is the front-to-front distance to its
platoon predecessor i-1 (the leader for i = 1) [m]; L is the vehicle length [m], so the
bumper-to-bumper gap is g_i = s_i - L. Samples with a NaN in a quantity a metric needs are
skipped. Only the platoon predecessor is in the log: a vehicle that cuts in is not seen here.
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd

OK_STATUSES = ("solved", "inaccurate", "soft")
"""Solver statuses that are not failures."""
SPACING_TOL_M = 1e-9
"""A spacing this close to a bound [m] is not a violation (rounding)."""
#: Speeds at or below this are "standing" and have no time gap [m/s].
MIN_SPEED_MPS = 0.1


def _wide(steps: pd.DataFrame, column: str) -> pd.DataFrame:
    """``column`` as a (time x vehicle) table, times ascending, vehicles 0..I."""
    return (
        steps.pivot(index="time_s", columns="vehicle", values=column)
        .sort_index()
        .sort_index(axis=1)
    )


def _followers(wide: pd.DataFrame) -> pd.DataFrame:
    return wide.loc[:, [c for c in wide.columns if c >= 1]]


def _nanmin(values: np.ndarray, empty: float) -> float:
    values = values[np.isfinite(values)]
    return float(values.min()) if values.size else empty


def min_spacing_m(steps: pd.DataFrame) -> float:
    """min over followers i and times k of s_i(t_k) [m] (front to front); NaN if none logged."""
    return _nanmin(steps.loc[steps["vehicle"] >= 1, "spacing_m"].to_numpy(float), np.nan)


def spacing_violations(steps: pd.DataFrame, d_min_m: float, d_max_m: float) -> int:
    """Number of (follower, logged time) samples with s_i outside [d_min_m, d_max_m] [m]
    (beyond a rounding tolerance of 1e-9 m); NaN samples are not violations."""
    spacing = steps.loc[steps["vehicle"] >= 1, "spacing_m"].to_numpy(float)
    outside = (spacing < d_min_m - SPACING_TOL_M) | (spacing > d_max_m + SPACING_TOL_M)
    return int(np.sum(outside))


def min_time_gap_s(steps: pd.DataFrame, vehicle_length_m: float = 5.0) -> float:
    """Minimum time gap [s]: min over followers i and times k of (s_i - L) / v_i.

    Only samples with v_i > 0.1 m/s count (a standing vehicle has no time gap); ``inf`` if there
    is no such sample. Negative when vehicles overlap (g_i < 0).
    """
    f = steps[steps["vehicle"] >= 1]
    v = f["v_mps"].to_numpy(float)
    gap = f["spacing_m"].to_numpy(float) - vehicle_length_m
    moving = v > MIN_SPEED_MPS
    return _nanmin(gap[moving] / v[moving], np.inf)


def ttc_s(steps: pd.DataFrame, vehicle_length_m: float = 5.0) -> pd.DataFrame:
    """Time to collision per (time, follower) [s]: max(s_i - L, 0) / (v_i - v_{i-1}).

    Defined only while closing in (closing speed v_i - v_{i-1} > 0, v_{i-1} the predecessor's
    speed); NaN elsewhere. 0 once the vehicles touch or overlap.
    """
    v = _wide(steps, "v_mps")
    spacing = _followers(_wide(steps, "spacing_m"))
    closing = _followers(v) - v.shift(1, axis=1).loc[:, spacing.columns]
    gap = (spacing - vehicle_length_m).clip(lower=0.0)
    return (gap / closing).where(closing > 0)


def min_ttc_s(steps: pd.DataFrame, vehicle_length_m: float = 5.0) -> float:
    """Minimum time to collision [s] over followers and times (see :func:`ttc_s`).

    TTC_i(t_k) = (s_i - L) / (v_i - v_{i-1}) while v_i - v_{i-1} > 0; ``inf`` if no follower is
    ever closing in on its predecessor.
    """
    return _nanmin(ttc_s(steps, vehicle_length_m).to_numpy(float).ravel(), np.inf)


def collisions_from_log(steps: pd.DataFrame, vehicle_length_m: float = 5.0) -> int:
    """Number of collisions: (follower, contiguous episode of logged times with s_i - L <= 0).

    A follower whose gap g_i = s_i - L stays <= 0 over consecutive logged times counts once; if
    it opens (> 0) and closes again, twice. A NaN sample ends an episode.
    """
    spacing = _followers(_wide(steps, "spacing_m")).to_numpy(float)
    touching = spacing - vehicle_length_m <= 0.0  # NaN compares False
    starts = touching & ~np.vstack([np.zeros((1, touching.shape[1]), bool), touching[:-1]])
    return int(starts.sum())


def spacing_error_m(steps: pd.DataFrame) -> pd.DataFrame:
    """Spacing error per (time, follower) [m]: e_i = s_i - (p*_{i-1} - p*_i).

    p* is ``p_ref_m``: the reference spacing is the reference of the predecessor minus the
    follower's own reference (the leader's reference is its own logged position).
    """
    p_ref = _wide(steps, "p_ref_m")
    spacing = _followers(_wide(steps, "spacing_m"))
    ref_spacing = p_ref.shift(1, axis=1).loc[:, spacing.columns] - _followers(p_ref)
    return spacing - ref_spacing


def max_spacing_errors_m(steps: pd.DataFrame) -> pd.Series:
    """M_i = max over times of |e_i| per follower i [m] (index: follower 1..I)."""
    return spacing_error_m(steps).abs().max(axis=0, skipna=True)


GAIN_FLOOR_FRACTION = 0.01
"""Floor on a string-stability gain's denominator, as a fraction of the reference spacing [-]:
a follower whose spacing error stays below 1% of its reference spacing (0.2 m at 20 m) counts
as that much, so a nearly perfect follower does not make its successor's gain blow up."""


def reference_spacing_m(steps: pd.DataFrame) -> float:
    """Median over followers and times of the reference spacing p*_{i-1} - p*_i [m]."""
    p_ref = _wide(steps, "p_ref_m")
    ref = (p_ref.shift(1, axis=1) - p_ref).loc[:, [c for c in p_ref.columns if c >= 1]]
    values = ref.to_numpy(float).ravel()
    values = values[np.isfinite(values)]
    return float(np.median(np.abs(values))) if values.size else np.nan


def _gain(num: np.ndarray, den: np.ndarray, floor_m: float) -> tuple[float, float]:
    """(l2, l-infinity) gain of signal ``num`` over ``den`` on their common finite samples."""
    both = np.isfinite(num) & np.isfinite(den)
    if not both.any():
        return np.nan, np.nan
    num, den = num[both], den[both]
    rms_num, rms_den = np.sqrt(np.mean(num * num)), np.sqrt(np.mean(den * den))
    l2 = rms_num / max(rms_den, floor_m)
    linf = np.abs(num).max() / max(np.abs(den).max(), floor_m)
    return float(l2), float(linf)


def string_gains(steps: pd.DataFrame, floor_fraction: float = GAIN_FLOOR_FRACTION) -> pd.DataFrame:
    """String-stability gains of the spacing error e_i (:func:`spacing_error_m`), per pair.

    One row per pair of followers (``from``, ``to``): each i -> i+1 for i = 1..I-1, then head to
    tail 1 -> I (I >= 3); columns ``l2`` and ``linf`` (dimensionless):

        l2   = ||e_to||_2 / max(||e_from||_2, floor_m sqrt(T)),
        linf = max_t |e_to| / max(max_t |e_from|, floor_m),

    with ||e||_2 = sqrt(sum_k e(t_k)^2 dt) over the T seconds of samples where both errors are
    logged (so l2 is also the ratio of the RMS errors), and floor_m = ``floor_fraction`` x the
    reference spacing (:data:`GAIN_FLOOR_FRACTION`, :func:`reference_spacing_m`). A gain above 1
    means the error grows from ``from`` to ``to`` (string instability in that norm). Empty with
    fewer than two followers.
    """
    e = spacing_error_m(steps)
    floor_m = floor_fraction * reference_spacing_m(steps)
    ids = [int(c) for c in e.columns]
    pairs = list(itertools.pairwise(ids))
    if len(ids) >= 3:
        pairs.append((ids[0], ids[-1]))
    rows = [(i, j, *_gain(e[j].to_numpy(float), e[i].to_numpy(float), floor_m)) for i, j in pairs]
    return pd.DataFrame(rows, columns=["from", "to", "l2", "linf"])


def string_stability(steps: pd.DataFrame) -> dict[str, float]:
    """The run's string-stability gains (see :func:`string_gains`), dimensionless:
    ``string_gain_l2`` and ``string_gain_linf``, the largest over the pairs i -> i+1, and
    ``string_gain_l2_head_tail`` and ``string_gain_linf_head_tail``, follower 1 -> follower I
    (with two followers the same pair). NaN with fewer than two followers."""
    g = string_gains(steps)
    out = dict.fromkeys(
        (
            "string_gain_l2",
            "string_gain_linf",
            "string_gain_l2_head_tail",
            "string_gain_linf_head_tail",
        ),
        np.nan,
    )
    if g.empty:
        return out
    adjacent = g[g["to"] == g["from"] + 1]
    head_tail = g[(g["from"] == g["from"].min()) & (g["to"] == g["to"].max())].iloc[0]
    for norm in ("l2", "linf"):
        out[f"string_gain_{norm}"] = float(adjacent[norm].max())
        out[f"string_gain_{norm}_head_tail"] = float(head_tail[norm])
    return out


def rms_jerk_mps3(steps: pd.DataFrame, dt: float) -> float:
    """RMS jerk [m/s^3]: sqrt(mean over followers i and k = 0..K-1 of j_i(t_k)^2).

    j_i(t_k) = (a_i(t_{k+1}) - a_i(t_k)) / dt, the forward difference of ``a_mps2``; all
    followers' samples are pooled. NaN if fewer than two logged times.
    """
    a = _followers(_wide(steps, "a_mps2")).to_numpy(float)
    jerk = np.diff(a, axis=0).ravel() / dt
    jerk = jerk[np.isfinite(jerk)]
    return float(np.sqrt(np.mean(jerk**2))) if jerk.size else np.nan


def control_effort(steps: pd.DataFrame, dt: float) -> float:
    """Control effort [m^2/s^3]: sum over followers i and steps k = 0..K-1 of a_i(t_k)^2 dt.

    The left Riemann sum of the integral of a^2 over the run, summed over the followers; the
    last logged time t_K starts no step and is left out.
    """
    a = _followers(_wide(steps, "a_mps2")).to_numpy(float)[:-1]
    return float(np.nansum(a**2) * dt)


def solver_stats(steps: pd.DataFrame) -> dict[str, float]:
    """Solver failures and solve-time statistics, one sample per step (not per vehicle).

    A step where no problem was solved (empty or missing status, e.g. at t_K or for a baseline
    without an MPC) is not a sample. ``solver_failures`` counts steps without a solver's plan
    (status not ``solved``, ``inaccurate`` or ``soft``), ``fallback_steps`` those whose status
    is ``fallback`` (the previous plan shifted), ``soft_steps`` those whose hard QP was
    infeasible (spacing, speed or cut-in rows could not all hold: the soft QP's optimum, which
    relaxes them, was applied); ``solve_time_median_s``, ``solve_time_p95_s`` (linear
    interpolation) and ``solve_time_max_s`` are over the steps' logged solve times [s] (NaN if
    none).
    """
    per_step = steps.sort_values(["time_s", "vehicle"]).drop_duplicates("time_s")
    status = per_step["solver_status"].fillna("").astype(str)
    solved = status[status != ""]
    failures = int((~solved.isin(OK_STATUSES)).sum())
    times = per_step["solve_time_s"].to_numpy(float)
    times = times[np.isfinite(times)]
    if times.size:
        median, p95, top = (
            float(np.median(times)),
            float(np.percentile(times, 95)),
            float(times.max()),
        )
    else:
        median = p95 = top = np.nan
    return {
        "solver_failures": failures,
        "fallback_steps": int((solved == "fallback").sum()),
        "soft_steps": int((solved == "soft").sum()),
        "solve_time_median_s": median,
        "solve_time_p95_s": p95,
        "solve_time_max_s": top,
    }


def log_dt_s(steps: pd.DataFrame) -> float:
    """The log's step [s]: the median difference of its distinct logged times (NaN if one)."""
    t = np.unique(steps["time_s"].to_numpy(float))
    return float(np.median(np.diff(t))) if t.size > 1 else np.nan


NEAR_MISS_GAP_M = 2.0
"""Default near-miss gap threshold: a bumper-to-bumper gap below this [m]."""
NEAR_MISS_TTC_S = 1.5
"""Default near-miss time-to-collision threshold: a TTC below this [s] (the 1.5 s of
surrogate safety studies, e.g. FHWA's SSAM)."""


def near_misses(
    steps: pd.DataFrame,
    vehicle_length_m: float = 5.0,
    gap_m: float = NEAR_MISS_GAP_M,
    ttc_s_max: float = NEAR_MISS_TTC_S,
) -> dict[str, int]:
    """Near misses of the followers with their platoon predecessors, short of contact.

    A (follower, logged time) sample is a near miss when the vehicles do not touch (gap
    g_i = s_i - L > 0) and g_i < ``gap_m`` or TTC_i (:func:`ttc_s`) < ``ttc_s_max``.
    ``near_miss_steps``: such samples; ``near_misses``: their episodes (per follower, runs of
    consecutive logged times), as :func:`collisions_from_log` counts contacts.
    """
    spacing = _followers(_wide(steps, "spacing_m"))
    gap = spacing - vehicle_length_m
    ttc = ttc_s(steps, vehicle_length_m)
    near = (gap > 0) & ((gap < gap_m) | (ttc < ttc_s_max))
    flags = near.to_numpy(bool)
    starts = flags & ~np.vstack([np.zeros((1, flags.shape[1]), bool), flags[:-1]])
    return {"near_miss_steps": int(flags.sum()), "near_misses": int(starts.sum())}


def extended_metrics(
    steps: pd.DataFrame,
    dt: float,
    vehicle_length_m: float = 5.0,
    near_miss_gap_m: float = NEAR_MISS_GAP_M,
    near_miss_ttc_s: float = NEAR_MISS_TTC_S,
) -> dict[str, float]:
    """The metrics of this module that need no limits, for one run, keyed by name with unit
    (the near-miss thresholds: :func:`near_misses`)."""
    return {
        "min_spacing_m": min_spacing_m(steps),
        "min_time_gap_s": min_time_gap_s(steps, vehicle_length_m),
        "min_ttc_s": min_ttc_s(steps, vehicle_length_m),
        "collisions_log": collisions_from_log(steps, vehicle_length_m),
        **near_misses(steps, vehicle_length_m, near_miss_gap_m, near_miss_ttc_s),
        **string_stability(steps),
        "rms_jerk_mps3": rms_jerk_mps3(steps, dt),
        "control_effort_m2ps3": control_effort(steps, dt),
        **solver_stats(steps),
    }
