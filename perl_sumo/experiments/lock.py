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
def holding(out: Path, remove: bool = False) -> Iterator[Path]:
    """Hold the lock of the output folder ``out`` (created if missing) while the block runs;
    with ``remove``, the lock file is removed before the lock is released (a single run's
    folder keeps only the run's files). A lock file removed by its holder after it was opened
    here is not taken: the lock is on the file that is there.

    Raises
    ------
    ConfigError
        Another process holds it (the message names its pid).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_FILE
    try:  # never through a link: its target, outside the folder, would be truncated
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    except OSError:
        if path.is_symlink():
            raise ConfigError(
                f"{path}: is a symbolic link; perl-sumo's lock file must be a plain file "
                f"(remove the link)"
            ) from None
        raise
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise ConfigError(
                f"{out}: another perl-sumo (pid {holder}) is writing this folder; wait for it "
                f"to end or choose another --out"
            ) from None
        if not _same_file(fd, path):  # its holder removed it after our open: it just ended
            raise ConfigError(
                f"{out}: another perl-sumo has just finished writing this folder; run again"
            )
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        try:
            yield path
        finally:
            if remove:
                path.unlink(missing_ok=True)
    finally:
        os.close(fd)  # releases the lock


def _same_file(fd: int, path: Path) -> bool:
    try:
        here, there = os.fstat(fd), os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)
