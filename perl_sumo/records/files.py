"""``record.json`` on disk: its one writer, its one reader, and a batch folder's run folders.

One behaviour for every reader (the resume check, the batch summary, ``perl-sumo report``,
:func:`perl_sumo.load_batch`, the corridor tables): :func:`read_record` returns a run's record
or raises :class:`RecordError` with one line saying why (missing, unreadable, truncated or not
JSON, or not a run's record: :func:`perl_sumo.records.schema.problem`); :func:`read_records`
never raises for a record: it leaves a bad one out and names it in ``problems``, for the caller
to report.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from perl_sumo import io
from perl_sumo.records import schema

RUNS = "runs"
"""A batch folder's subfolder of run folders (``runs/<run_id>/``)."""


class RecordError(ValueError):
    """A run folder's record cannot be read; the message says why, on one line."""


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def dumps(record: dict[str, Any]) -> str:
    """``record`` as the text of ``record.json`` (NaN as ``NaN``, other values by ``str``)."""
    return json.dumps(record, indent=1, default=str)


def write_record(folder: Path, record: dict[str, Any]) -> Path:
    """Write ``record`` to ``folder/record.json``, atomically; a :class:`ValueError` (a bug in
    the writer) for a key outside :data:`perl_sumo.records.schema.FIELDS` or a record that
    :func:`read_record` would refuse."""
    unknown = schema.unknown_keys(record)
    if unknown:
        raise ValueError(f"record keys not in the schema (perl_sumo.records.schema): {unknown}")
    why = schema.problem(record)
    if why is not None:
        raise ValueError(f"not a run's record: {why}")
    return io.write_text(Path(folder) / schema.RECORD, dumps(record))


def read_record(folder: Path) -> dict[str, Any]:
    """The record of the run folder ``folder``, ``run_id`` set to the folder's name where the
    record has none. Raises :class:`RecordError` when ``record.json`` is missing, cannot be
    read, is empty, truncated or not JSON, or is not a run's record."""
    folder = Path(folder)
    try:
        text = (folder / schema.RECORD).read_text()
    except FileNotFoundError:
        raise RecordError("missing") from None
    except (OSError, ValueError) as exc:  # unreadable, or not text
        raise RecordError(_one_line(exc)) from None
    if not text.strip():
        raise RecordError("an empty file")
    try:
        record = json.loads(text)
    except (ValueError, RecursionError) as exc:  # RecursionError: nested beyond the parser
        raise RecordError(f"truncated or not JSON: {_one_line(exc)}") from None
    why = schema.problem(record)
    if why is not None:
        raise RecordError(why)
    record.setdefault(schema.RUN_ID, folder.name)
    return record


@dataclass(frozen=True)
class Problem:
    """A run folder whose record was left out, and why."""

    folder: Path
    why: str

    def __str__(self) -> str:
        return f"{self.folder.name}: {schema.RECORD} skipped ({self.why})"


class Records(NamedTuple):
    """What :func:`read_records` found."""

    found: dict[Path, dict[str, Any]]
    """Run folder -> its record, in the order the folders were given."""
    problems: list[Problem]
    """The folders left out, in the same order."""


def read_records(folders: Iterable[Path]) -> Records:
    """The record of each of ``folders`` (:func:`read_record`); a folder whose record cannot be
    read is left out and named in ``problems``."""
    found: dict[Path, dict[str, Any]] = {}
    problems = []
    for folder in folders:
        try:
            found[Path(folder)] = read_record(folder)
        except RecordError as exc:
            problems.append(Problem(Path(folder), str(exc)))
    return Records(found, problems)


def run_folders(batch_dir: Path) -> list[Path]:
    """The published run folders of a batch folder (``runs/<run_id>/``, by name): not the
    ``.<run_id>.partial`` folders of runs in progress or killed; none without ``runs/``. A
    single run's folder (``perl-sumo run --out``: ``record.json`` in it) is its one run."""
    if (Path(batch_dir) / schema.RECORD).is_file():
        return [Path(batch_dir)]
    runs = Path(batch_dir) / RUNS
    if not runs.is_dir():
        return []
    return sorted(p for p in runs.iterdir() if not p.name.startswith(".") and p.is_dir())
