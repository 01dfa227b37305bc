"""Traffic-level KPIs of a run, read from SUMO's own tripinfo and edge/lane data outputs.

Nothing here re-computes what SUMO measured: travel time is tripinfo's ``duration``, delay its
``timeLoss``, emissions its ``<emissions>`` (the emissions device), flow, speed and density the
edgeData's; this module selects, sums, averages and converts units. The files are those
requested by :mod:`perl_sumo.sim.sumo.traffic_outputs`; every function is a pure function of
files (read with :func:`sumolib.xml.parse`). :func:`reference_differences` compares runs with
their no-platoon reference run; the measurement window and a run record's ``traffic`` are
:mod:`perl_sumo.analysis.traffic_window`'s.

Units: times [s], distances [m] (``distance_km`` [km]), CO2 and fuel [g] (SUMO writes mg; fuel
as mass, SUMO's default since 1.14, not with ``--emissions.volumetric-fuel``), electricity [Wh],
throughput and flow [veh/h], density [veh/km], speed [m/s].
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import pandas as pd
import sumolib
from scipy import stats

from perl_sumo.errors import ConfigError

TRIP_COLUMNS = {
    "depart": "depart_s",
    "arrival": "arrival_s",
    "duration": "travel_time_s",
    "timeLoss": "time_loss_s",
    "waitingTime": "waiting_time_s",
    "waitingCount": "stops",
    "routeLength": "route_length_m",
    "departDelay": "depart_delay_s",
}
"""tripinfo attributes read, and their column names in :func:`trip_table`."""

EMISSION_COLUMNS = {
    "CO2_abs": ("co2_g", 1e-3),
    "fuel_abs": ("fuel_g", 1e-3),
    "electricity_abs": ("electricity_wh", 1.0),
}
"""``<emissions>`` attributes read: column name and the factor from SUMO's unit (mg, Wh)."""

MEAN_DATA_COLUMNS = {
    "flow": "flow_veh_per_h",
    "speed": "speed_mps",
    "density": "density_veh_per_km",
    "laneDensity": "lane_density_veh_per_km",
    "occupancy": "occupancy_pct",
    "traveltime": "travel_time_s",
    "timeLoss": "time_loss_s",
    "waitingTime": "waiting_time_s",
    "sampledSeconds": "sampled_s",
    "entered": "entered",
    "left": "left",
    "departed": "departed",
    "arrived": "arrived",
}
"""edgeData / laneData attributes read, and their column names in :func:`mean_data_table`.
SUMO's ``flow`` is the distance driven on the edge over its length, per hour; attributes
SUMO leaves out (e.g. ``speed`` on an edge nobody used) are NaN."""


@dataclass(frozen=True)
class TripKPIs:
    """Trip KPIs of a set of vehicles, from SUMO's tripinfo output."""

    vehicles: int
    """Vehicles with a tripinfo record: those that departed (arrived or still driving)."""
    arrived: int
    """Vehicles that reached the end of their route."""
    mean_travel_time_s: float
    """Mean travel time (tripinfo ``duration``) of the arrived vehicles [s]; NaN if none."""
    mean_time_loss_s: float
    """Mean time loss (delay against the desired speed, ``timeLoss``) of the arrived [s]."""
    total_time_loss_s: float
    """Time loss summed over all vehicles, the unfinished ones up to the end [s]."""
    mean_waiting_time_s: float
    """Mean time spent standing (``waitingTime``) of the arrived vehicles [s]."""
    throughput_veh_per_h: float
    """Vehicles arriving in the window, per hour of the window [veh/h]."""
    window_s: tuple[float, float]
    """The throughput's window [s, SUMO time]: as given (arrivals in ``[begin, end)``), else
    from the first departure to the last arrival (every arrival counted)."""
    distance_km: float
    """Distance driven by all vehicles (``routeLength``; unfinished: so far) [km]."""
    co2_g: float
    """CO2 emitted by all vehicles (unfinished: so far) [g]; NaN without the emissions device."""
    fuel_g: float
    """Fuel burnt by all vehicles [g]; NaN without the emissions device."""
    electricity_wh: float
    """Electricity used by all vehicles [Wh]; NaN without the emissions device."""

    def as_dict(self) -> dict[str, float]:
        """The numeric KPIs by field name (without ``window_s``)."""
        out = asdict(self)
        del out["window_s"]
        return out


def number(value: str | None) -> float:
    return math.nan if value is None or value == "" else float(value)


