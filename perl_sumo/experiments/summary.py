"""A batch's summary table: one row per recorded run (``summary.csv``, ``runs.csv``)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from perl_sumo.experiments.run_files import RECORD, read_record

SUMMARY_IDENTITY = ("run_id", "experiment", "scenario", "controller", "error", "seed", "plant")
"""The first columns of a batch summary, before the parameters, status and metrics."""


def summarize(runs_dir: Path, run_ids: list[str] | None = None) -> pd.DataFrame:
    """One row per recorded run (identity, params, status, metrics, wall time, real-time
    factor of the control loop and the start-up before it, peak memory of the process that ran
    it; NaN in records written before it was recorded). A run folder whose record is missing
    or unreadable has no row."""
    ids = (
        run_ids
        if run_ids is not None
        else sorted(
            p.name
            for p in runs_dir.iterdir()
            if not p.name.startswith(".") and (p / RECORD).exists()
        )
    )
    rows = []
    for rid in ids:
        rec = read_record(runs_dir / rid)
        if rec is None:
            continue
        rows.append(
            {
                "run_id": rid,
                **{k: rec[k] for k in SUMMARY_IDENTITY[1:]},
                **{f"param:{k}": v for k, v in rec["params"].items()},
                "status": rec["status"],
                **rec["metrics"],
                "wall_time_s": rec["wall_time_s"],
                "realtime_factor": rec.get("realtime_factor", float("nan")),
                "startup_s": rec.get("startup_s", float("nan")),
                "peak_rss_mb": rec.get("peak_rss_mb", float("nan")),
            }
        )
    if not rows:  # nothing finished yet: the header alone, so the CSV stays readable
        return pd.DataFrame(columns=[*SUMMARY_IDENTITY, "status"])
    return pd.DataFrame(rows)
