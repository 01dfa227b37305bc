"""A batch's progress on stderr: tqdm's bar on a terminal, one plain line per run otherwise.

In a log file or a CI job (stderr not a terminal) a bar's redrawn frames would pile onto one
line; there each finished run writes one line instead, e.g.
``compare:  25%| 105/420 [00:12:31 elapsed, mpc+q seed 3: ok]``.
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import IO, Protocol

from tqdm import tqdm


class Progress(Protocol):
    """What the batch calls: a postfix for the run that ended, one step, and a close."""

    def set_postfix_str(self, text: str) -> None: ...

    def update(self, n: int = 1) -> object: ...

    def __enter__(self) -> Progress: ...

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> object: ...


class PlainProgress:
    """One line per step on ``stream``: ``<desc>: <percent>%| <n>/<total> [<elapsed> elapsed,
    <postfix>]``."""

    def __init__(self, total: int, desc: str, stream: IO[str], disable: bool = False) -> None:
        self.total, self.desc, self.stream, self.disable = total, desc, stream, disable
        self.n = 0
        self.postfix = ""
        self.t0 = time.monotonic()

    def set_postfix_str(self, text: str) -> None:
        self.postfix = text

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.disable:
            return
        elapsed = int(time.monotonic() - self.t0)
        clock = f"{elapsed // 3600:02d}:{elapsed // 60 % 60:02d}:{elapsed % 60:02d}"
        percent = 100 * self.n / self.total if self.total else 100.0
        tail = f", {self.postfix}" if self.postfix else ""
        line = f"{self.desc}: {percent:3.0f}%| {self.n}/{self.total} [{clock} elapsed{tail}]"
        print(line, file=self.stream, flush=True)

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        return None


def progress(
    total: int, desc: str, enabled: bool = True, stream: IO[str] | None = None
) -> Progress:
    """tqdm's bar when ``stream`` (default: stderr) is a terminal, else :class:`PlainProgress`."""
    stream = sys.stderr if stream is None else stream
    if stream.isatty():
        return tqdm(total=total, desc=desc, unit="run", disable=not enabled, file=stream)
    return PlainProgress(total, desc, stream, disable=not enabled)
