"""The tables of results/README.md's corridor comparison, re-read from a saved batch folder.

Usage: ``python -m perl_sumo.analysis.corridor_results DIR`` (a batch folder of the ``compare``
experiment, with its no-platoon reference runs); prints, per scenario, one Markdown table with a
row per (error, controller): the runs by status (ok / collision / aborted), the SUMO collisions
and red-light violations summed over the runs, the smallest gap over the runs (spacing minus the
predecessor's length), the CAE of the spacing under the constant and the time-gap policy (mean ±
std over the ok runs, see :mod:`perl_sumo.analysis.spacing`), and the corridor KPIs of all
traffic against the no-platoon reference run of the same seed (SUMO's tripinfo: mean travel
time, total time loss, throughput, CO2; mean ± std over the ok runs' seeds of run - reference,
relative in per cent of the reference; :func:`perl_sumo.analysis.traffic.reference_differences`).
Where the runs wrote SUMO's edgeData (the scenario's ``kpi_edges``), per scenario a table of each
chosen edge's mean speed and flow over the run minus the reference run's of the same seed (mean
over the ok runs' seeds). Then the platoon's formation per scenario: the runs in which control
started (the platoon placed: a start time recorded) over all runs, and the start times. Nothing is
simulated.
"""

from __future__ import annotations

import logging
import math
import sys
from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from perl_sumo.analysis.tables import controller_order
from perl_sumo.analysis.traffic import (
    REFERENCE_CONTROLLER,
    ci95_half_width,
    common_seed_keys,
    kpi_section,
    reference_differences,
    reference_key,
)
from perl_sumo.records import status as st
from perl_sumo.records.files import read_records, run_folders
from perl_sumo.records.schema import RECORD, VEHICLE_LENGTH_M
from perl_sumo.scenario.controllers import LABELS

log = logging.getLogger(__name__)

WINDOW_KPIS = (
    ("time_loss_s", "time loss [s]", 0),
    ("time_spent_s", "time spent [veh s]", 0),
    ("mean_speed_mps", "mean speed [m/s]", 2),
    ("co2_g", "CO2 [g]", 0),
)
"""The measurement window's KPIs of the tables: name, column label, digits."""

TRIP_KPIS = (
    ("mean_travel_time_s", "travel time [s]", 1),
    ("total_time_loss_s", "time loss [s]", 0),
    ("throughput_veh_per_h", "throughput [veh/h]", 0),
    ("co2_g", "CO2 [g]", 0),
)
"""The whole run's tripinfo KPIs, for records without a measurement window (older runs)."""

UNRESOLVED = "†"
"""Marks a paired difference whose 95% confidence interval contains 0 (too few seeds for the
effect, or none)."""


def batch_records(batch_dir: Path) -> list[dict]:
    """The records of a batch folder's runs, by run folder name; a record that cannot be read
    is left out with a logged warning (:func:`perl_sumo.records.files.read_records`)."""
    found, problems = read_records(run_folders(batch_dir))
    for problem in problems:
        log.warning("skipping %s: %s", problem.folder / RECORD, problem.why)
    return list(found.values())


