"""The one builder of summary tables: a row per run record, in a layout of columns and blocks.

Three layouts share :func:`frame`: a batch's ``summary.csv`` and ``perl-sumo paper``'s
``runs.csv`` (:data:`BATCH`), ``perl-sumo report``'s ``summary.csv`` (:data:`REPORT`) and
:func:`perl_sumo.load_batch` (:data:`RUNS`). A layout names record keys
(:mod:`perl_sumo.records.schema`), columns its caller computes (``label``, ``step_log``,
``run_dir``) and blocks of columns that vary between runs (:class:`Block`).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from perl_sumo.records.schema import (
    CONTROLLER,
    ERROR,
    EXPERIMENT,
    IDENTITY,
    MESSAGE,
    NUMBERS,
    PARAMS,
    PEAK_RSS_MB,
    REALTIME_FACTOR,
    RUN_ID,
    SCENARIO,
    SEED,
    STARTUP_S,
    STATUS,
    WALL_TIME_S,
    flatten,
    numbers,
    scalar,
)
from perl_sumo.records.schema import METRICS as METRICS_KEY
from perl_sumo.records.schema import TRAFFIC as TRAFFIC_KEY

LABEL = "label"
"""The swept parameters that tell a run's test apart (``mpc.horizon=20``), from the caller."""
STEP_LOG = "step_log"
"""Whether the step log was read: ``ok``, ``missing`` or ``unreadable: <why>``, from the
caller."""
RUN_DIR = "run_dir"
"""The run folder, from the caller."""
PARAM_PREFIX = "param:"
TRAFFIC_PREFIX = "traffic:"


class Block(enum.Enum):
    """Columns that vary between runs, each in order of first appearance over the rows."""

    PARAMS = "param:<key> per sweep parameter (nested keys joined with '.')"
    METRICS = "every metric (the record's, or those the caller gives)"
    TRAFFIC = "traffic:<group>:<kpi> per traffic KPI of a SUMO run"


Layout = tuple[str | Block, ...]

BATCH: Layout = (
    *IDENTITY,
    Block.PARAMS,
    STATUS,
    Block.METRICS,
    WALL_TIME_S,
    REALTIME_FACTOR,
    STARTUP_S,
    PEAK_RSS_MB,
)
"""A batch's ``summary.csv`` and ``paper``'s ``runs.csv``: identity, parameters, status, the
record's metrics, wall time, real-time factor of the control loop and the start-up before it,
peak memory of the process that ran it (NaN in records written before it was recorded)."""
REPORT: Layout = (
    RUN_ID,
    EXPERIMENT,
    SCENARIO,
    ERROR,
    PARAMS,
    CONTROLLER,
    SEED,
    STATUS,
    MESSAGE,
    WALL_TIME_S,
    STEP_LOG,
    Block.METRICS,
)
"""``perl-sumo report``'s ``summary.csv``: ``params`` is the run's label of swept parameters
(given by the caller, empty when nothing is swept), then every metric."""
RUNS: Layout = (
    *IDENTITY,
    LABEL,
    Block.PARAMS,
    STATUS,
    MESSAGE,
    Block.METRICS,
    Block.TRAFFIC,
    WALL_TIME_S,
    RUN_DIR,
)
""":func:`perl_sumo.load_batch`: identity, label, parameters, status, message, metrics, traffic
KPIs, wall time and the run folder."""


@dataclass(frozen=True)
class Row:
    """What one row is built from."""

    record: Mapping[str, Any]
    """The run's record (as :func:`perl_sumo.records.files.read_record` returns it)."""
    metrics: Mapping[str, Any] | None = None
    """The metrics to show; None: the record's that are numbers."""
    extra: Mapping[str, Any] = field(default_factory=dict)
    """Columns that are not the record's (or replace the record's value)."""


def _block(row: Row, block: Block) -> dict[str, Any]:
    rec = row.record
    if block is Block.PARAMS:
        return {f"{PARAM_PREFIX}{k}": v for k, v in flatten(rec.get(PARAMS) or {}).items()}
    if block is Block.METRICS:
        return dict(numbers(rec.get(METRICS_KEY)) if row.metrics is None else row.metrics)
    traffic = rec.get(TRAFFIC_KEY)
    return {
        f"{TRAFFIC_PREFIX}{group}:{k}": scalar(v)
        for group, kpis in (traffic.items() if isinstance(traffic, Mapping) else ())
        if isinstance(kpis, Mapping)
        for k, v in kpis.items()
    }


def _value(row: Row, column: str) -> Any:
    if column in row.extra:
        return row.extra[column]
    value = row.record.get(column)
    if column in NUMBERS:
        return scalar(value)
    if column == MESSAGE:
        return value or ""
    return value


def cells(row: Row, layout: Layout) -> dict[str, Any]:
    """One row's cells in ``layout`` order (a later cell of the same name replaces an earlier
    one in its place)."""
    out: dict[str, Any] = {}
    for part in layout:
        if isinstance(part, Block):
            out.update(_block(row, part))
        else:
            out[part] = _value(row, part)
    return out


def head(layout: Layout) -> list[str]:
    """The named columns before the first metrics: the header of a table without rows."""
    names: list[str] = []
    for part in layout:
        if part is Block.METRICS:
            break
        if isinstance(part, str):
            names.append(part)
    return names


def frame(rows: Iterable[Row], layout: Layout) -> pd.DataFrame:
    """One row per element of ``rows`` in ``layout``; the columns in order of first appearance
    over the rows (a run with fewer metrics than a later one has NaN in the others); a table
    without rows has :func:`head`'s header, so a CSV of it stays readable."""
    table = [cells(row, layout) for row in rows]
    if not table:
        return pd.DataFrame(columns=head(layout))
    return pd.DataFrame(table)


def batch_frame(records: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """The :data:`BATCH` table of ``records``, one row each, in their order."""
    return frame((Row(r) for r in records), BATCH)