def trip_table(tripinfo: Path) -> pd.DataFrame:
    """One row per tripinfo record, indexed by SUMO vehicle id: ``vtype``, the columns of
    :data:`TRIP_COLUMNS` and :data:`EMISSION_COLUMNS` (NaN without the emissions device),
    ``finished`` (False for vehicles written by ``--tripinfo-output.write-unfinished``:
    ``arrival_s`` NaN, travel time and route length so far)."""
    path = Path(tripinfo)
    if not path.is_file():
        raise ConfigError(f"{path}: no such tripinfo file")
    rows, ids = [], []
    for trip in sumolib.xml.parse(str(path), "tripinfo"):
        row = {"vtype": trip.vType}
        row |= {col: number(trip.getAttributeSecure(attr)) for attr, col in TRIP_COLUMNS.items()}
        emissions = trip.emissions[0] if trip.hasChild("emissions") else None
        for attr, (col, factor) in EMISSION_COLUMNS.items():
            value = None if emissions is None else emissions.getAttributeSecure(attr)
            row[col] = number(value) * factor
        row["finished"] = row["arrival_s"] >= 0
        if not row["finished"]:
            row["arrival_s"] = math.nan
        rows.append(row)
        ids.append(trip.id)
    columns = ["vtype", *TRIP_COLUMNS.values(), *(c for c, _ in EMISSION_COLUMNS.values())]
    table = pd.DataFrame(rows, index=pd.Index(ids, name="id"), columns=[*columns, "finished"])
    return table.astype({"finished": bool})


def _select(table: pd.DataFrame, vehicle_ids: Iterable[str] | None, where: str) -> pd.DataFrame:
    if vehicle_ids is None:
        return table
    ids = list(vehicle_ids)
    missing = [vid for vid in ids if vid not in table.index]
    if missing:
        raise ConfigError(f"{where}: no tripinfo for vehicle(s) {', '.join(map(repr, missing))}")
    return table.loc[ids]


def trip_kpis(
    tripinfo: Path,
    vehicle_ids: Iterable[str] | None = None,
    window_s: tuple[float, float] | None = None,
) -> TripKPIs:
    """The :class:`TripKPIs` of ``vehicle_ids`` (all vehicles when None; e.g. the platoon's SUMO
    ids) in ``tripinfo``; throughput counts arrivals in ``[begin, end)`` of ``window_s``."""
    table = _select(trip_table(tripinfo), vehicle_ids, str(tripinfo))
    done = table[table["finished"]]
    if window_s is None:
        begin = float(table["depart_s"].min()) if len(table) else math.nan
        end = float(done["arrival_s"].max()) if len(done) else math.nan
    else:
        begin, end = map(float, window_s)
        if not end > begin:
            raise ConfigError(f"trip KPIs: window_s end ({end}) must be after begin ({begin})")
    span = end - begin
    if window_s is None:
        in_window = len(done)  # [first departure, last arrival]: every arrival counts
    else:
        in_window = int(((done["arrival_s"] >= begin) & (done["arrival_s"] < end)).sum())
    throughput = in_window / span * 3600.0 if span > 0 else math.nan

    def mean(col: str) -> float:
        return float(done[col].mean()) if len(done) else math.nan

    def total(col: str) -> float:
        values = table[col]
        return math.nan if values.isna().any() else float(values.sum())

    return TripKPIs(
        vehicles=len(table),
        arrived=len(done),
        mean_travel_time_s=mean("travel_time_s"),
        mean_time_loss_s=mean("time_loss_s"),
        total_time_loss_s=float(table["time_loss_s"].sum()),
        mean_waiting_time_s=mean("waiting_time_s"),
        throughput_veh_per_h=float(throughput),
        window_s=(begin, end),
        distance_km=float(table["route_length_m"].sum()) / 1000.0,
        co2_g=total("co2_g"),
        fuel_g=total("fuel_g"),
        electricity_wh=total("electricity_wh"),
    )


