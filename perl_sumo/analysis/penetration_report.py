"""``perl-sumo report`` of CAV-traffic runs (a penetration study): ``penetration.csv`` (one row
per run), ``penetration_share.csv`` and ``penetration.md`` (each KPI against the share, 95% CI
over seeds; formation, collisions and near misses) and the figures
``figures/<scenario>__kpis_vs_share.png``, ``__platoons.png`` and ``__time_space.png``
(:mod:`perl_sumo.analysis.penetration_figures`).

The platoon figures show one controller (``mpc+q`` where there is one), the highest demand
and the lowest seed: the platoon count and size distribution at every share, the time-space
diagram at the share nearest 0.5 (it needs the run's FCD of every vehicle, ``sumo.fcd: all``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from perl_sumo import io
from perl_sumo.analysis.fcd import fcd_on_road, run_fcd
from perl_sumo.analysis.penetration import KPIS, REFERENCE, DragModel, run_row, share_table
from perl_sumo.analysis.road import Road, road_along, run_files
from perl_sumo.analysis.saved_runs import SavedRun
from perl_sumo.analysis.tables import md_table, md_value
from perl_sumo.records.schema import STEPS
from perl_sumo.sim.sumo.demand import Demand, read_demand

log = logging.getLogger(__name__)

SHOWN = ("mpc+q", "mpc")
"""The controller of the platoon figures: the first of these the study has."""
TABLE_KPIS = (
    "time_loss_s_per_km",
    "mean_speed_mps",
    "section_flow_veh_per_h",
    "co2_g_per_km",
    "energy_kj_per_km",
    "drag_saving_pct",
    "platoon_time_share",
)
"""The KPIs of ``penetration.md``'s tables (every one of :data:`KPIS` is in the csv)."""
VS_REF = ("time_loss_s_per_km", "co2_g_per_km")
"""The KPIs whose paired difference against the reference run ``penetration.md`` shows (every
one of :data:`~perl_sumo.analysis.penetration.PAIRED` is in the csv)."""


def write_penetration(
    runs: Sequence[SavedRun],
    out: Path,
    bases: Sequence[Path],
    figures: bool = True,
    drag: DragModel | None = None,
) -> list[Path]:
    """The files of the module doc for the CAV-traffic ``runs`` into ``out`` (the figures only
    with ``figures``; SUMO's configuration looked for under ``bases``); the paths."""
    rows = pd.DataFrame([run_row(r.run_dir, r.record, drag) for r in runs])
    if rows.empty:
        return []
    table = share_table(rows)
    written = [
        io.write_csv(out / "penetration.csv", rows),
        io.write_csv(out / "penetration_share.csv", table),
        io.write_text(out / "penetration.md", penetration_markdown(table, drag or DragModel())),
    ]
    if not figures:
        return written
    from perl_sumo.analysis import penetration_figures as figs  # matplotlib: only to draw

    for scen in dict.fromkeys(rows["scenario"]):
        path = out / "figures" / f"{scen}__kpis_vs_share.png"
        written.append(figs.kpis_against_share(table, scen, path))
        try:
            written += _platoon_figures(
                [r for r in runs if r.record["scenario"] == scen], out, bases
            )
        except Exception as exc:  # a figure must not lose the tables
            log.warning("%s: no platoon figures: %s", scen, f"{type(exc).__name__}: {exc}")
    return written


