"""A batch's saved runs as read back from disk: records, step-log metrics, sweep labels.

A batch folder (``perl-sumo batch``, ``perl-sumo paper``) holds ``runs/<run_id>/record.json`` and,
where the run got that far, ``runs/<run_id>/steps.parquet``. Nothing here simulates.
"""

from __future__ import annotations

import json
import logging
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from perl_sumo.analysis import safety
from perl_sumo.analysis.tables import controller_order
from perl_sumo.errors import show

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
        return self.run_dir / "steps.parquet"

    def get(self, key: str, default: Any = None) -> Any:
        return self.record.get(key, default)


def _flatten(params: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(params, dict):
        return {prefix: params} if prefix else {}
    out: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        out.update(_flatten(value, name) if isinstance(value, dict) else {name: value})
    return out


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


def scalar(value: Any) -> float | int | None:
    """A record's value as a number (bools as 0/1, None as NaN); None if it is not one."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int | float):
        return value
    if value is None:
        return math.nan
    return None


IDENTITY_TEXT = ("scenario", "controller", "error", "status")
"""Record keys a run must have as text to be reported."""


def record_problem(record: Any) -> str | None:
    """Why ``record`` cannot be reported (one line), or None when it can: a JSON object with
    text ``scenario``, ``controller``, ``error`` and ``status``, a whole ``seed`` >= 0, and
    ``metrics`` and ``params`` (when given) objects."""
    if not isinstance(record, dict):
        return "not a JSON object"
    if not record:
        return "an empty record ({})"
    for key in IDENTITY_TEXT:
        if not isinstance(record.get(key), str) or not record[key]:
            return f"'{key}' is {show(record.get(key), 40)}, not a name"
    seed = record.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        return f"'seed' is {show(seed, 40)}, not a whole number >= 0"
    for key in ("metrics", "params"):
        if record.get(key) is not None and not isinstance(record[key], dict):
            return f"'{key}' is {show(record[key], 40)}, not an object"
    return None


def load_runs(batch_dir: Path, vehicle_length_m: float = 5.0) -> tuple[list[SavedRun], list[str]]:
    """Every saved run of ``batch_dir`` (sorted by test, controller, seed) with its metrics
    completed from its step log, and the run directories skipped (unreadable record)."""
    runs, skipped = [], []
    for record_path in _record_paths(batch_dir):
        try:
            record = json.loads(record_path.read_text())
            problem = record_problem(record)
            if problem is not None:
                raise ValueError(problem)
        except (OSError, ValueError) as exc:
            why = " ".join(str(exc).split()) or type(exc).__name__
            skipped.append(f"{record_path.parent.name}: record.json skipped ({why})")
            log.warning("skipping %s: %s", record_path, why)
            continue
        record.setdefault("run_id", record_path.parent.name)
        run = SavedRun(record_path.parent, record, _flatten(record.get("params") or {}))
        for key, value in (record.get("metrics") or {}).items():
            if (v := scalar(value)) is not None:
                run.metrics[key] = v
        if run.steps_path.exists():
            try:
                steps = pd.read_parquet(run.steps_path)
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
    return runs, skipped


def has_runs(batch_dir: Path) -> bool:
    """Whether ``batch_dir`` holds at least one saved run record."""
    return any(_record_paths(batch_dir))


def _record_paths(batch_dir: Path) -> list[Path]:
    """The published runs' records: not those of a ``.partial`` folder (a run in progress, or
    one a killed batch left)."""
    paths = Path(batch_dir, "runs").glob("*/record.json")
    return sorted(p for p in paths if not p.parent.name.startswith("."))


LOAD_IDENTITY = ("run_id", "experiment", "scenario", "controller", "error", "seed", "plant")
"""The identity columns of :func:`load_batch`, first in every row."""


def load_batch(batch_dir: Path | str) -> pd.DataFrame:
    """A batch folder (``perl-sumo batch``, ``paper``, or a folder of ``runs/``) as a DataFrame,
    one row per saved run: the identity (:data:`LOAD_IDENTITY`), ``label`` (the swept
    parameters), ``param:<key>`` per parameter, ``status``, ``message``, every metric of the
    record (completed from the step log as ``perl-sumo report`` does), the traffic KPIs of
    SUMO runs as ``traffic:<group>:<kpi>`` (``group`` ``all`` or ``platoon``, the KPIs of
    :class:`perl_sumo.analysis.traffic.TripKPIs`), ``wall_time_s`` and ``run_dir``. Records
    that cannot be read are left out (with a logged warning)."""
    runs, _ = load_runs(Path(batch_dir))
    rows = []
    for saved in runs:
        rec = saved.record
        row: dict[str, Any] = {key: rec.get(key) for key in LOAD_IDENTITY}
        row["label"] = saved.label
        row |= {f"param:{k}": v for k, v in saved.flat_params.items()}
        row["status"] = rec.get("status")
        row["message"] = str(rec.get("message") or "").splitlines()[0:1] or [""]
        row["message"] = row["message"][0]
        row |= saved.metrics
        for group, kpis in (rec.get("traffic") or {}).items():
            if isinstance(kpis, dict):
                row |= {f"traffic:{group}:{k}": scalar(v) for k, v in kpis.items()}
        row["wall_time_s"] = scalar(rec.get("wall_time_s"))
        row["run_dir"] = str(saved.run_dir)
        rows.append(row)
    if not rows:
        return pd.DataFrame(columns=[*LOAD_IDENTITY, "label", "status"])
    return pd.DataFrame(rows)
