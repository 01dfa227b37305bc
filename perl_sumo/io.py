"""Output files: written atomically (a temporary sibling renamed into place) with the user's
umask, and only inside the output folder the user named."""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from perl_sumo.errors import ConfigError, show

if TYPE_CHECKING:  # pandas is heavy: only its type is needed here
    import pandas as pd


def inside(root: Path, *parts: str | Path) -> Path:
    """``root / parts``, resolved; a :class:`ConfigError` if it is not inside ``root`` (resolved).

    Every output path is built through this one helper, so a hostile name (``../../x``, an
    absolute path, ``sub/dir``) can never make perl-sumo write outside ``--out``.
    """
    base = Path(root).resolve()
    path = base.joinpath(*[str(p) for p in parts]).resolve()
    if path != base and base not in path.parents:
        joined = "/".join(str(p) for p in parts)
        raise ConfigError(f"output path {show(joined)} would be outside the output folder {base}")
    return path


def child(root: Path, name: str) -> Path:
    """``root / name`` for a single folder or file ``name`` (no separator, not ``.``/``..``),
    inside ``root``; a :class:`ConfigError` otherwise."""
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise ConfigError(f"name {show(name)} is not a safe file name (under {Path(root)})")
    return inside(root, name)


def umask() -> int:
    """The process's umask (read without changing it for longer than the call)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary file next to ``path``, then rename it to ``path``;
    the file gets the mode a plain ``open`` would give it (0666 less the umask)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    try:
        os.fchmod(fd, 0o666 & ~umask())  # mkstemp's 0600 would hide results from colleagues
    finally:
        os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except OSError as exc:  # a full disk or a file-size limit: say which file
        Path(tmp).unlink(missing_ok=True)
        if exc.filename is None or Path(exc.filename).name.startswith(f".{path.name}."):
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text(path: Path, text: str) -> Path:
    """Atomically write ``text`` to ``path``."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def write_csv(path: Path, frame: pd.DataFrame) -> Path:
    """Atomically write ``frame`` as CSV (10 significant digits, no index)."""
    return atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.10g"))


NO_ROOM = frozenset({errno.EFBIG, errno.ENOSPC, errno.EDQUOT})
"""The errors of a write that found no room: a file-size limit, a full disk, a quota."""


def no_room(exc: BaseException) -> bool:
    """Whether ``exc`` is a write that found no room (:data:`NO_ROOM`): the output folder's
    problem, not the run's."""
    return isinstance(exc, OSError) and exc.errno in NO_ROOM


def why_cut(path: Path) -> OSError | None:
    """Why the file ``path`` (written by another program, e.g. SUMO, that does not report a
    failed write) may have been cut short: an :class:`OSError` for a file-size limit it
    reached (``EFBIG``) or a full file system (``ENOSPC``), naming it; ``None`` otherwise."""
    path = Path(path)
    try:
        size = path.stat().st_size
        vfs = os.statvfs(path.parent)
    except OSError:
        return None
    try:
        import resource  # POSIX only: an optional module, imported where used
    except ImportError:
        limit = -1
    else:
        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        limit = -1 if limit == resource.RLIM_INFINITY else limit
    if 0 <= limit <= size:
        return OSError(errno.EFBIG, os.strerror(errno.EFBIG), str(path))
    if vfs.f_bfree == 0 or (os.geteuid() != 0 and vfs.f_bavail == 0):
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    return None
