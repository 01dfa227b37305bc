"""The benchmark's ``step`` section: the per-step work outside the MPC (see ``run.py``)."""

from __future__ import annotations

import numpy as np
from tables import log  # benchmarks/tables.py, beside this script

WARMUP = 10
"""The first steps of each run left out (as in ``run.py``'s MPC section)."""


def step_section(cfg, repeat: int) -> list[dict]:
    """One row per controller (``mpc``, ``mpc+q``, ``mpc+nn``) of ``paper-s2`` on the
    point-mass plant over ``repeat`` seeds: median, p99 and mean [us] of the per-step
    ``overhead`` (references, residual, injected error, logging and bookkeeping),
    ``controller`` (the same without the injected error) and of each part."""
    from perl_sumo.experiments.runner import run as run_loop  # the point-mass plant

    scenario = cfg.scenario("paper-s2")
    rows = []
    for controller in ("mpc", "mpc+q", "mpc+nn"):
        parts: dict[str, list[np.ndarray]] = {}
        for seed in range(repeat):
            result = run_loop(scenario, controller, cfg.error("affine"), seed, "affine")
            for key, values in result.step_timing.items():
                parts.setdefault(key, []).append(values[WARMUP:])
        t = {key: 1e6 * np.concatenate(v) for key, v in parts.items()}  # [us]
        logging = t["log"] + t["other"]  # the step's commands, then the new state
        figures = {
            "controller_": t["reference"] + t["residual"] + logging,
            "overhead_": t["reference"] + t["residual"] + t["actuation"] + logging,
            "residual_": t["residual"],
            "reference_": t["reference"],
            "actuation_": t["actuation"],
            "other_": t["other"],
            "log_": t["log"],
        }
        row: dict = {"scenario": "paper-s2", "I": scenario.followers, "controller": controller}
        row["steps"] = int(t["mpc"].size)
        for name, x in figures.items():
            row[name + "median_us"] = float(np.median(x))
            row[name + "p99_us"] = float(np.percentile(x, 99))
            row[name + "mean_us"] = float(np.mean(x))
        row["mpc_median_us"] = float(np.median(t["mpc"]))
        rows.append(row)
        log(
            f"  {controller}: overhead median {row['overhead_median_us']:.1f} us, residual "
            f"mean {row['residual_mean_us']:.1f} us"
        )
    return rows


STEP_COLS = [
    ("controller", "controller", "s"),
    ("steps", "steps", "d"),
    ("overhead_median_us", "overhead med", ".1f"),
    ("overhead_p99_us", "overhead p99", ".1f"),
    ("overhead_mean_us", "overhead mean", ".1f"),
    ("controller_median_us", "no error med", ".1f"),
    ("controller_p99_us", "no error p99", ".1f"),
    ("controller_mean_us", "no error mean", ".1f"),
    ("reference_median_us", "reference med", ".1f"),
    ("residual_median_us", "residual med", ".1f"),
    ("residual_p99_us", "residual p99", ".1f"),
    ("residual_mean_us", "residual mean", ".1f"),
    ("actuation_median_us", "error med", ".1f"),
    ("log_median_us", "log cmd med", ".1f"),
    ("other_median_us", "log+rest med", ".1f"),
    ("mpc_median_us", "MPC med", ".1f"),
]
