"""The paper's Table 1 experiment: four tests x controllers x seeds, with the table and figures.

Every run is written by the run executor (:mod:`perl_sumo.experiments.execute`) as soon as it ends,
so a later failure loses nothing, in the layout of a batch: ``perl-sumo report`` reads it too.
Gap (%) is computed per seed against M+Q of the same seed (the same noise), then averaged.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from perl_sumo import io
from perl_sumo.analysis.metrics import METRICS
from perl_sumo.analysis.tables import REFERENCE, paper_table1_markdown, table1_stats
from perl_sumo.errors import ConfigError
from perl_sumo.experiments import lock
from perl_sumo.experiments.execute import RunSpec, choose_plant, execute
from perl_sumo.experiments.summary import summarize
from perl_sumo.records import status as st
from perl_sumo.records.schema import METRICS as METRICS_KEY
from perl_sumo.records.schema import STATUS, STEPS
from perl_sumo.scenario.schema import Config, PaperExperiment

log = logging.getLogger(__name__)

STATUS_CHARS = 60
"""Longest quotation of a run's status in a progress line [characters]."""

#: Table 1 of the paper: (scenario, error) -> controller -> (CAE_p, CAE_v, MAE_p, MAE_v).
PAPER_TABLE1: dict[tuple[str, str], dict[str, tuple[float, float, float, float]]] = {
    ("paper-s1", "affine"): {
        "mpc": (475.5, 47.9, 1.129, 0.260),
        "mpc+nn": (68.7, 35.0, 0.421, 0.267),
        "mpc+q": (62.2, 32.9, 0.370, 0.254),
    },
    ("paper-s1", "quadratic"): {
        "mpc": (542.5, 53.9, 1.356, 0.301),
        "mpc+nn": (86.9, 47.9, 0.493, 0.300),
        "mpc+q": (79.2, 38.6, 0.417, 0.302),
    },
    ("paper-s2", "affine"): {
        "mpc": (1388.2, 288.0, 5.220, 1.132),
        "mpc+nn": (199.9, 63.3, 0.616, 0.391),
        "mpc+q": (161.0, 41.7, 0.493, 0.251),
    },
    ("paper-s2", "quadratic"): {
        "mpc": (1137.0, 201.1, 3.978, 0.884),
        "mpc+nn": (181.5, 57.4, 0.618, 0.327),
        "mpc+q": (157.0, 48.4, 0.552, 0.312),
    },
}
#: The paper's Gap rows, as printed (they differ from recomputing Gap from its rounded values).
PAPER_GAPS: dict[tuple[str, str], dict[str, tuple[float, float, float, float]]] = {
    ("paper-s1", "affine"): {
        "mpc": (86.92, 31.32, 68.83, 2.32),
        "mpc+nn": (9.44, 6.02, 11.92, 4.88),
    },
    ("paper-s1", "quadratic"): {
        "mpc": (85.40, 28.33, 69.26, -0.41),
        "mpc+nn": (8.88, 19.38, 15.44, -0.58),
    },
    ("paper-s2", "affine"): {
        "mpc": (88.41, 85.53, 90.55, 77.80),
        "mpc+nn": (19.46, 34.19, 19.96, 35.73),
    },
    ("paper-s2", "quadratic"): {
        "mpc": (86.19, 75.94, 86.11, 64.68),
        "mpc+nn": (13.51, 15.71, 10.63, 4.68),
    },
}


def paper_specs(cfg: Config, seeds: Sequence[int], plant: str = "pointmass") -> list[RunSpec]:
    """The runs of the paper matrix of ``cfg`` for ``seeds``, in the order of Table 1."""
    exp = cfg.paper
    if exp is None:
        raise ConfigError(f"{cfg.path}: no 'paper' section (the Table 1 matrix) in the file")
    specs = []
    for scen in exp.scenarios:
        scenario = cfg.scenario(scen)
        kind = choose_plant(scenario, plant)
        for err in exp.errors:
            for ctrl in exp.controllers:
                for seed in seeds:
                    specs.append(
                        RunSpec(
                            "paper", scenario, ctrl, err, cfg.error(err), seed, kind, (), cfg.path
                        )
                    )
    return specs


