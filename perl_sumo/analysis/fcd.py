"""SUMO's FCD output placed on the road along the leader's route (:mod:`perl_sumo.analysis.road`).

Every ``<vehicle>`` record of the FCD output (``fcd.xml``, or gzipped under any name, or SUMO's
native Parquet ``fcd.parquet``: one row per vehicle and step) on a lane of
a route edge, or on an internal lane between two consecutive route edges, gets the road position
``start of its lane + pos`` (:meth:`~perl_sumo.analysis.road.Road.road_pos`); records elsewhere
are left out and counted. The file is streamed one ``<timestep>`` at a time
(:func:`perl_sumo.sim.sumo.files.iter_top`), so only the kept records are held in memory.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from perl_sumo.analysis.road import Road
from perl_sumo.errors import ConfigError
from perl_sumo.sim.sumo.files import iter_top, tag_name

TIME_TOL_S = 1e-9
"""A time step within this of the window's ends belongs to the window [s]."""

COLUMNS = ("sumo_time_s", "vehicle_id", "lane", "pos_m", "road_pos_m", "speed_mps")
"""Columns of :attr:`FcdOnRoad.frame`."""


@dataclass(frozen=True)
class FcdOnRoad:
    """The FCD records on the road, and what was left out."""

    frame: pd.DataFrame
    """One row per kept record, :data:`COLUMNS`, in file order."""
    vehicles: int
    """Vehicles with a record in the time window (kept or not)."""
    off_route_records: int
    """Records in the time window on a lane off the route (left out)."""
    off_route_vehicles: int
    """Vehicles with no record on the route in the time window."""


def _number(value: str | None, what: str) -> float:
    try:
        x = float(value if value is not None else "nan")
    except ValueError:
        x = math.nan
    if math.isnan(x):
        raise ConfigError(f"{what}: '{value}' is not a number")
    return x


def fcd_on_road(
    path: Path | str,
    road: Road,
    t_from_s: float = -math.inf,
    t_to_s: float = math.inf,
    exclude: Collection[str] = (),
    key: str = "fcd",
) -> FcdOnRoad:
    """The records of the FCD output ``path`` from ``t_from_s`` to ``t_to_s`` (SUMO time, both
    included) on ``road``, the vehicles of ``exclude`` left out (not counted either).
    ConfigError ``"<key>: ..."`` if the file is missing, not XML, or a time or position is not a
    number."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{key}: file not found: {path}")
    if path.name.endswith(".parquet"):
        return _parquet_on_road(path, road, t_from_s, t_to_s, exclude, key)
    lanes = road.lane_starts_m
    times, ids, lane_ids, pos, speed = [], [], [], [], []
    seen: set[str] = set()
    on_road: set[str] = set()
    off = 0
    for step in iter_top(path, key):
        if tag_name(step) != "timestep":
            continue
        t = _number(step.get("time"), f"{key}: {path}: timestep time")
        if t < t_from_s - TIME_TOL_S:
            continue
        if t > t_to_s + TIME_TOL_S:
            break
        for veh in step:
            vid = veh.get("id", "")
            if tag_name(veh) != "vehicle" or vid in exclude:
                continue
            seen.add(vid)
            lane = veh.get("lane", "")
            start = lanes.get(lane)
            if start is None:
                off += 1
                continue
            on_road.add(vid)
            times.append(t)
            ids.append(vid)
            lane_ids.append(lane)
            pos.append(_number(veh.get("pos"), f"{key}: {path}: vehicle '{vid}' pos"))
            speed.append(float(veh.get("speed", "nan")))
    p = np.asarray(pos, float)
    starts = np.array([lanes[lane] for lane in lane_ids], float)
    frame = pd.DataFrame(
        {
            "sumo_time_s": np.asarray(times, float),
            "vehicle_id": pd.Categorical(ids),
            "lane": pd.Categorical(lane_ids),
            "pos_m": p,
            "road_pos_m": starts + p,
            "speed_mps": np.asarray(speed, float),
        },
        columns=list(COLUMNS),
    )
    return FcdOnRoad(frame, len(seen), off, len(seen - on_road))


PARQUET_COLUMNS = ("timestep_time", "vehicle_id", "vehicle_lane", "vehicle_pos", "vehicle_speed")
"""The columns of SUMO's Parquet FCD read here: one row per vehicle and step (a step without a
vehicle is a row with a null ``vehicle_id``; a file without any vehicle has ``timestep_time``
alone). SUMO stores positions and speeds as float32 (~1e-4 m at 2 km), finer than the XML
output's default two decimals."""


def _parquet_on_road(
    path: Path, road: Road, t_from_s: float, t_to_s: float, exclude: Collection[str], key: str
) -> FcdOnRoad:
    """:func:`fcd_on_road` for SUMO's Parquet FCD (``--fcd-output fcd.parquet``): the same
    frame and counts as from the XML output of the same run."""
    try:
        names = set(pq.read_schema(path).names)
        if "timestep_time" not in names:
            raise KeyError("timestep_time")
        window = [("timestep_time", ">=", t_from_s - TIME_TOL_S)]
        window.append(("timestep_time", "<=", t_to_s + TIME_TOL_S))
        columns = [c for c in PARQUET_COLUMNS if c in names]
        table = pq.read_table(path, columns=columns, filters=window).to_pandas()
    except (OSError, KeyError, pa.ArrowException) as exc:
        raise ConfigError(f"{key}: {path} is not SUMO's Parquet FCD ({exc})") from None
    if not set(PARQUET_COLUMNS) <= names:  # no vehicle in the whole output
        return FcdOnRoad(pd.DataFrame({c: [] for c in COLUMNS}), 0, 0, 0)
    ids = table["vehicle_id"]
    rows = table[(ids.notna() & ~ids.isin(list(exclude))).to_numpy()]
    starts = rows["vehicle_lane"].map(road.lane_starts_m).to_numpy(float)
    on = ~np.isnan(starts)
    kept = rows[on]
    p = kept["vehicle_pos"].to_numpy(float)
    frame = pd.DataFrame(
        {
            "sumo_time_s": kept["timestep_time"].to_numpy(float),
            "vehicle_id": pd.Categorical(kept["vehicle_id"].astype(str)),
            "lane": pd.Categorical(kept["vehicle_lane"].astype(str)),
            "pos_m": p,
            "road_pos_m": starts[on] + p,
            "speed_mps": kept["vehicle_speed"].to_numpy(float),
        },
        columns=list(COLUMNS),
    )
    seen = set(rows["vehicle_id"])
    return FcdOnRoad(frame, len(seen), int((~on).sum()), len(seen - set(kept["vehicle_id"])))


def run_fcd(run_dir: Path, record: dict) -> Path | None:
    """The FCD output of a saved run (its record's ``outputs.fcd``, else ``fcd.xml``,
    ``fcd.xml.gz`` or ``fcd.parquet`` in ``run_dir``); ``None`` if it has none."""
    named = (record.get("outputs") or {}).get("fcd")
    for name in ([named] if named else []) + ["fcd.xml", "fcd.xml.gz", "fcd.parquet"]:
        if (Path(run_dir) / name).is_file():
            return Path(run_dir) / name
    return None
