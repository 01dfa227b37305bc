"""The numbers of a penetration study (CAV traffic at a share of the demand): one row per run, and
each KPI against the share with its 95% confidence interval over seeds.

A run is a CAV-traffic run (:mod:`perl_sumo.experiments.cav_run`): its record's ``traffic``
(the measurement window's KPIs of every vehicle from SUMO's edgeData, from control start,
``sumo.depart_s``, to the run's end: :func:`perl_sumo.analysis.traffic_window.window_kpis`; the
``kpi_edges``' edgeData over the same window), its metrics
(collisions, near misses, platoons formed) and its step log (one row per CAV and step,
``platoon_id``, ``role``). :func:`run_row` reads one run; :func:`share_table` groups the rows by
scenario, demand, controller and share, with each traffic KPI's paired difference against the
reference run of the same seed (:data:`PAIRED`: the background traffic draws the same random
numbers in both). The reference run (no CAV: share 0, controller ``reference``) is the share-0
point of every controller. Tripinfo's trips are not used: the vehicles that arrive within a run
departed mostly before control started, so their travel times are blind to the CAVs.

Energy with the air-drag reduction of a platoon position (SUMO does not model it; its emission
model, HBEFA, sees only speed and acceleration): every CAV's tractive energy at the wheels,
``E = sum max(0, m a v + m g c_r v + rho/2 c_d A (1 - r) v^3) dt``, with ``r`` the air-drag
reduction of its position in its platoon (:class:`DragModel`: the leader of a platoon of two or
more, the first, second and later followers; joining, leaving and free CAVs 0), beside the
same sum with ``r = 0``; their difference is the saving the platoon's slipstream gives.

The default factors are measured ones, for passenger cars at the 20 m spacing the CAV
scenarios drive at: 0, 2, 6 and 7 % for the first to fourth car of a platoon (wind-tunnel data
of Zabat et al., "The aerodynamic performance of platoons: a final report", California PATH,
1995, read at 20 m from its curves in "Study of the platooning fuel efficiency under ETSI
ITS-G5 communications" and quoted in SUMO's issue #11601). c_d 0.35 and A 2.6 m^2
are SUMO's Energy model defaults. For close platoons give your own (:func:`run_row`'s
``drag``): PlaFoSim, after Bruneau et al. 2017, uses 12 % (leader), 27 % (middle) and 23 %
(last) for 5 m cars at 5 m gaps.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from perl_sumo.records.schema import STEPS

SHARE = "sumo.cavs.share"
DEMAND = "sumo.demand_scale"
REFERENCE = "reference"
GRAVITY_MPS2 = 9.81
"""Standard gravity [m/s^2]."""
PLATOON_ROLES = ("leader", "follower")
"""The roles of a CAV in a platoon (not joining, leaving or free)."""

KPIS = {
    "time_loss_s_per_km": "time loss per vehicle-km [s/km]",
    "mean_speed_mps": "mean speed [m/s]",
    "section_flow_veh_per_h": "section flow [veh/h]",
    "co2_g_per_km": "CO2 per vehicle-km [g/km]",
    "energy_kj_per_km": "CAV wheel energy [kJ/km]",
    "drag_saving_pct": "CAV energy saved by air drag [%]",
    "platoon_time_share": "share of CAV time in a platoon",
    "platoons_formed": "platoons formed",
    "collisions": "collisions (SUMO)",
    "near_miss_steps": "near-miss steps",
}
"""The KPIs of :func:`share_table` and their labels (the first four over the measurement
window, every vehicle in it)."""
PAIRED = ("time_loss_s_per_km", "mean_speed_mps", "section_flow_veh_per_h", "co2_g_per_km")
"""The traffic KPIs of :func:`share_table`'s paired differences against the reference run of
the same scenario, demand and seed (``<kpi>_vs_ref``, ``<kpi>_vs_ref_ci``, ``n_vs_ref``)."""


@dataclass(frozen=True)
class DragModel:
    """A CAV's longitudinal resistance and the air-drag reduction of its platoon position."""

    mass_kg: float = 1500.0
    """Vehicle mass [kg]."""
    rolling_resistance: float = 0.01
    """Rolling resistance coefficient c_r [-]."""
    drag_coefficient: float = 0.35
    """Air-drag coefficient c_d of a vehicle driving alone [-] (SUMO's Energy model's)."""
    frontal_area_m2: float = 2.6
    """Frontal area A [m^2] (SUMO's Energy model's)."""
    air_density_kgpm3: float = 1.2
    """Air density rho [kg/m^3]."""
    leader_reduction: float = 0.0
    """Air-drag reduction of a platoon's leader (the follower's wake behind it) [-]; 0 at 20 m
    spacing (module docstring)."""
    follower_reductions: tuple[float, ...] = (0.02, 0.06, 0.07)
    """Air-drag reduction of the first, second, ... follower; the last holds for those behind
    [-]; 2, 6, 7 % at 20 m spacing (module docstring)."""

    def __post_init__(self) -> None:
        for key in ("mass_kg", "drag_coefficient", "frontal_area_m2", "air_density_kgpm3"):
            if not getattr(self, key) > 0:
                raise ValueError(f"DragModel.{key} must be > 0, got {getattr(self, key)}")
        if not self.rolling_resistance >= 0:
            raise ValueError(
                f"DragModel.rolling_resistance must be >= 0, got {self.rolling_resistance}"
            )
        if not self.follower_reductions:
            raise ValueError("DragModel.follower_reductions: give at least one factor")
        for r in (self.leader_reduction, *self.follower_reductions):
            if not 0 <= r < 1:
                raise ValueError(f"DragModel: a reduction must be within [0, 1), got {r}")

    def reduction(self, position: np.ndarray) -> np.ndarray:
        """The reduction at platoon ``position`` (-1 not in a platoon, 0 leader, i follower i)."""
        position = np.asarray(position, int)
        table = np.array([0.0, self.leader_reduction, *self.follower_reductions])
        return table[np.clip(position + 1, 0, len(table) - 1)]

    def energy_j(self, v: np.ndarray, a: np.ndarray, r: np.ndarray, dt_s: float) -> float:
        """The tractive energy at the wheels of speeds ``v`` [m/s], accelerations ``a``
        [m/s^2] and reductions ``r`` over steps of ``dt_s`` [J]; braking recovers nothing."""
        m = self.mass_kg
        drag = 0.5 * self.air_density_kgpm3 * self.drag_coefficient * self.frontal_area_m2
        power = m * a * v + m * GRAVITY_MPS2 * self.rolling_resistance * v + drag * (1 - r) * v**3
        return float(np.clip(power, 0.0, None).sum() * dt_s)