def _mean_ci(values: list[float], digits: int = 0) -> str:
    """``mean ± 95% CI half-width (n)`` of the finite ``values``; ``-`` if none."""
    x = pd.Series([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if not len(x):
        return "-"
    ci = ci95_half_width(x)
    spread = f" ± {ci:.{digits}f}" if math.isfinite(ci) else ""
    return f"{x.mean():.{digits}f}{spread} ({len(x)})"


def _length(rec: Mapping) -> float:
    scenario = rec.get("config", {}).get("scenario", {})
    return float(scenario.get("vehicle_length_m", VEHICLE_LENGTH_M))


def _diff_cell(
    diffs: pd.DataFrame, scenario: str, error: str, controller: str, kpi: str, digits: int
) -> str:
    row = diffs[
        (diffs["scenario"] == scenario)
        & (diffs["error"] == error)
        & (diffs["controller"] == controller)
        & (diffs["kpi"] == kpi)
    ]
    if row.empty or not math.isfinite(float(row["mean_difference"].iloc[0])):
        return "-"
    r = row.iloc[0]
    mean, ci = float(r["mean_difference"]), float(r["ci95_difference"])
    unresolved = not (math.isfinite(ci) and abs(mean) > ci)
    spread = f" ± {ci:.{digits}f}" if math.isfinite(ci) else ""
    mark = UNRESOLVED if unresolved else ""
    return f"{mean:+.{digits}f}{spread} ({int(r['seeds'])}){mark}"


def _flow_kpis(diffs: pd.DataFrame, scenario: str) -> list[str]:
    names = diffs.loc[diffs["scenario"] == scenario, "kpi"]
    return list(dict.fromkeys(k for k in names if str(k).startswith("flow_")))


def _common(records: list[dict], scenario: str, error: str) -> set:
    """The seeds of (scenario, error) in which every controller ran ``ok`` and the reference
    run is there (:func:`~perl_sumo.analysis.traffic.common_seed_keys`)."""
    section = kpi_section(records)
    refs = {
        reference_key(r): True
        for r in records
        if r.get("controller") == REFERENCE_CONTROLLER
        and r.get("status") == "ok"
        and section in (r.get("traffic") or {})
    }
    keys = common_seed_keys(records, refs)
    return {seed for (sc, err, _, seed) in keys if sc == scenario and err == error}


def scenario_table(records: list[dict], scenario: str, diffs: pd.DataFrame) -> str:
    """The Markdown table of one scenario (see the module docstring)."""
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in records:
        if r.get("scenario") == scenario and r.get("controller") != REFERENCE_CONTROLLER:
            groups[(str(r.get("error")), str(r.get("controller")))].append(r)
    flows = _flow_kpis(diffs, scenario)
    kpis = WINDOW_KPIS if kpi_section(records) == "window" else TRIP_KPIS
    head = ["error", "controller", "ok / collision / aborted", "SUMO collisions"]
    head += ["background collisions", "near misses (runs)", "steps at a limit"]
    head += ["red-light violations", "min gap [m]", "CAE_s constant [m]", "CAE_s time gap [m]"]
    head += [f"{label} vs reference" for _, label, _ in kpis]
    head += [f"{f[len('flow_') : -len('_veh_per_h')]} flow [veh/h] vs reference" for f in flows]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    errors = list(dict.fromkeys(e for e, _ in groups))
    for error in errors:
        common = _common(records, scenario, error)
        ctrls = sorted((c for e, c in groups if e == error), key=controller_order)
        for ctrl in ctrls:
            group = groups[(error, ctrl)]
            kinds = st.counts(r.get("status") for r in group)
            paired = [r for r in group if r.get("status") == "ok" and r.get("seed") in common]
            metrics = [r.get("metrics") or {} for r in group]
            gaps = [
                m.get("min_spacing_m", math.nan) - _length(r)
                for m, r in zip(metrics, group, strict=True)
            ]
            gaps = [g for g in gaps if math.isfinite(g)]
            background = [(r.get("traffic") or {}).get("background_collisions") for r in group]
            near = [int(m.get("near_misses", 0) or 0) for m in metrics]
            row = [
                str(error),
                LABELS.get(ctrl, ctrl),
                " / ".join(str(kinds[k]) for k in (st.OK, st.COLLISION, st.ABORTED)),
                str(int(sum(m.get("collisions", 0) or 0 for m in metrics))),
                str(sum(int(b) for b in background if b is not None)),
                f"{sum(near)} ({sum(n > 0 for n in near)})",
                str(int(sum(m.get("limited_steps", 0) or 0 for m in metrics))),
                str(int(sum(m.get("red_light_violations", 0) or 0 for m in metrics))),
                f"{min(gaps):.2f}" if gaps else "-",
                _mean_ci([r["metrics"].get("CAE_s_constant", math.nan) for r in paired]),
                _mean_ci([r["metrics"].get("CAE_s_time_gap", math.nan) for r in paired]),
                *(_diff_cell(diffs, scenario, error, ctrl, k, d) for k, _, d in kpis),
                *(_diff_cell(diffs, scenario, error, ctrl, f, 0) for f in flows),
            ]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def edge_table(records: list[dict], scenario: str) -> str:
    """Per (error, controller): each kpi edge's speed [m/s] and flow [veh/h] minus the
    reference run's of the same seed, mean over the ok runs' seeds; empty without edgeData."""

    def edges(rec: Mapping) -> dict[str, Mapping]:
        return {row["edge"]: row for row in (rec.get("traffic") or {}).get("edges") or []}

    mine = [r for r in records if r.get("scenario") == scenario and r.get("status") == "ok"]
    refs = {reference_key(r): edges(r) for r in mine if r.get("controller") == REFERENCE_CONTROLLER}
    names = list(dict.fromkeys(e for ref in refs.values() for e in ref))
    if not names:
        return ""
    diffs: dict[tuple[str, str], list[list[tuple[float, float]]]] = defaultdict(list)
    for r in mine:
        ref = refs.get(reference_key(r))
        if r.get("controller") == REFERENCE_CONTROLLER or not ref:
            continue
        own = edges(r)
        diffs[(str(r.get("error")), str(r.get("controller")))].append(
            [
                (
                    float(own[e]["speed_mps"]) - float(ref[e]["speed_mps"]),
                    float(own[e]["flow_veh_per_h"]) - float(ref[e]["flow_veh_per_h"]),
                )
                if e in own and e in ref
                else (math.nan, math.nan)
                for e in names
            ]
        )
    head = ["error", "controller", "seeds"] + [f"{e}: speed / flow" for e in names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (error, ctrl), per_seed in sorted(
        diffs.items(), key=lambda kv: (str(kv[0][0]), controller_order(str(kv[0][1])))
    ):
        d = np.nanmean(np.array(per_seed, float), axis=0)  # (edges, 2)
        cells = [f"{v:+.2f} / {q:+.0f}" for v, q in d]
        lines.append(
            f"| {error} | {LABELS.get(ctrl, ctrl)} | {len(per_seed)} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines)


def formation_table(records: list[dict]) -> str:
    """Per scenario: runs in which control started over all runs, and the SUMO start times."""
    lines = [
        "| scenario | control started | aborted before control | t0 SUMO [s] min - max |",
        "|---|---|---|---|",
    ]
    by_scenario: dict[str, list[dict]] = defaultdict(list)
    for r in records:
        by_scenario[str(r.get("scenario"))].append(r)
    for scenario, group in by_scenario.items():
        # control started where the platoon was placed: its start time is known
        given = [(r.get("placement") or {}).get("t0_sumo_s") for r in group]
        t0 = [float(t) for t in given if isinstance(t, int | float) and math.isfinite(t)]
        started = t0
        span = f"{min(t0):.1f} - {max(t0):.1f}" if t0 else "-"
        lines.append(
            f"| {scenario} | {len(started)} / {len(group)} | {len(group) - len(started)} | {span} |"
        )
    return "\n".join(lines)


NOTE = (
    "Every mean is over the seeds in which every controller of the row's error that ran to "
    "the end (ok) in some seed ran to the end, and the reference run is there (a controller "
    "that collided in every seed is counted in the status columns only); ± is the 95% "
    "confidence interval's half-width (Student's t) and (n) the number of seeds; the traffic "
    "KPIs are over the measurement window (from control start), paired differences run - "
    "reference of the same seed. "
    f"{UNRESOLVED}: the interval contains 0 (too few seeds for the effect). Near misses: "
    "episodes of a follower's gap or TTC to its predecessor below the scenario's thresholds "
    "(runs with one); background collisions: SUMO's, between two vehicles of neither platoon."
)


def batch_tables(batch_dir: Path) -> str:
    """Every table of one batch folder, as Markdown."""
    return records_tables(batch_records(batch_dir))


def records_tables(records: list[dict]) -> str:
    """Every table of these run records (``record.json`` objects), as Markdown."""
    diffs = reference_differences(records, common_seeds=True)
    scenarios = list(dict.fromkeys(str(r.get("scenario")) for r in records))
    parts = []
    for s in scenarios:
        parts.append(f"### {s}\n\n{scenario_table(records, s, diffs)}\n\n{NOTE}")
        edge = edge_table(records, s)
        if edge:
            parts.append(
                f"Edges of {s} (SUMO edgeData over the run): mean speed [m/s] / flow [veh/h] "
                f"minus the reference run's, mean over seeds\n\n{edge}"
            )
    parts.append(f"### Platoon formation\n\n{formation_table(records)}")
    return "\n\n".join(parts)


if __name__ == "__main__":
    for folder in sys.argv[1:]:
        print(batch_tables(Path(folder)))
