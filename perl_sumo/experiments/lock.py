"""The output folder's lock: one batch (or paper run) writes a folder at a time.

The lock is ``fcntl.flock`` on ``<out>/.perl-sumo.lock``, which holds the holder's pid. The
operating system releases it when the holder exits, however it exits (even ``kill -9``), so a
stale lock file never blocks a resume. A second batch on a locked folder refuses at once with
one line naming the holder's pid, before it touches anything (stale ``.partial`` folders are
removed only under the lock).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from perl_sumo.errors import ConfigError

LOCK_FILE = ".perl-sumo.lock"


@contextlib.contextmanager
def holding(out: Path) -> Iterator[Path]:
    """Hold the lock of the output folder ``out`` (created if missing) while the block runs.

    Raises
    ------
    ConfigError
        Another process holds it (the message names its pid).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise ConfigError(
                f"{out}: another perl-sumo (pid {holder}) is writing this folder; wait for it "
                f"to end or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock
