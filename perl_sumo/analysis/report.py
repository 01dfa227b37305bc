"""``perl-sumo report DIR``: tables and figures re-read from a batch's saved runs (never simulated).

Reads ``DIR/runs/<run_id>/record.json`` (run_id, experiment, scenario, controller, error, seed,
params, status, message, versions, wall_time_s, metrics) and, where present,
``DIR/runs/<run_id>/steps.parquet`` (the step log of :mod:`perl_sumo.experiments.runner`). Writes,
atomically,
into ``DIR/report/``:

- ``summary.csv``, ``summary.md``: one row per run, its identity, status and every metric: the
  record's, completed by the metrics of :mod:`perl_sumo.analysis.safety` recomputed from the step
  log (where a metric is in both, the record's value is kept);
- ``table1.md``, ``table1.csv``: the paper's Table 1 layout for any matrix: one column group per
  test (scenario, error, and the swept parameters when the matrix sweeps any), the controllers
  as sub-columns, mean ± std over seeds of the ok runs, Gap against M+Q (``mpc+q``) of the same
  seed where the test has it, otherwise against the test's first controller;
- ``controllers.md``, ``controllers.csv``: per controller over all tests: runs by status,
  collisions, solver failures and the mean of every metric over its ok runs;
- ``traffic.md``, ``traffic.csv`` (when the batch has reference runs, ``reference_run: true``):
  each controller's corridor KPIs of all vehicles (the measurement window's where the records
  have them, else tripinfo's) minus those of the no-platoon reference run of the same seed,
  mean and std over seeds (:func:`perl_sumo.analysis.traffic.reference_differences`);
- ``corridor.md`` (when the batch has SUMO runs): per scenario and (error, controller) the
  runs by status, SUMO's collisions and red-light violations, the smallest gap, the spacing
  error under the constant and under the time-gap policy side by side (every controller
  against both: its own and the common one), the corridor KPIs against the reference run and
  the chosen edges' speed and flow, and the platoon's formation
  (:mod:`perl_sumo.analysis.corridor_results`);
- ``figures/<test>__time_space.png``, ``__errors.png``, ``__string_stability.png`` per test,
  and for a test run in SUMO ``figures/<test>__road_time_space.png``: road position along the
  leader's route against SUMO time, the background traffic of the runs' FCD output (recorded
  with ``fcd: all``) in grey, the platoon coloured, the road's marks (on-/off-ramps, lane drops
  and gains, traffic lights; :mod:`perl_sumo.analysis.road`), the lights in the states SUMO
  switched them to during the run (its ``signals.xml``,
  :mod:`perl_sumo.analysis.signal_states`; runs saved without it: the fixed-time schedule,
  :mod:`perl_sumo.analysis.lights`). The runs' ``sumo.sumocfg`` is looked for as recorded:
  absolute, or relative to the working folder, the batch folder or one of its parents; a test
  whose configuration is not found gets no road figure (a warning).

Swept parameters: a key of the runs' ``params`` (nested keys joined with '.') whose value differs
between runs of the same scenario, error and controller (seed aside) labels the test, for
example ``mpc.horizon=20``; keys that only differ between controllers do not.
"""

from __future__ import annotations

import logging
import math
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from perl_sumo import io
from perl_sumo.analysis.corridor_results import records_tables
from perl_sumo.analysis.penetration import is_cav_record
from perl_sumo.analysis.penetration_report import write_penetration
from perl_sumo.analysis.saved_runs import SavedRun, has_runs, load_runs, no_runs
from perl_sumo.analysis.tables import (
    TEST,
    controller_order,
    md_table,
    md_value,
    report_table1_markdown,
    table1_stats,
    test_title,
)
from perl_sumo.analysis.traffic import reference_differences
from perl_sumo.errors import ConfigError
from perl_sumo.records import status as st
from perl_sumo.records.schema import PARAMS, VEHICLE_LENGTH_M
from perl_sumo.records.summary import REPORT, STEP_LOG, Row, frame, head
from perl_sumo.scenario.controllers import LABELS

log = logging.getLogger(__name__)

IDENTITY = tuple(head(REPORT))
"""Identity columns of the summary, before the metrics (:data:`perl_sumo.records.summary.REPORT`).
``params`` is the run's label of swept parameters (empty when nothing is swept); ``step_log`` is
``ok``, ``missing`` or ``unreadable: <why>``."""


