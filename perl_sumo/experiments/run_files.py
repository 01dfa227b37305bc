"""A run folder's files: the step log written with its status, and the check that a folder holds
a whole run (what a resume relies on); the record itself is :mod:`perl_sumo.records.files`'s."""

from __future__ import annotations

import gzip
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from perl_sumo import io
from perl_sumo.records import status as st
from perl_sumo.records.files import RecordError, read_record
from perl_sumo.records.schema import OUTPUTS, STATUS

TAIL_BYTES = 256
"""How much of an output's end is read to see that it closes (SUMO's closing tag)."""
CHUNK_BYTES = 1 << 20
"""Read size when a gzipped output is read through to its end."""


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


def output_whole(path: Path) -> bool:
    """Whether the output file ``path`` exists and parses (Parquet by its footer, SUMO's XML by
    its closing tag, gzip by a full read)."""
    try:
        if path.suffix == ".parquet":
            pq.read_metadata(path)
            return True
        if path.name.endswith(".gz"):
            with gzip.open(path, "rb") as f:
                tail = b""
                while chunk := f.read(CHUNK_BYTES):
                    tail = (tail + chunk)[-TAIL_BYTES:]
        else:
            with path.open("rb") as f:
                f.seek(max(0, path.stat().st_size - TAIL_BYTES))
                tail = f.read()
        return tail.rstrip().endswith(b">") and b"</" in tail
    except (OSError, ValueError, EOFError, pa.ArrowException):
        return False


def is_complete(folder: Path) -> bool:
    """Whether ``folder`` holds a whole run: its record reads
    (:func:`perl_sumo.records.files.read_record`) and every output it lists exists and parses
    (``steps.parquet`` readable by pyarrow, SUMO's FCD and collision files whole). A run that
    ended (``ok``, ``collision``, ...) must list its step log."""
    try:
        record = read_record(folder)
    except RecordError:
        return False
    outputs = record.get(OUTPUTS)
    if not isinstance(outputs, dict):
        return False
    if st.kind(record[STATUS]) != st.FAILED and "steps" not in outputs:
        return False
    return all(
        isinstance(name, str) and output_whole(io.child(folder, name)) for name in outputs.values()
    )