def run_paper(
    cfg: Config,
    out: Path,
    seeds: Sequence[int],
    progress: Callable[[str], None] = log.info,
    plant: str = "pointmass",
) -> pd.DataFrame:
    """Run the paper matrix of ``cfg`` for ``seeds``; write runs, table and figures to ``out``.

    ``plant`` is ``pointmass`` (the paper's setting) or ``sumo`` (each scenario's SUMO network).
    Every run is written as a batch writes it (``out/runs/<run_id>/``: ``record.json``,
    ``steps.parquet`` and, in SUMO, SUMO's outputs), as soon as it ends; then ``runs.csv`` (one
    row per run), ``table1.csv``, ``table1.md`` and the figures. Returns the runs' summary. A
    run that raises is recorded with status ``failed: <message>`` and the others go on.
    """
    out = Path(out)
    exp = cfg.paper
    specs = paper_specs(cfg, seeds, plant)
    assert exp is not None  # paper_specs checked it
    with lock.holding(out):
        return _run_paper(specs, exp, out, seeds, progress)


def _run_paper(
    specs: list[RunSpec],
    exp: PaperExperiment,
    out: Path,
    seeds: Sequence[int],
    progress: Callable[[str], None],
) -> pd.DataFrame:
    runs_dir = io.inside(out, "runs")
    runs_dir.mkdir(parents=True, exist_ok=True)
    for done, spec in enumerate(specs, 1):
        record = execute(spec, runs_dir)
        m = record[METRICS_KEY]
        what = (
            f"CAE_p {m['CAE_p']:.1f} m, CAE_v {m['CAE_v']:.1f} m/s"
            if "CAE_p" in m
            else record[STATUS]
        )
        status = "" if record[STATUS] == st.OK else f" [{record[STATUS][:STATUS_CHARS]}]"
        progress(f"[{done}/{len(specs)}] {spec.run_id}: {what}{status}")
    runs = summarize(runs_dir, [s.run_id for s in specs])
    io.write_csv(io.inside(out, "runs.csv"), runs)
    table = table1(runs)
    io.write_csv(io.inside(out, "table1.csv"), table)
    io.write_text(io.inside(out, "table1.md"), paper_table1_markdown(table, runs, seeds))
    logs = {
        (s.scenario.name, s.error_name, s.controller, s.seed): runs_dir / s.run_id / STEPS
        for s in specs
        if s.seed == seeds[0] and (runs_dir / s.run_id / STEPS).exists()
    }
    if logs:
        from perl_sumo.analysis import figures  # matplotlib, heavy: only when figures are drawn

        figures.write_paper_figures(
            {key: pd.read_parquet(path) for key, path in logs.items()}, exp, seeds[0], out
        )
    return runs


def table1(runs: pd.DataFrame) -> pd.DataFrame:
    """Tidy Table 1: one row per (scenario, error, controller, row) with mean, std, n_seeds and
    the paper's value (NaN where the paper has none). The statistics are those of
    :func:`perl_sumo.analysis.tables.table1_stats` with M+Q as the Gap reference."""
    table = table1_stats(runs.assign(params="")).drop(columns=["params", "reference"])

    def paper_value(r: pd.Series) -> float:
        metric = r["row"].removeprefix("Gap")
        j = METRICS.index(metric)
        if r["row"].startswith("Gap"):
            if r["controller"] == REFERENCE and (r["scenario"], r["error"]) in PAPER_TABLE1:
                return 0.0
            values = PAPER_GAPS.get((r["scenario"], r["error"]), {}).get(r["controller"])
        else:
            values = PAPER_TABLE1.get((r["scenario"], r["error"]), {}).get(r["controller"])
        return values[j] if values else np.nan

    table["paper"] = table.apply(paper_value, axis=1) if len(table) else []
    return table