def _platoon_figures(runs: list[SavedRun], out: Path, bases: Sequence[Path]) -> list[Path]:
    """The platoon count/size figure and the time-space diagram of one scenario (module doc)."""
    ctrls = {r.record["controller"] for r in runs}
    ctrl = next((c for c in SHOWN if c in ctrls), None)
    if ctrl is None:
        return []
    demand = max(float((r.record.get("params") or {}).get("sumo.demand_scale", 1.0)) for r in runs)
    mine = [
        r
        for r in runs
        if r.record["controller"] in (ctrl, REFERENCE)
        and float((r.record.get("params") or {}).get("sumo.demand_scale", 1.0)) == demand
        and (r.run_dir / STEPS).is_file()
    ]
    if not mine:
        return []
    seed = min(int(r.record["seed"]) for r in mine)
    by_share = {}
    for r in mine:
        if int(r.record["seed"]) == seed and r.record["controller"] == ctrl:
            by_share[float(r.record["params"].get("sumo.cavs.share", math.nan))] = r
    from perl_sumo.analysis import penetration_figures as figs  # matplotlib: only to draw

    scen = runs[0].record["scenario"]
    logs = {share: pd.read_parquet(r.run_dir / STEPS) for share, r in by_share.items()}
    title = f"{scen}: platoons of {ctrl}, demand x{demand:g}, seed {seed}"
    written = [figs.platoons_over_time(logs, title, out / "figures" / f"{scen}__platoons.png")]
    share = min(by_share, key=lambda s: abs(s - 0.5))
    run = by_share[share]
    fcd = run_fcd(run.run_dir, run.record)
    if fcd is None:
        log.warning("%s: no time-space diagram: the run has no FCD (sumo.fcd: all)", scen)
        return written
    frame = fcd_on_road(fcd, route_road(run.record, bases)).frame
    title = f"{scen}: {ctrl}, CAV share {share:g}, demand x{demand:g}, seed {seed}"
    path = out / "figures" / f"{scen}__time_space.png"
    written.append(figs.time_space_by_platoon(frame, logs[share], title, path))
    return written


def route_road(record: dict, bases: Sequence[Path]) -> Road:
    """The road along the run's ``sumo.route`` (its route files' definition)."""
    files = run_files(record, bases)
    route = (record["config"]["scenario"]["sumo"] or {}).get("route", "platoon_route")
    demand = Demand()
    for path in files.config.inputs:
        read_demand(path, demand, "sumocfg")
    edges = demand.routes[route][0]
    return road_along(files.net, edges, key=f"run {record.get('run_id')}: sumo.route")


def penetration_markdown(table: pd.DataFrame, drag: DragModel) -> str:
    """``penetration.md``: per scenario and demand, each controller's KPIs against the share."""
    lines = [
        "# Penetration study: KPIs against the CAV share",
        "",
        "Mean ± half-width of the 95% confidence interval (Student's t) over the seeds that "
        "ended ok or in a collision; share 0 is the reference run (no CAV, SUMO alone). "
        "Traffic KPIs over the measurement window (control start to the run's end), every "
        "vehicle in it, from SUMO's edgeData: time loss and CO2 (SUMO's emission model, HBEFA) "
        "per vehicle-km, mean speed, and the section flow on the last kpi edge; `vs ref`: the "
        "paired difference against the reference run of the same seed (mean ± 95% CI over "
        "the seeds with both). CAV wheel energy: the step log's speeds and "
        f"accelerations, m {drag.mass_kg:g} kg, c_r {drag.rolling_resistance:g}, c_d "
        f"{drag.drag_coefficient:g}, A {drag.frontal_area_m2:g} m^2, with the air-drag "
        f"reduction of the platoon position (leader {drag.leader_reduction:g}, followers "
        f"{', '.join(f'{r:g}' for r in drag.follower_reductions)}); saved: against the same "
        "CAVs without it. Runs: ok or collision / all; formed: runs with at least one platoon.",
    ]
    for (scen, demand), group in table.groupby(["scenario", "demand"], sort=False):
        lines += ["", f"## {scen}, demand x{demand:g}", ""]
        frame = pd.DataFrame(
            {
                "controller": group["controller"],
                "share": group["share"],
                "runs": [f"{n}/{r}" for n, r in zip(group["n"], group["runs"], strict=True)],
                "collision runs": group["collision_runs"],
                "formed": group["formed_runs"],
                **{KPIS[k]: _with_ci(group, k) for k in TABLE_KPIS},
                **{f"{KPIS[k]} vs ref": _with_ci(group, f"{k}_vs_ref") for k in VS_REF},
                "near-miss steps": group["near_miss_steps"].map(md_value),
            }
        )
        lines += md_table(frame)
    return "\n".join(lines) + "\n"


def _with_ci(group: pd.DataFrame, kpi: str) -> list[str]:
    return [
        md_value(m) if math.isnan(h) else f"{md_value(m)} ± {md_value(h)}"
        for m, h in zip(group[kpi], group[f"{kpi}_ci"], strict=True)
    ]