# --------------------------------------------------------------------------- summary


def summary_frame(runs: list[SavedRun]) -> pd.DataFrame:
    """One row per run: :data:`IDENTITY`, then every metric (in order of first appearance)."""
    return frame(
        (Row(run.record, run.metrics, {PARAMS: run.label, STEP_LOG: run.step_log}) for run in runs),
        REPORT,
    )


MESSAGE_CHARS = 120
"""Longest message in ``summary.md`` [characters] (the whole message is in ``summary.csv``)."""


def _short(text: Any, width: int = MESSAGE_CHARS) -> str:
    lines = str(text or "").strip().splitlines()
    first = lines[0] if lines else ""
    return first if len(first) <= width and len(lines) <= 1 else first[:width] + " ..."


def summary_markdown(
    summary: pd.DataFrame, runs: list[SavedRun], skipped: list[str], batch_dir: Path
) -> str:
    versions = sorted(
        {
            ", ".join(f"{k} {v}" for k, v in sorted(r.get("versions").items()))
            for r in runs
            if isinstance(r.get("versions"), dict) and r.get("versions")
        }
    )
    lines = [
        f"# Runs of {batch_dir.name}",
        "",
        f"{st.counts_line(summary['status'])}. "
        "Units: CAE_p, MAE_p, spacing in m; CAE_v, MAE_v in m/s; times in s; rms_jerk "
        "in m/s^3; control_effort (sum of a^2 dt) in m^2/s^3. Metrics recomputed from the "
        "step log (perl_sumo.analysis.safety) complete the run record's.",
        "",
    ]
    shown = summary.copy()
    shown["message"] = shown["message"].map(_short)  # the whole message is in summary.csv
    lines += md_table(shown)
    if versions:
        lines += ["", "Versions: " + "; ".join(versions) + "."]
    if skipped:
        lines += ["", "Skipped (no readable record):", *(f"- {s}" for s in skipped)]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- Table 1


# --------------------------------------------------------------------------- controllers


def controllers_frame(summary: pd.DataFrame) -> pd.DataFrame:
    """Per controller over all tests: runs by status, collisions, solver failures, and the mean
    of every numeric metric over its ok runs (columns ``mean_<metric>``)."""
    metric_cols = [
        c for c in summary.columns[len(IDENTITY) :] if pd.api.types.is_numeric_dtype(summary[c])
    ]
    rows = []
    for ctrl in sorted(summary["controller"].dropna().unique(), key=controller_order):
        g = summary[summary["controller"] == ctrl]
        kinds = g["status"].map(st.kind)
        ok = g[kinds == "ok"]
        row = {
            "controller": ctrl,
            "label": LABELS.get(ctrl, ctrl),
            "tests": len(g.groupby(list(TEST), dropna=False).size()),
            "errors": ", ".join(sorted(g["error"].dropna().astype(str).unique())),
            "runs": len(g),
            **{k: int((kinds == k).sum()) for k in st.KINDS},
        }
        if "collisions_log" in g:
            row["collisions_log"] = int(g["collisions_log"].fillna(0).sum())
            row["runs_with_collision"] = int((g["collisions_log"].fillna(0) > 0).sum())
        if "solver_failures" in g:
            row["solver_failures"] = int(g["solver_failures"].fillna(0).sum())
        if "soft_steps" in g:
            row["soft_steps"] = int(g["soft_steps"].fillna(0).sum())
        if "collisions" in g:  # the plant's own count (SUMO's, or the point-mass plant's abort)
            row["collisions_plant"] = int(g["collisions"].fillna(0).sum())
        if "error_applied" in g:  # 0 where SUMO drove the followers itself (no error, no lag)
            applied = g["error_applied"].dropna()
            row["actuation_error"] = (
                "applied"
                if (applied == 1).all()
                else "not applied"
                if (applied == 0).all()
                else "mixed"
            )
        for c in metric_cols:
            values = ok[c].to_numpy(float)
            values = values[~np.isnan(values)]
            row[f"mean_{c}"] = float(np.mean(values)) if len(values) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def controllers_markdown(frame: pd.DataFrame, batch_dir: Path) -> str:
    counts = [c for c in frame.columns if not c.startswith("mean_")]
    means = [c for c in frame.columns if c.startswith("mean_")]
    lines = [
        f"# Controllers compared: {batch_dir.name}",
        "",
        "Over all tests. collision: a platoon vehicle collided; diverged: the closed loop "
        "diverged; aborted: the run ended early otherwise (e.g. a vehicle leaving); failed: "
        "the tool failed on the run. collisions_log: (follower, episode) "
        "pairs with a bumper gap <= 0 in the step log (runs ended by a collision "
        "before it is logged: see collision). collisions_plant: the plant's own count "
        "(SUMO's collision detection; the point-mass plant ends a run at its first contact). "
        "solver_failures: steps without a solver's plan (the previous plan or command held). "
        "soft_steps: steps whose hard QP was infeasible (the soft QP's optimum applied). "
        "actuation_error: whether the injected error and lag stood between the "
        "controller's command and the vehicle (SUMO models driven natively: not applied).",
        "",
    ]
    lines += md_table(frame[counts])
    if means:
        lines += [
            "",
            "Mean over each controller's ok runs (all tests pooled; compare within a "
            "test with table1.md):",
            "",
        ]
        table = frame.set_index("label")[means].T
        table.index = [m.removeprefix("mean_") for m in means]
        table = table.reset_index().rename(columns={"index": "metric"})
        lines += md_table(table)
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- figures