def is_cav_record(record: Mapping[str, Any]) -> bool:
    """Whether a saved run is CAV traffic (its scenario has ``sumo.cavs``)."""
    sumo = (record.get("config") or {}).get("scenario", {}).get("sumo") or {}
    return bool(sumo.get("cavs"))


def platoon_positions(steps: pd.DataFrame) -> np.ndarray:
    """Each row's position in its platoon: -1 (joining, leaving, free), 0 the leader, i the
    i-th follower (by the platoon's coordinate ``p_m``, front first) of a platoon of two or
    more in that step."""
    out = np.full(len(steps), -1, dtype=int)
    member = steps["role"].isin(PLATOON_ROLES).to_numpy() & (steps["platoon_id"] != "").to_numpy()
    if not member.any():
        return out
    part = steps.loc[member, ["time_s", "platoon_id", "p_m"]]
    rank = part.groupby(["time_s", "platoon_id"], sort=False)["p_m"].rank(
        ascending=False, method="first"
    )
    size = part.groupby(["time_s", "platoon_id"], sort=False)["p_m"].transform("size")
    pos = (rank.to_numpy() - 1).astype(int)
    pos[size.to_numpy() < 2] = -1
    out[np.flatnonzero(member)] = pos
    return out


def section_flow(traffic: Mapping[str, Any], edge: str) -> float:
    """SUMO's edgeData ``flow`` of ``edge`` (the scenario's last ``kpi_edges`` edge) [veh/h]
    over the record's edge interval (the measurement window); NaN where it was not written."""
    for row in traffic.get("edges") or []:
        if row.get("edge") == edge and row.get("flow_veh_per_h") is not None:
            return float(row["flow_veh_per_h"])
    return math.nan


def run_row(run_dir: Path, record: Mapping[str, Any], drag: DragModel | None = None) -> dict:
    """One run's identity and KPIs (module doc): the measurement window's time loss per
    vehicle-km, mean speed and CO2 per vehicle-km of every vehicle, the section flow, the CAVs'
    energy with and without the air-drag reduction, platoons. A record without a window (made
    before it existed) gives NaN for those."""
    drag = drag or DragModel()
    params = record.get("params") or {}
    traffic = record.get("traffic") or {}
    window = traffic.get("window") or {}
    metrics = record.get("metrics") or {}
    km = float(window.get("distance_km", math.nan) or math.nan)
    row = {
        "scenario": record["scenario"],
        "controller": record["controller"],
        "error": record["error"],
        "seed": int(record["seed"]),
        "demand": float(params.get(DEMAND, 1.0)),
        "share": float(params.get(SHARE, math.nan)),
        "status": str(record["status"]),
        "time_loss_s_per_km": float(window.get("time_loss_s", math.nan)) / km,
        "mean_speed_mps": float(window.get("mean_speed_mps", math.nan)),
        "section_flow_veh_per_h": section_flow(traffic, _last_kpi_edge(record)),
        "co2_g_per_km": float(window.get("co2_g", math.nan)) / km,
        "window_time_loss_s": float(window.get("time_loss_s", math.nan)),
        "window_vehicle_km": km,
    }
    for key in ("collisions", "cav_collisions", "background_collisions", "near_miss_steps"):
        row[key] = float(metrics.get(key, math.nan))
    row["platoons_formed"] = float(metrics.get("platoons_formed", math.nan))
    row["mean_platoon_size"] = float(metrics.get("mean_platoon_size", math.nan))
    row |= _step_numbers(Path(run_dir) / STEPS, drag)
    return row


