"""The keys of a run's ``record.json`` in the order written, and what a reader may rely on.

The writer (:func:`perl_sumo.experiments.execute.run_into`) starts from :func:`blank` and writes
through :func:`perl_sumo.records.files.write_record`, which refuses a key that is not in
:data:`FIELDS`; readers use the same names, so writer and readers agree by construction.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from perl_sumo.errors import show
from perl_sumo.records import status as st

RECORD = "record.json"
"""A run folder's record (this module's keys, as JSON)."""
STEPS = "steps.parquet"
"""A run folder's step log, the run's status under the key ``status`` of its metadata."""

RUN_ID = "run_id"
EXPERIMENT = "experiment"
SCENARIO = "scenario"
CONTROLLER = "controller"
ERROR = "error"
SEED = "seed"
PLANT = "plant"
CONFIG_FILE = "config_file"
PARAMS = "params"
CONFIG = "config"
VERSIONS = "versions"
STATUS = "status"
MESSAGE = "message"
METRICS = "metrics"
TIMING = "timing"
OUTPUTS = "outputs"
WALL_TIME_S = "wall_time_s"
SIMULATED_S = "simulated_s"
LOOP_WALL_S = "loop_wall_s"
STARTUP_S = "startup_s"
REALTIME_FACTOR = "realtime_factor"
PEAK_RSS_MB = "peak_rss_mb"
MPC_BOUNDS = "mpc_bounds"
BASELINE_VTYPE = "baseline_vtype"
PLACEMENT = "placement"
TRAFFIC = "traffic"
COLLIDED_VEHICLES = "collided_vehicles"

IDENTITY = (RUN_ID, EXPERIMENT, SCENARIO, CONTROLLER, ERROR, SEED, PLANT)
"""What names a run, first in every record and every summary."""
VEHICLE_LENGTH_M = 5.0
"""The vehicle length [m] a reader assumes where a record's configuration gives none (the
default of :attr:`perl_sumo.scenario.schema.Scenario.vehicle_length_m`)."""
NUMBERS = (WALL_TIME_S, SIMULATED_S, LOOP_WALL_S, STARTUP_S, REALTIME_FACTOR, PEAK_RSS_MB)
"""The record's top-level numbers (NaN where not measured)."""


@dataclass(frozen=True)
class Field:
    """One key of ``record.json``."""

    key: str
    doc: str
    default: Callable[[], Any] | None = None
    """Its value before the run has ended; None: the writer gives it (the identity, the
    resolved configuration)."""
    always: bool = True
    """In every record; False: only where it applies (SUMO runs)."""


def _nan() -> float:
    return math.nan


FIELDS = (
    Field(RUN_ID, "``<scenario>__<error>__<controller>__seed<S>__<hash of config>``"),
    Field(EXPERIMENT, "the experiment (``paper``, ``run``, or a batch's)"),
    Field(SCENARIO, "the scenario's name"),
    Field(CONTROLLER, "``mpc``, ``mpc+q``, ..., ``sumo:<model>``, ``reference``"),
    Field(ERROR, "the injected error's name"),
    Field(SEED, "the run's seed, a whole number >= 0"),
    Field(PLANT, "``sumo`` or ``pointmass``"),
    Field(CONFIG_FILE, "the experiment file (its scenario's SUMO paths are relative to it)"),
    Field(PARAMS, "the sweep values of the run (dotted key -> value)"),
    Field(CONFIG, "everything that determines the run's numbers (what the run id hashes)"),
    Field(VERSIONS, "installed versions of perl-sumo and the packages that shape its numbers"),
    Field(STATUS, "one of :mod:`perl_sumo.records.status`", lambda: st.FAILED),
    Field(MESSAGE, "the loop's own words, or a failure's traceback", str),
    Field(METRICS, "metric name -> number (Table 1's, safety, the plant's counts)", dict),
    Field(TIMING, "part timings of the loop (``run``) and of the plant (``plant``) [s]", dict),
    Field(OUTPUTS, "output kind (``steps``, ``fcd``, ...) -> file name in the run folder", dict),
    Field(WALL_TIME_S, "wall time of the whole run [s]", _nan),
    Field(SIMULATED_S, "simulated time of the control loop [s]", _nan),
    Field(LOOP_WALL_S, "wall time of the loop, start-up included [s]", _nan),
    Field(STARTUP_S, "wall time before the first control step [s]", _nan),
    Field(REALTIME_FACTOR, "simulated seconds per wall second of the control loop", _nan),
    Field(PEAK_RSS_MB, "peak resident memory of the process that ran it [MiB]", _nan),
    Field(
        MPC_BOUNDS,
        "the MPC's own bounds on a plant with vehicle limits: per follower, its acceleration "
        "bounds and braking margin (:mod:`perl_sumo.scenario.mpc_bounds`)",
        always=False,
    ),
    Field(BASELINE_VTYPE, "a SUMO baseline's follower vType", always=False),
    Field(PLACEMENT, "SUMO: when control started, its waits, SUMO's own counts", always=False),
    Field(TRAFFIC, "SUMO: the KPIs of its tripinfo and edgeData outputs", always=False),
    Field(COLLIDED_VEHICLES, "CAV traffic: every vehicle in SUMO's collisions", always=False),
)
"""Every key of ``record.json``, in the order written."""
KEYS = tuple(f.key for f in FIELDS)


