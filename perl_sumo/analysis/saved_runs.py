"""A batch's saved runs as read back from disk: records, step-log metrics, sweep labels.

A batch folder (``perl-sumo batch``, ``perl-sumo paper``) holds ``runs/<run_id>/record.json`` (read
by :mod:`perl_sumo.records.files`) and, where the run got that far,
``runs/<run_id>/steps.parquet``. Nothing here simulates.
"""

from __future__ import annotations

import json
import logging
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from perl_sumo.analysis import safety
from perl_sumo.analysis.penetration import is_cav_record
from perl_sumo.analysis.tables import controller_order
from perl_sumo.errors import ConfigError
from perl_sumo.records.files import read_records, run_folders
from perl_sumo.records.schema import (
    IDENTITY,
    MESSAGE,
    METRICS,
    PARAMS,
    RECORD,
    STEPS,
    VEHICLE_LENGTH_M,
    flatten,
    numbers,
)
from perl_sumo.records.summary import LABEL, RUN_DIR, RUNS, Row, frame

log = logging.getLogger(__name__)

_MISSING = "\0missing"


@dataclass
class SavedRun:
    """One run as found on disk."""

    run_dir: Path
    record: dict[str, Any]
    flat_params: dict[str, Any]
    label: str = ""
    step_log: str = "missing"
    metrics: dict[str, float] = field(default_factory=dict)
    max_spacing_errors: pd.Series | None = None

    @property
    def has_steps(self) -> bool:
        return self.step_log == "ok"

    @property
    def steps_path(self) -> Path:
        return self.run_dir / STEPS

    def get(self, key: str, default: Any = None) -> Any:
        return self.record.get(key, default)


def _json_key(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def _fmt_param(value: Any) -> str:
    return str(value) if isinstance(value, str | int | float | bool) else _json_key(value)


def _run_order(run: SavedRun) -> tuple:
    seed = run.get("seed")
    return (
        str(run.get("experiment") or ""),
        str(run.get("scenario") or ""),
        str(run.get("error") or ""),
        run.label,
        controller_order(str(run.get("controller"))),
        seed if isinstance(seed, int) else -1,
        str(run.get("run_id")),
    )


def _label_sweeps(runs: list[SavedRun]) -> None:
    """Set each run's label from the parameters swept within (scenario, error, controller)."""
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for run in runs:
        groups[(run.get("scenario"), run.get("error"), run.get("controller"))].append(
            run.flat_params
        )
    swept: set[str] = set()
    for members in groups.values():
        keys = set().union(*members)
        for key in keys:
            if key.rsplit(".", 1)[-1] == "seed":
                continue
            if len({_json_key(p.get(key, _MISSING)) for p in members}) > 1:
                swept.add(key)
    for run in runs:
        run.label = ", ".join(
            f"{k}={_fmt_param(run.flat_params[k])}" for k in sorted(swept) if k in run.flat_params
        )


def load_runs(
    batch_dir: Path, vehicle_length_m: float = VEHICLE_LENGTH_M
) -> tuple[list[SavedRun], list[str]]:
    """Every saved run of ``batch_dir`` (sorted by test, controller, seed) with its metrics
    completed from its step log, and the run folders skipped: a record that cannot be read
    (:func:`perl_sumo.records.files.read_records`), each named once, one line, and logged."""
    found, problems = read_records(run_folders(batch_dir))
    for problem in problems:
        log.warning("skipping %s: %s", problem.folder / RECORD, problem.why)
    runs = []
    for folder, record in found.items():
        run = SavedRun(folder, record, flatten(record.get(PARAMS) or {}))
        run.metrics.update(numbers(record.get(METRICS)))
        if run.steps_path.exists() and not is_cav_record(record):  # CAVs: not one platoon's
            try:
                steps = pd.read_parquet(run.steps_path)
                if steps.empty:  # valid Parquet, but no step: nothing to measure or draw
                    raise ValueError("no rows (an empty step log)")
                extended = safety.extended_metrics(steps, safety.log_dt_s(steps), vehicle_length_m)
                run.max_spacing_errors = safety.max_spacing_errors_m(steps)
                run.step_log = "ok"
            except Exception as exc:  # a damaged file must not stop the report
                run.step_log = f"unreadable: {type(exc).__name__}: {exc}".splitlines()[0]
                log.warning("%s: %s", run.steps_path, run.step_log)
            else:
                for key, value in extended.items():
                    run.metrics.setdefault(key, value)
        runs.append(run)
    _label_sweeps(runs)
    runs.sort(key=_run_order)
    return runs, [str(p) for p in problems]


def has_runs(batch_dir: Path) -> bool:
    """Whether ``batch_dir`` holds at least one published run folder (``runs/<run_id>/``) or
    is one run's folder."""
    return bool(run_folders(batch_dir))


def no_runs(batch_dir: Path) -> str:
    """The one-line error for a folder without saved runs."""
    if not Path(batch_dir).is_dir():
        return f"{batch_dir}: no saved runs (no such folder)"
    return (
        f"{batch_dir}: no saved runs (expected {batch_dir}/runs/<run_id>/record.json, "
        f"or {batch_dir}/record.json for one run's folder)"
    )


LOAD_IDENTITY = IDENTITY
"""The identity columns of :func:`load_batch`, first in every row."""


def load_batch(batch_dir: Path | str) -> pd.DataFrame:
    """A batch folder (``perl-sumo batch``, ``paper``, or a folder of ``runs/``) as a DataFrame,
    one row per saved run (:data:`perl_sumo.records.summary.RUNS`): the identity
    (:data:`LOAD_IDENTITY`), ``label`` (the swept parameters), ``param:<key>`` per parameter,
    ``status``, ``message`` (its first line), every metric of the record (completed from the
    step log as ``perl-sumo report`` does), the traffic KPIs of SUMO runs as
    ``traffic:<group>:<kpi>`` (``group`` ``all`` or ``platoon``, the KPIs of
    :class:`perl_sumo.analysis.traffic.TripKPIs`), ``wall_time_s`` and ``run_dir``. Records
    that cannot be read are left out (with a logged warning). A single run's folder
    (``perl-sumo run --out``, ``ps.run(..., out=...)``) gives one row. Raises
    :class:`~perl_sumo.errors.ConfigError` when the folder holds no saved run."""
    batch_dir = Path(batch_dir)
    if not has_runs(batch_dir):
        raise ConfigError(no_runs(batch_dir))
    runs, _ = load_runs(batch_dir)
    rows = []
    for saved in runs:
        message = str(saved.get(MESSAGE) or "").splitlines()
        first = message[0] if message else ""
        extra = {LABEL: saved.label, MESSAGE: first, RUN_DIR: str(saved.run_dir)}
        rows.append(Row(saved.record, saved.metrics, extra))
    return frame(rows, RUNS)