def _last_kpi_edge(record: Mapping[str, Any]) -> str:
    sumo = (record.get("config") or {}).get("scenario", {}).get("sumo") or {}
    edges = sumo.get("kpi_edges") or []
    return str(edges[-1]) if edges else ""


def _step_numbers(path: Path, drag: DragModel) -> dict[str, float]:
    """The CAVs' energy (with and without the reduction) and time in a platoon, from the log."""
    nan = math.nan
    empty = {"cavs": 0.0, "energy_kj_per_km": nan, "energy_kj_per_km_no_reduction": nan}
    empty |= {"drag_saving_pct": nan, "platoon_time_share": nan}
    if not path.is_file():
        return empty
    steps = pd.read_parquet(
        path, columns=["time_s", "vehicle_id", "platoon_id", "role", "p_m", "v_mps", "a_mps2"]
    )
    if steps.empty:
        return empty
    times = np.unique(steps["time_s"].to_numpy())
    dt = float(np.median(np.diff(times))) if len(times) > 1 else nan
    v = steps["v_mps"].to_numpy(float)
    a = np.nan_to_num(steps["a_mps2"].to_numpy(float))
    pos = platoon_positions(steps)
    cavs = float(steps["vehicle_id"].nunique())
    km = float(v.sum() * dt) / 1e3  # the CAVs' distance in the log
    with_r = drag.energy_j(v, a, drag.reduction(pos), dt)
    alone = drag.energy_j(v, a, np.zeros(len(v)), dt)
    return {
        "cavs": cavs,
        "energy_kj_per_km": with_r / km / 1e3 if km > 0 else nan,
        "energy_kj_per_km_no_reduction": alone / km / 1e3 if km > 0 else nan,
        "drag_saving_pct": 100.0 * (alone - with_r) / alone if alone > 0 else nan,
        "platoon_time_share": float((pos >= 0).mean()),
    }


def ci95(values: Iterable[float]) -> tuple[float, float, int]:
    """Mean, half-width of the 95% confidence interval (Student's t over the values) and the
    number of values, NaN left out; the half-width is NaN for fewer than two."""
    x = np.array([v for v in values if not math.isnan(v)], float)
    n = len(x)
    if n == 0:
        return math.nan, math.nan, 0
    if n == 1:
        return float(x[0]), math.nan, 1
    half = float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return float(x.mean()), half, n


def share_table(rows: pd.DataFrame) -> pd.DataFrame:
    """Per scenario, demand, controller and share: every KPI of :data:`KPIS` as mean, 95% CI
    half-width (``<kpi>_ci``) and seeds (``n``) over the runs that ended ``ok`` or
    ``collision`` (a collision is counted, its run's KPIs kept); ``runs`` and ``collision_runs``
    over all; for :data:`PAIRED`, the mean and 95% CI of the run minus the reference run of the
    same seed over the seeds that have both (``n_vs_ref``; 0 at share 0). The reference runs
    (share 0) are the share-0 row of every controller."""
    if rows.empty:
        return pd.DataFrame()
    refs = rows[rows["controller"] == REFERENCE]
    out = []
    controllers = [c for c in dict.fromkeys(rows["controller"]) if c != REFERENCE]
    for (scen, demand), group in rows.groupby(["scenario", "demand"], sort=True):
        ref = refs[(refs["scenario"] == scen) & (refs["demand"] == demand)]
        for ctrl in controllers:
            own = group[group["controller"] == ctrl]
            for share, runs in pd.concat([ref.assign(share=0.0), own]).groupby("share"):
                used = runs[runs["status"].isin(("ok", "collision"))]
                entry: dict[str, Any] = {
                    "scenario": scen,
                    "demand": demand,
                    "controller": ctrl,
                    "share": share,
                    "runs": len(runs),
                    "collision_runs": int((runs["status"] == "collision").sum()),
                    "formed_runs": int((runs["platoons_formed"] > 0).sum()),
                }
                entry["n"] = len(used)
                for kpi in KPIS:
                    mean, half, _ = ci95(used[kpi])
                    entry[kpi], entry[f"{kpi}_ci"] = mean, half
                entry |= _paired(used, ref)
                out.append(entry)
    return pd.DataFrame(out)


def _paired(runs: pd.DataFrame, ref: pd.DataFrame) -> dict[str, float]:
    """:data:`PAIRED`'s differences of ``runs`` against the reference runs ``ref`` of the same
    seed (:func:`share_table`)."""
    base = ref[ref["status"] == "ok"].set_index("seed")
    own = runs[runs["controller"] != REFERENCE].set_index("seed")
    seeds = own.index.intersection(base.index)
    out: dict[str, float] = {"n_vs_ref": float(len(seeds))}
    for kpi in PAIRED:
        diff = own.loc[seeds, kpi] - base.loc[seeds, kpi] if len(seeds) else []
        mean, half, _ = ci95(diff)
        out[f"{kpi}_vs_ref"], out[f"{kpi}_vs_ref_ci"] = mean, half
    return out