def _seed(run: SavedRun) -> int:
    seed = run.get("seed")
    return seed if isinstance(seed, int) else 0


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+-]+", "-", text).strip("-") or "test"


def write_figures(runs: list[SavedRun], out: Path, bases: tuple[Path, ...] = ()) -> list[Path]:
    """Per test: time-space diagram and error traces (first ok seed of each controller), the
    road time-space diagram of its SUMO runs (their ``sumo.sumocfg`` looked for under
    ``bases``) and the spacing-error amplification (all ok seeds). Only ok runs with a step
    log are drawn."""
    from perl_sumo.analysis import report_figures  # matplotlib, heavy: only to draw figures

    tests: dict[tuple, list[SavedRun]] = defaultdict(list)
    for run in runs:
        if run.get("status") == "ok" and run.has_steps:
            tests[(run.get("scenario"), run.get("error"), run.label)].append(run)
    written, used = [], set()
    for (scen, err, label), members in tests.items():
        stem = _slug(f"{scen}__{err}" + (f"__{label}" if label else ""))
        while stem in used:
            stem += "_"
        used.add(stem)
        by_ctrl: dict[str, list[SavedRun]] = defaultdict(list)
        for run in members:
            by_ctrl[str(run.get("controller"))].append(run)
        ctrls = sorted(by_ctrl, key=controller_order)
        first = {c: min(by_ctrl[c], key=_seed) for c in ctrls}
        seeds = {r.get("seed") for r in first.values()}
        which = f"seed {seeds.pop()}" if len(seeds) == 1 else "first seed of each controller"
        title = f"{test_title(scen, err, label)} ({which})"
        logs = {c: pd.read_parquet(first[c].steps_path) for c in ctrls}
        written.append(report_figures.time_space(logs, title, out / f"{stem}__time_space.png"))
        written.append(report_figures.errors_over_time(logs, title, out / f"{stem}__errors.png"))
        in_sumo = {c: (first[c].run_dir, first[c].record, logs[c]) for c in ctrls}
        in_sumo = {c: r for c, r in in_sumo.items() if r[1].get("plant") == "sumo"}
        if in_sumo:
            path = out / f"{stem}__road_time_space.png"
            try:
                written.append(report_figures.road_time_space_of_runs(in_sumo, title, path, bases))
            except ConfigError as exc:
                log.warning("%s: no road time-space diagram: %s", stem, exc)
        del logs
        max_errors = {c: pd.DataFrame([r.max_spacing_errors for r in by_ctrl[c]]) for c in ctrls}
        written.append(
            report_figures.spacing_amplification(
                max_errors,
                f"{test_title(scen, err, label)}: spacing-error amplification",
                out / f"{stem}__string_stability.png",
            )
        )
    return written


# --------------------------------------------------------------------------- entry points


