"""A run folder's files: the step log written with its status, the record read back, and the
check that a folder holds a whole run (what a resume relies on)."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from perl_sumo import io
from perl_sumo.experiments import status as st

RECORD = "record.json"
STEPS = "steps.parquet"


def write_steps(path: Path, steps: pd.DataFrame, status: str) -> None:
    """Write the step log ``steps`` to ``path`` (Parquet), the run's ``status`` in its metadata
    (key ``status``), atomically."""
    table = pa.Table.from_pandas(steps, preserve_index=False)
    meta = dict(table.schema.metadata or {}) | {b"status": status.encode()}
    io.atomic_write(path, lambda tmp: pq.write_table(table.replace_schema_metadata(meta), tmp))


def steps_status(path: Path) -> str | None:
    """The status stored in a step log's metadata (None for a log written without one)."""
    meta = pq.read_schema(path).metadata or {}
    return meta[b"status"].decode() if b"status" in meta else None


def read_record(folder: Path) -> dict | None:
    """The record of the run folder ``folder``, or None if it is missing, truncated, empty or
    not a record (a JSON object with a text ``status``)."""
    try:
        record = json.loads((Path(folder) / RECORD).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or not isinstance(record.get("status"), str):
        return None
    return record


def _output_ok(path: Path) -> bool:
    """Whether the output file ``path`` exists and parses (Parquet by its footer, SUMO's XML by
    its closing tag, gzip by a full read)."""
    try:
        if path.suffix == ".parquet":
            pq.read_metadata(path)
            return True
        if path.name.endswith(".gz"):
            with gzip.open(path, "rb") as f:
                tail = b""
                while chunk := f.read(1 << 20):
                    tail = (tail + chunk)[-256:]
        else:
            with path.open("rb") as f:
                f.seek(max(0, path.stat().st_size - 256))
                tail = f.read()
        return tail.rstrip().endswith(b">") and b"</" in tail
    except (OSError, ValueError, EOFError, pa.ArrowException):
        return False


def is_complete(folder: Path) -> bool:
    """Whether ``folder`` holds a whole run: ``record.json`` parses and every output it lists
    exists and parses (``steps.parquet`` readable by pyarrow, SUMO's FCD and collision files
    whole). A run that ended (``ok``, ``collision``, ...) must list its step log."""
    record = read_record(folder)
    if record is None:
        return False
    outputs = record.get("outputs")
    if not isinstance(outputs, dict):
        return False
    if st.kind(record["status"]) != st.FAILED and "steps" not in outputs:
        return False
    return all(
        isinstance(name, str) and _output_ok(io.child(folder, name)) for name in outputs.values()
    )
