"""The tables of results/README.md's realistic-loop section, re-read from saved batch folders.

Usage: ``python -m perl_sumo.analysis.loop_results DIR [DIR ...]`` (batch folders); prints
one Markdown table per batch folder: per test (scenario, error) and controller the runs by
status, collisions, CAE_p (mean ± std over the seeds), the smallest gap, the re-convergence time
after the error's first change (where it changes), and the string-stability gains (mean).
Nothing is simulated.
"""

from __future__ import annotations

import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd

from perl_sumo.analysis.adaptation import cae_after, change_times_s, reconvergence_time_s
from perl_sumo.analysis.saved_runs import load_runs
from perl_sumo.scenario.controllers import LABELS

GAINS = (
    "string_gain_l2",
    "string_gain_linf",
    "string_gain_l2_head_tail",
    "string_gain_linf_head_tail",
)


def _fmt(x: float, digits: int = 1) -> str:
    return "inf" if x == math.inf else ("-" if not np.isfinite(x) else f"{x:.{digits}f}")


def batch_table(batch_dir: Path) -> str:
    """The Markdown table of one batch folder (see the module docstring)."""
    runs, _ = load_runs(batch_dir)
    groups: dict[tuple[str, str, str], list] = defaultdict(list)
    for r in runs:
        groups[(r.get("scenario"), r.get("error"), r.get("controller"))].append(r)
    changing = any(change_times_s(r.get("config", {}).get("error", {})) for r in runs)
    head = ["test", "controller", "ok / collision", "CAE_p", "min gap [m]"]
    if changing:
        head += ["re-conv. [s] median (max)", "CAE_p after change"]
    head += ["l2 gain", "linf gain", "l2 head-tail", "linf head-tail", "fallback steps"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (scen, err, ctrl), group in groups.items():
        status = pd.Series([r.get("status") for r in group])
        cae = np.array([r.metrics.get("CAE_p", np.nan) for r in group], float)
        length = float(r.get("config", {}).get("scenario", {}).get("vehicle_length_m", 5.0))
        gap = min(r.metrics.get("min_spacing_m", np.nan) for r in group) - length
        row = [
            f"{scen} / {err}",
            LABELS.get(ctrl, ctrl),
            f"{int((status == 'ok').sum())} / {int((status == 'collision').sum())}",
            f"{np.mean(cae):.0f} ± {np.std(cae):.0f}",
            f"{gap:.2f}",
        ]
        if changing:
            rec, after = [], []
            for r in group:
                times = change_times_s(r.get("config", {}).get("error", {}))
                steps = pd.read_parquet(r.steps_path)
                rec.append(reconvergence_time_s(steps, times[0]) if times else np.nan)
                after.append(cae_after(steps, times[0])["CAE_p_after"] if times else np.nan)
            row += [f"{_fmt(np.median(rec))} ({_fmt(max(rec))})", f"{np.mean(after):.0f}"]
        row += [_fmt(np.mean([r.metrics.get(g, np.nan) for r in group]), 2) for g in GAINS]
        row.append(f"{np.mean([r.metrics.get('local_fallback_steps', 0) for r in group]):.0f}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    for folder in sys.argv[1:]:
        print(f"\n### {Path(folder).name}\n\n{batch_table(Path(folder))}")