def blank(**given: Any) -> dict[str, Any]:
    """A record before its run: every field of :data:`FIELDS` that is in every record, in
    order, at ``given`` (the identity, ``config_file``, ``params``, ``config``, ``versions``:
    all required) or its default (status ``failed``, no metrics, NaN times)."""
    unknown = set(given) - set(KEYS)
    if unknown:
        raise TypeError(f"not keys of a record: {sorted(unknown)}")
    record = {}
    for f in FIELDS:
        if not f.always:
            continue
        if f.key in given:
            record[f.key] = given[f.key]
        elif f.default is not None:
            record[f.key] = f.default()
        else:
            raise TypeError(f"a record needs {f.key!r}")
    return record


def unknown_keys(record: Mapping[str, Any]) -> list[str]:
    """The keys of ``record`` that are not in :data:`FIELDS`."""
    return [k for k in record if k not in KEYS]


REQUIRED_TEXT = (SCENARIO, CONTROLLER, ERROR, STATUS)
"""Keys a record must have as non-empty text to be read."""
OBJECTS = (METRICS, PARAMS)
"""Keys whose value, when given, must be a JSON object."""


def problem(record: Any) -> str | None:
    """Why ``record`` is not a run's record (one line), or None when it is: a JSON object with
    text :data:`REQUIRED_TEXT`, a whole ``seed`` >= 0, and :data:`OBJECTS` (when given)
    objects."""
    if not isinstance(record, dict):
        return "not a JSON object"
    if not record:
        return "an empty record ({})"
    for key in REQUIRED_TEXT:
        if not isinstance(record.get(key), str) or not record[key]:
            return f"'{key}' is {show(record.get(key), 40)}, not a name"
    seed = record.get(SEED)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        return f"'{SEED}' is {show(seed, 40)}, not a whole number >= 0"
    for key in OBJECTS:
        if record.get(key) is not None and not isinstance(record[key], dict):
            return f"'{key}' is {show(record[key], 40)}, not an object"
    return None


def scalar(value: Any) -> float | int | None:
    """A record's value as a number (bools as 0/1, None as NaN); None if it is not one."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int | float):
        return value
    if value is None:
        return math.nan
    return None


def numbers(values: Any) -> dict[str, float | int]:
    """The entries of a record's object (``metrics``) that are numbers (:func:`scalar`)."""
    if not isinstance(values, Mapping):
        return {}
    return {str(k): n for k, v in values.items() if (n := scalar(v)) is not None}


def flatten(params: Any, prefix: str = "") -> dict[str, Any]:
    """A record's ``params`` with nested keys joined with '.' (``{"mpc": {"horizon": 20}}`` ->
    ``{"mpc.horizon": 20}``)."""
    if not isinstance(params, dict):
        return {prefix: params} if prefix else {}
    out: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        out.update(flatten(value, name) if isinstance(value, dict) else {name: value})
    return out