def write_report(
    batch_dir: Path, vehicle_length_m: float = VEHICLE_LENGTH_M, figures: bool = True
) -> list[Path]:
    """Re-read the saved runs of ``batch_dir`` and write ``batch_dir/report/`` (see the module
    docstring); return the paths written. ``vehicle_length_m`` [m] turns front-to-front spacing
    into bumper gaps for the time gap, TTC and collisions. Raises :class:`ConfigError` when
    ``batch_dir`` has no saved run."""
    batch_dir = Path(batch_dir)
    if not has_runs(batch_dir):
        raise ConfigError(no_runs(batch_dir))
    out = io.inside(batch_dir, "report")  # a link to elsewhere is refused, never followed
    runs, skipped = load_runs(batch_dir, vehicle_length_m)
    if not runs:
        raise ConfigError(f"{batch_dir}: no readable run record ({len(skipped)} unreadable)")
    bases = tuple(dict.fromkeys((Path.cwd(), batch_dir.resolve(), *batch_dir.resolve().parents)))
    cav_runs = [run for run in runs if is_cav_record(run.record)]
    if cav_runs:  # CAV traffic: the penetration study's tables and figures, not Table 1's
        written = write_penetration(cav_runs, out, bases, figures)
        runs = [run for run in runs if not is_cav_record(run.record)]
        if not runs:
            return written
    summary = summary_frame(runs)
    table = table1_stats(summary)
    controllers = controllers_frame(summary)
    written = ([] if not cav_runs else written) + [
        io.write_csv(out / "summary.csv", summary),
        io.write_text(out / "summary.md", summary_markdown(summary, runs, skipped, batch_dir)),
        io.write_csv(out / "table1.csv", table),
        io.write_text(out / "table1.md", report_table1_markdown(table, summary, batch_dir)),
        io.write_csv(out / "controllers.csv", controllers),
        io.write_text(out / "controllers.md", controllers_markdown(controllers, batch_dir)),
    ]
    traffic = reference_differences([run.record for run in runs])
    if len(traffic):
        written.append(io.write_csv(out / "traffic.csv", traffic))
        written.append(io.write_text(out / "traffic.md", traffic_markdown(traffic, batch_dir)))
    sumo_records = [run.record for run in runs if run.get("plant") == "sumo"]
    if sumo_records:
        head = (
            f"# Corridor study: {batch_dir.name}\n\nSUMO runs only; "
            "see perl_sumo.analysis.corridor_results for every column.\n\n"
        )
        written.append(io.write_text(out / "corridor.md", head + records_tables(sumo_records)))
    if figures:
        written += write_figures(runs, io.inside(out, "figures"), bases)
    return written


def traffic_markdown(frame: pd.DataFrame, batch_dir: Path) -> str:
    """The corridor KPI differences against the reference run, one table per test."""
    lines = [
        f"# Corridor KPIs against the no-platoon reference: {batch_dir.name}",
        "",
        "Each controller's KPI of all vehicles minus the reference run's (the platoon's "
        "vehicles driven by SUMO's default model, same seed): the measurement window's KPIs "
        "(SUMO's edgeData from control start; section flows at `sumo.kpi_sections`) where the "
        "records have them, else tripinfo's over the whole run. Mean ± std over every seed in "
        "which both ran ok, and the mean relative difference [%]; corridor.md pairs the "
        "controllers over their common seeds with 95% confidence intervals. Negative time, "
        "time loss, CO2: better than the reference; positive speed, flow: better.",
    ]
    frame = frame[frame["mean_difference"].notna()]  # a section of another scenario
    for (scen, err, params), group in frame.groupby(["scenario", "error", "params"], sort=False):
        label = "" if params == "{}" else f", {params}"
        lines += ["", f"## {scen}, error {err}{label}", ""]
        table = pd.DataFrame(
            {
                "controller": group["controller"],
                "kpi": group["kpi"],
                "seeds": group["seeds"],
                "difference": [
                    f"{md_value(m)} ± {md_value(sd)}" if not math.isnan(sd) else md_value(m)
                    for m, sd in zip(group["mean_difference"], group["std_difference"], strict=True)
                ],
                "relative_pct": group["mean_relative_pct"],
            }
        )
        lines += md_table(table)
    return "\n".join(lines) + "\n"


def report_main(batch_dir: Path | str) -> int:
    """``perl-sumo report DIR``: write the report, print where; 0 on success."""
    batch_dir = Path(batch_dir)
    written = write_report(batch_dir)
    pngs = sum(p.suffix == ".png" for p in written)
    tables = ", ".join(p.name for p in written if p.suffix != ".png")
    print(f"wrote {batch_dir / 'report'}/: {tables} and {pngs} figures")
    return 0
