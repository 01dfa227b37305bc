"""One BLAS thread while a simulation runs (override: ``PERL_SUMO_BLAS_THREADS``)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Generator

from threadpoolctl import threadpool_limits

from perl_sumo.errors import ConfigError

BLAS_THREADS_ENV = "PERL_SUMO_BLAS_THREADS"
"""The environment variable that sets the BLAS threads of a run: a positive integer (default
1), or ``all`` to leave the BLAS libraries' own setting alone."""


def blas_threads() -> int | None:
    """The BLAS threads a run uses: ``PERL_SUMO_BLAS_THREADS`` (default 1); None for ``all``."""
    raw = os.environ.get(BLAS_THREADS_ENV, "1").strip()
    if raw.lower() == "all":
        return None
    if not raw.isdigit() or int(raw) < 1:
        raise ConfigError(f"{BLAS_THREADS_ENV}={raw!r}: expected a positive integer or 'all'")
    return int(raw)


@contextlib.contextmanager
def run_threads() -> Generator[None, None, None]:
    """Limit the BLAS libraries loaded in this process to :func:`blas_threads` threads while
    the block runs (the MPC's matrices are small: a thread pool only adds wake-up latency and,
    on a shared machine, long tail steps), and restore them afterwards."""
    limit = blas_threads()
    if limit is None:
        yield
        return
    with threadpool_limits(limits=limit, user_api="blas"):
        yield
