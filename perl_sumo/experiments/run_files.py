"""A run folder's files: the step log written with its status, SUMO's outputs published only
when whole, and the check that a folder holds a whole run (what a resume relies on); the record
itself is :mod:`perl_sumo.records.files`'s."""

from __future__ import annotations

import gzip
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from perl_sumo import io
from perl_sumo.records import status as st
from perl_sumo.records.files import RecordError, read_record
from perl_sumo.records.schema import OUTPUTS, RECORD, STATUS, STEPS

SUMO_OUTPUTS = {
    "fcd.xml": "fcd",
    "fcd.xml.gz": "fcd",
    "collisions.xml": "collisions",
    "tripinfo.xml": "tripinfo",
    "edgedata.xml": "edgedata",
    "netdata.xml": "netdata",
    "netemissions.xml": "netemissions",
    "fcd.parquet": "fcd",
    "signals.xml": "signals",
    "sumo.log": "sumo_log",
}
"""perl-sumo's own SUMO output files in a run's folder, and their key in the record's
``outputs``; the outputs the user asks for (:mod:`perl_sumo.sim.sumo.user_options`) are listed
under their file name's stem (``summary.xml``: ``summary``)."""

SUMO_INPUTS = frozenset({"run.traffic.add.xml"})
"""Files of a run folder named ``run.*`` that are SUMO's inputs (ours), not its outputs."""

NO_END_MARK = (".log", ".txt", ".csv", ".csv.gz")
"""Outputs without a closing tag (a text log, CSV): whole when they exist (and gunzip)."""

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
        if path.name.endswith(NO_END_MARK):
            return True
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


def publish_sumo_outputs(folder: Path, record: dict) -> OSError | None:
    """Rename SUMO's outputs ``run.<name>`` to ``<name>`` and list each that is whole in
    ``record["outputs"]``. One cut short (SUMO does not report a failed write) is not listed
    and makes the run ``failed``, never ``ok``; when a file-size limit or a full disk cut it,
    that error is returned instead (the output folder's problem: no record is written). Every
    ``run.*`` file but SUMO's inputs is an output: perl-sumo's own (:data:`SUMO_OUTPUTS`) and
    those the user asked for."""
    for path in sorted(folder.glob("run.*")):
        if path.name in SUMO_INPUTS or not path.is_file():
            continue
        name = path.name.removeprefix("run.")
        key = SUMO_OUTPUTS.get(name, name.split(".")[0])
        if not output_whole(path):
            cut = io.why_cut(path)
            if cut is not None:
                return OSError(cut.errno, cut.strerror, str(folder / name))
            record["status"] = st.failed(f"SUMO's output {name} is incomplete (cut short)")
            record["message"] = f"{name}: SUMO's output does not end with its closing tag"
            path.unlink()
            if record["outputs"].pop("steps", None):  # its metadata says how the loop ended
                (folder / STEPS).unlink(missing_ok=True)
            continue
        path.rename(folder / name)
        record["outputs"][key] = name
    return None


def clear_run(folder: Path) -> bool:
    """Remove an earlier run's outputs from ``folder`` (they would mislead: perl-sumo's own and
    those its record lists); ``True``."""
    listed: list[str] = []
    try:
        outputs = read_record(folder).get(OUTPUTS)
        if isinstance(outputs, dict):
            listed = [n for n in outputs.values() if isinstance(n, str)]
    except RecordError:
        pass
    for name in (RECORD, STEPS, *SUMO_OUTPUTS, *listed):
        io.child(folder, name).unlink(missing_ok=True)
    return True


def remove_unpublished(folder: Path) -> None:
    """Remove SUMO's outputs (``run.*``) and inputs that were not published from ``folder``."""
    for path in folder.glob("run.*"):
        if path.is_file() or path.is_symlink():
            path.unlink(missing_ok=True)
