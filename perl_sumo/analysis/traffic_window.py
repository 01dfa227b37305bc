"""A run's traffic KPIs over the measurement window, and its record's ``traffic``.

The window starts at the first interval boundary of SUMO's every-edge edgeData at or after
control start (:func:`measurement_window`), so the warm-up is left out; every KPI inside it is a
sum of SUMO's own per-edge, per-interval numbers (:func:`window_kpis`). Units as in
:mod:`perl_sumo.analysis.traffic`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import pandas as pd
import sumolib

from perl_sumo.analysis.traffic import mean_data_table, number, trip_kpis, trip_table
from perl_sumo.errors import ConfigError

WINDOW_TOLERANCE_S = 1e-6
"""An interval bound this close to the window's bound is on it [s] (SUMO writes times with
2 decimals)."""


def measurement_window(
    intervals: pd.DataFrame, start_s: float, length_s: float | None
) -> tuple[float, float]:
    """The measurement window on the intervals' grid (``begin_s``, ``end_s`` columns): from the
    first interval that begins at or after ``start_s`` (control start) to the last one that
    ends by ``start_s`` + ``length_s`` (None: the last interval written, the run's end)."""
    begins = intervals["begin_s"].to_numpy(float)
    ends = intervals["end_s"].to_numpy(float)
    after = begins[begins >= start_s - WINDOW_TOLERANCE_S]
    if not after.size:
        raise ConfigError(f"no edgeData interval begins at or after {start_s:g} s")
    begin = float(after.min())
    limit = math.inf if length_s is None else start_s + length_s + WINDOW_TOLERANCE_S
    inside = ends[(begins >= begin - WINDOW_TOLERANCE_S) & (ends <= limit)]
    if not inside.size:
        raise ConfigError(f"no whole edgeData interval in the window from {begin:g} s")
    return begin, float(inside.max())


def _in_window(table: pd.DataFrame, window: tuple[float, float]) -> pd.DataFrame:
    begin, end = window
    keep = (table["begin_s"] >= begin - WINDOW_TOLERANCE_S) & (
        table["end_s"] <= end + WINDOW_TOLERANCE_S
    )
    return table[keep]


def window_kpis(
    netdata: Path,
    window: tuple[float, float],
    netemissions: Path | None = None,
    sections: Iterable[str] = (),
) -> dict[str, float]:
    """Network KPIs of the measurement window ``window`` [s, SUMO time] (a union of the
    intervals of SUMO's every-edge edgeData ``netdata`` and emissions edgeData
    ``netemissions``): every vehicle on the road in it counts, for the time it spent inside,
    arrived or not. ``time_spent_s``: vehicle-seconds (``sampledSeconds`` summed);
    ``time_loss_s``: their time loss (``timeLoss`` summed); ``distance_km``: distance driven
    (speed x sampledSeconds summed: SUMO's ``speed`` is distance over sampledSeconds);
    ``mean_speed_mps``: distance over time spent; ``co2_g``, ``fuel_g``: ``CO2_abs``,
    ``fuel_abs`` summed (NaN without ``netemissions``); per section edge ``e`` of ``sections``,
    ``flow_<e>_veh_per_h``: the vehicles that left ``e`` downstream or ended their trip on it
    (``left`` + ``arrived``), per hour of the window [veh/h]; plus ``begin_s``, ``end_s``."""
    begin, end = window
    data = _in_window(mean_data_table(netdata), window)
    sampled = data["sampled_s"].fillna(0.0)
    distance_m = float((data["speed_mps"].fillna(0.0) * sampled).sum())
    spent = float(sampled.sum())
    out = {
        "begin_s": begin,
        "end_s": end,
        "time_spent_s": spent,
        "time_loss_s": float(data["time_loss_s"].fillna(0.0).sum()),
        "distance_km": distance_m / 1000.0,
        "mean_speed_mps": distance_m / spent if spent > 0 else math.nan,
        "co2_g": math.nan,
        "fuel_g": math.nan,
    }
    if netemissions is not None:
        emis = _in_window(emission_table(netemissions), window)
        out["co2_g"] = float(emis["co2_g"].sum())
        out["fuel_g"] = float(emis["fuel_g"].sum())
    span_h = (end - begin) / 3600.0
    for edge in sections:
        rows = data[data["edge"] == edge]
        passed = float(rows["left"].fillna(0.0).sum() + rows["arrived"].fillna(0.0).sum())
        out[f"flow_{edge}_veh_per_h"] = passed / span_h if span_h > 0 else math.nan
    return out


def emission_table(path: Path) -> pd.DataFrame:
    """SUMO's emissions edgeData as one row per interval and edge: ``begin_s``, ``end_s``,
    ``edge``, ``co2_g`` and ``fuel_g`` (``CO2_abs``, ``fuel_abs``: mg in SUMO)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such emissions edgeData file")
    rows = []
    for interval in sumolib.xml.parse(str(path), "interval"):
        span = {"begin_s": float(interval.begin), "end_s": float(interval.end)}
        for edge in interval.edge or []:
            row = span | {"edge": edge.id}
            row["co2_g"] = number(edge.getAttributeSecure("CO2_abs")) * 1e-3
            row["fuel_g"] = number(edge.getAttributeSecure("fuel_abs")) * 1e-3
            rows.append(row)
    return pd.DataFrame(rows, columns=["begin_s", "end_s", "edge", "co2_g", "fuel_g"])


def edge_window_rows(edgedata: Path, window: tuple[float, float]) -> list[dict]:
    """Per edge of an edgeData file, its traffic over the window: ``sampled_s``, ``time_loss_s``,
    ``entered``, ``left`` (sums over the window's intervals), ``speed_mps`` (distance over
    sampledSeconds), ``density_veh_per_km`` and ``flow_veh_per_h`` (SUMO's per-interval values
    averaged over the window, weighted by the intervals' lengths)."""
    data = _in_window(mean_data_table(edgedata), window)
    rows = []
    for edge, group in data.groupby("edge", sort=False):
        length = group["end_s"] - group["begin_s"]
        sampled = group["sampled_s"].fillna(0.0)
        spent = float(sampled.sum())
        dist = float((group["speed_mps"].fillna(0.0) * sampled).sum())
        total = float(length.sum())

        rows.append(
            {
                "edge": edge,
                "begin_s": window[0],
                "end_s": window[1],
                "sampled_s": spent,
                "time_loss_s": float(group["time_loss_s"].fillna(0.0).sum()),
                "entered": float(group["entered"].fillna(0.0).sum()),
                "left": float(group["left"].fillna(0.0).sum()),
                "speed_mps": dist / spent if spent > 0 else math.nan,
                "density_veh_per_km": _weighted(group, "density_veh_per_km", length, total),
                "flow_veh_per_h": _weighted(group, "flow_veh_per_h", length, total),
            }
        )
    return rows


def _weighted(group: pd.DataFrame, col: str, length: pd.Series, total: float) -> float:
    return float((group[col].fillna(0.0) * length).sum() / total) if total else math.nan


def collision_pairs(collisions: Path) -> list[tuple[float, str, str]]:
    """SUMO's collision output as ``(time, collider, victim)`` triples."""
    path = Path(collisions)
    if not path.is_file():
        raise ConfigError(f"{path}: no such collision file")
    return [
        (float(c.time), str(c.collider), str(c.victim))
        for c in sumolib.xml.parse(str(path), "collision")
    ]


def window_trip_ids(table: pd.DataFrame, begin_s: float) -> list[str]:
    """The tripinfo records of a window from ``begin_s``: the vehicles that departed at or after
    it and those still driving at the end (SUMO's unfinished trips)."""
    keep = (table["depart_s"] >= begin_s - WINDOW_TOLERANCE_S) | ~table["finished"]
    return [str(i) for i in table.index[keep]]


def traffic_summary(
    folder: Path,
    outputs: dict,
    platoon_ids: list[str],
    control_start_s: float | None = None,
    window_length_s: float | None = None,
    sections: Iterable[str] = (),
) -> dict:
    """The record's ``traffic``: :func:`trip_kpis` of ``all`` vehicles and of the ``platoon``
    (its SUMO ids; left out when unknown or without tripinfo); with the every-edge edgeData
    (``netdata``) and a ``control_start_s``, the measurement ``window``
    (:func:`measurement_window`, :func:`window_kpis` with the ``sections``' flows),
    ``window_trips`` (:func:`trip_kpis` of :func:`window_trip_ids`) and ``platoon_in_window``
    (how many of the platoon's vehicles are among those trips; a ``warnings`` entry when not
    all); ``edges``, the ``kpi_edges``' edgeData over the window (:func:`edge_window_rows`;
    the whole run without a window); ``background_collisions``, SUMO's collisions between two
    vehicles of neither the platoon (from ``collisions``). A file SUMO did not finish gives
    ``error`` instead of a failed run."""
    out: dict = {}
    try:
        tripinfo = folder / outputs["tripinfo"]
        table = trip_table(tripinfo)
        out["all"] = trip_kpis(tripinfo).as_dict()
        if platoon_ids:
            out["platoon"] = trip_kpis(tripinfo, platoon_ids).as_dict()
        window: tuple[float, float] | None = None
        if "netdata" in outputs and control_start_s is not None:
            netdata = folder / outputs["netdata"]
            window = measurement_window(
                mean_data_table(netdata), float(control_start_s), window_length_s
            )
            emissions = folder / outputs["netemissions"] if "netemissions" in outputs else None
            out["window"] = window_kpis(netdata, window, emissions, sections)
            ids = window_trip_ids(table, window[0])
            if ids:
                out["window_trips"] = trip_kpis(tripinfo, ids).as_dict()
            measured = sum(vid in ids for vid in platoon_ids)
            out["platoon_in_window"] = measured
            if platoon_ids and measured < len(platoon_ids):
                out.setdefault("warnings", []).append(
                    f"{len(platoon_ids) - measured} of the platoon's {len(platoon_ids)} "
                    f"vehicles are not among the window's trips (departed before "
                    f"{window[0]:g} s and arrived by the end); the window's edgeData counts them"
                )
        if "edgedata" in outputs:
            path = folder / outputs["edgedata"]
            if window is None:
                out["edges"] = mean_data_table(path).to_dict(orient="records")
            else:
                out["edges"] = edge_window_rows(path, window)
        if "collisions" in outputs:
            platoon = set(platoon_ids)
            pairs = collision_pairs(folder / outputs["collisions"])
            out["background_collisions"] = sum(
                c not in platoon and v not in platoon for _, c, v in pairs
            )
    except Exception as exc:  # the run's numbers stand; the KPIs say why they are missing
        out["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0]
    return out