def mean_data_table(path: Path) -> pd.DataFrame:
    """SUMO's edgeData or laneData output as one row per interval and edge (lane): ``begin_s``,
    ``end_s``, ``edge`` (and ``lane`` for laneData), and the columns of
    :data:`MEAN_DATA_COLUMNS`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such edge/lane data file")
    rows = []
    for interval in sumolib.xml.parse(str(path), "interval"):
        span = {"begin_s": float(interval.begin), "end_s": float(interval.end)}
        for edge in interval.edge or []:
            lanes = edge.lane if edge.hasChild("lane") else [None]
            for lane in lanes:
                source = edge if lane is None else lane
                row = span | {"edge": edge.id, "lane": None if lane is None else lane.id}
                for attr, col in MEAN_DATA_COLUMNS.items():
                    row[col] = number(source.getAttributeSecure(attr))
                rows.append(row)
    columns = ["begin_s", "end_s", "edge", "lane", *MEAN_DATA_COLUMNS.values()]
    table = pd.DataFrame(rows, columns=columns)
    if table["lane"].isna().all():
        table = table.drop(columns="lane")
    return table


def compare_kpis(run: Mapping[str, float], reference: Mapping[str, float]) -> pd.DataFrame:
    """A run's KPIs against a reference run's (e.g. :meth:`TripKPIs.as_dict` of both): one row
    per KPI of both, with ``value``, ``reference``, ``difference`` (value - reference, in the
    KPI's unit) and ``relative_difference`` (difference / |reference|; 0 when both are equal,
    NaN when the reference is 0 and the value is not)."""
    names = [name for name in run if name in reference]
    if not names:
        raise ConfigError("compare_kpis: the run and the reference share no KPI")
    rows = []
    for name in names:
        value, ref = float(run[name]), float(reference[name])
        diff = value - ref
        if diff == 0:
            rel = 0.0
        elif ref == 0:
            rel = math.nan
        else:
            rel = diff / abs(ref)
        rows.append(
            {
                "kpi": name,
                "value": value,
                "reference": ref,
                "difference": diff,
                "relative_difference": rel,
            }
        )
    return pd.DataFrame(rows).set_index("kpi")


REFERENCE_CONTROLLER = "reference"
"""The controller name of the no-platoon reference run (see
:func:`perl_sumo.experiments.execute.reference_spec`)."""

REFERENCE_KPIS = (
    "mean_travel_time_s",
    "mean_time_loss_s",
    "total_time_loss_s",
    "throughput_veh_per_h",
    "co2_g",
)
"""The KPIs of all vehicles (``traffic.all`` of a record) compared against the reference run:
travel time, delay (mean of the arrived, total of all), throughput, CO2."""


def reference_key(rec: Mapping) -> tuple:
    """What pairs a run with its no-platoon reference run: scenario, sweep values, seed."""
    return (rec.get("scenario"), json_key(rec.get("params") or {}), rec.get("seed"))


def ci95_half_width(values: pd.Series) -> float:
    """Half-width of the 95% confidence interval of the mean of ``values`` (Student's t with
    n - 1 degrees of freedom: t x std / sqrt(n), std with ddof 1); NaN below two values."""
    n = int(values.count())
    if n < 2:
        return math.nan
    return float(stats.t.ppf(0.975, n - 1) * values.std() / math.sqrt(n))


def kpi_section(records: Iterable[Mapping]) -> str:
    """Which KPIs of ``traffic`` records are compared: ``window`` (the measurement window's,
    :func:`window_kpis`) when a record has them, else ``all`` (the whole run's tripinfo)."""
    return "window" if any("window" in (r.get("traffic") or {}) for r in records) else "all"


def reference_differences(
    records: Iterable[Mapping],
    kpis: tuple[str, ...] | None = None,
    *,
    common_seeds: bool = False,
) -> pd.DataFrame:
    """Each controller's traffic KPIs against the reference run of the same scenario, sweep
    values and seed, over seeds: one row per (scenario, error, params, controller, kpi) with
    ``seeds`` (pairs found), ``mean_difference``, ``std_difference`` and ``ci95_difference``
    (value - reference, in the KPI's unit; std over seeds, ddof 1, and the half-width of the
    95% confidence interval of the mean paired difference, :func:`ci95_half_width`; NaN for
    one seed), ``mean_relative_pct`` and ``std_relative_pct`` (mean and std of 100 x difference
    / |reference|). Records are ``record.json`` objects; only those with status ``ok`` count;
    their ``traffic.window`` KPIs (:data:`WINDOW_KPIS` by default) when any record has them,
    else ``traffic.all`` (:data:`REFERENCE_KPIS`); a run without a reference of its seed is
    left out. With ``common_seeds``, only the seeds in which every controller of the same
    (scenario, error, params) and the reference ran ``ok`` (like with like: the same seeds
    behind every controller's mean)."""
    key = reference_key
    records = list(records)
    section = kpi_section(records)
    if kpis is None:
        kpis = window_kpi_names(records) if section == "window" else REFERENCE_KPIS

    def usable(r: Mapping) -> bool:
        return isinstance((r.get("traffic") or {}).get(section), Mapping)

    ok = [r for r in records if r.get("status") == "ok" and usable(r)]
    refs = {
        key(r): r["traffic"][section] for r in ok if r.get("controller") == REFERENCE_CONTROLLER
    }
    allowed: set[tuple] | None = None
    if common_seeds:
        allowed = common_seed_keys(records, refs)
    pairs: dict[tuple, list[tuple[float, float]]] = {}
    for rec in ok:
        ref = refs.get(key(rec))
        if rec.get("controller") == REFERENCE_CONTROLLER or ref is None:
            continue
        scenario, params, seed = key(rec)
        if allowed is not None and (scenario, rec.get("error"), params, seed) not in allowed:
            continue
        for kpi in kpis:
            group = (scenario, rec.get("error"), params, rec.get("controller"), kpi)
            pairs.setdefault(group, []).append(
                (number(rec["traffic"][section].get(kpi)), number(ref.get(kpi)))
            )
    rows = []
    for (scenario, error, params, controller, kpi), values in pairs.items():
        diffs = pd.Series([v - r for v, r in values], dtype=float)
        rel = pd.Series(
            [100.0 * (v - r) / abs(r) if r != 0 else math.nan for v, r in values], dtype=float
        )
        rows.append(
            {
                "scenario": scenario,
                "error": error,
                "params": params,
                "controller": controller,
                "kpi": kpi,
                "seeds": len(values),
                "mean_difference": float(diffs.mean()),
                "std_difference": float(diffs.std()) if len(diffs) > 1 else math.nan,
                "ci95_difference": ci95_half_width(diffs),
                "mean_relative_pct": float(rel.mean()),
                "std_relative_pct": float(rel.std()) if len(rel) > 1 else math.nan,
            }
        )
    columns = ["scenario", "error", "params", "controller", "kpi", "seeds"]
    columns += ["mean_difference", "std_difference", "ci95_difference"]
    columns += ["mean_relative_pct", "std_relative_pct"]
    return pd.DataFrame(rows, columns=columns)


def common_seed_keys(records: Sequence[Mapping], refs: Mapping[tuple, object]) -> set[tuple]:
    """The (scenario, error, params, seed) in which every controller that ran ``ok`` in any
    seed of that (scenario, error, params) ran ``ok`` and the seed's reference run (``refs``,
    by :func:`reference_key`) is there. A controller that never ran to the end (e.g. collided
    in every seed) is left out of the pairing: its runs are counted by status, not averaged."""
    status: dict[tuple, dict[str, bool]] = {}
    for rec in records:
        if rec.get("controller") == REFERENCE_CONTROLLER:
            continue
        scenario, params, seed = reference_key(rec)
        cell = status.setdefault((scenario, rec.get("error"), params, seed), {})
        cell[str(rec.get("controller"))] = rec.get("status") == "ok"
    controllers: dict[tuple, set[str]] = {}
    for (scenario, error, params, _), cell in status.items():
        finished = {name for name, ok in cell.items() if ok}
        controllers.setdefault((scenario, error, params), set()).update(finished)
    out = set()
    for (scenario, error, params, seed), cell in status.items():
        every = controllers[(scenario, error, params)]
        if all(cell.get(name, False) for name in every) and (scenario, params, seed) in refs:
            out.add((scenario, error, params, seed))
    return out


def json_key(value: object) -> str:
    """``value`` as canonical JSON text (sorted keys): a hashable key of a run's params."""
    return json.dumps(value, sort_keys=True, default=str)


WINDOW_KPIS = (
    "time_spent_s",
    "time_loss_s",
    "mean_speed_mps",
    "co2_g",
)
"""The measurement window's KPIs compared against the reference run (beside every section
flow ``flow_<edge>_veh_per_h``): vehicle-seconds spent on the network, their time loss, the
network's mean speed, CO2."""


def window_kpi_names(records: Iterable[Mapping]) -> tuple[str, ...]:
    """:data:`WINDOW_KPIS` and every section flow that a record's ``traffic.window`` has."""
    flows: list[str] = []
    for rec in records:
        for name in (rec.get("traffic") or {}).get("window") or {}:
            if name.startswith("flow_") and name not in flows:
                flows.append(name)
    return (*WINDOW_KPIS, *flows)
