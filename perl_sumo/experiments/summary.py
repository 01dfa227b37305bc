"""A batch's summary files: ``summary.csv`` (one row per recorded run, in the layout
:data:`perl_sumo.records.summary.BATCH`), ``summary.md`` and the closing line of the CLI."""

from __future__ import annotations

import logging
from pathlib import Path

import pandas as pd

from perl_sumo import io
from perl_sumo.records import status as st
from perl_sumo.records.files import read_records
from perl_sumo.records.schema import RECORD
from perl_sumo.records.summary import PARAM_PREFIX, batch_frame

log = logging.getLogger(__name__)

MARKDOWN_COLUMNS = (
    "scenario",
    "error",
    "controller",
    "seed",
    "status",
    "CAE_p",
    "CAE_v",
    "MAE_p",
    "MAE_v",
    "min_spacing_m",
    "collisions",
    "cutins",
    "solver_failures",
    "wall_time_s",
    "realtime_factor",
)
"""The columns of ``summary.md`` (those the summary has), the parameters after ``seed``."""
PARAMS_AT = 4
"""Where the parameter columns go in ``summary.md``: after scenario, error, controller, seed."""


def summarize(runs_dir: Path, run_ids: list[str]) -> pd.DataFrame:
    """One row per recorded run of ``run_ids``, in that order
    (:func:`perl_sumo.records.summary.batch_frame`). A run without a record (not run yet, or
    its record could not be written: the batch has said why) has no row; a record that cannot
    be read has none either, and a logged warning."""
    folders = [runs_dir / rid for rid in run_ids if (runs_dir / rid / RECORD).exists()]
    found, problems = read_records(folders)
    for problem in problems:
        log.warning("skipping %s: %s", problem.folder / RECORD, problem.why)
    return batch_frame(found.values())


def write_summary(out: Path, summary: pd.DataFrame, experiment: str) -> None:
    """Write ``summary`` as ``out/summary.csv`` and ``out/summary.md``."""
    io.write_csv(io.inside(out, "summary.csv"), summary)
    io.write_text(io.inside(out, "summary.md"), summary_markdown(summary, experiment))


def summary_markdown(summary: pd.DataFrame, experiment: str) -> str:
    """The summary as a Markdown table (one row per run)."""
    cols = [c for c in MARKDOWN_COLUMNS if c in summary.columns]
    cols[PARAMS_AT:PARAMS_AT] = [c for c in summary.columns if c.startswith(PARAM_PREFIX)]
    lines = [
        f"# Batch `{experiment}`: {closing_line(summary)}",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for _, r in summary.iterrows():
        cells = [f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]) for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def closing_line(summary: pd.DataFrame) -> str:
    """Runs per status and the real-time factor: ``"12 runs: 12 ok, 0 collision, 0 diverged,
    0 aborted, 0 failed; real-time factor min 31, median 45"``."""
    line = st.counts_line(summary["status"] if "status" in summary else [])
    if "realtime_factor" in summary:
        rtf = pd.to_numeric(summary["realtime_factor"], errors="coerce").dropna()
        if len(rtf):
            line += f"; real-time factor min {rtf.min():.3g}, median {rtf.median():.3g}"
    return line
