"""What a run's record says of the process that made it: the installed versions of the packages
that shape its numbers, and the process's peak memory."""

from __future__ import annotations

import functools
import sys
from importlib import metadata

VERSIONS = ("perl-sumo", "eclipse-sumo", "libsumo", "numpy", "osqp")


@functools.cache  # read once per process: a reused batch worker pays it once
def _installed_versions() -> tuple[tuple[str, str], ...]:
    out = []
    for pkg in VERSIONS:
        try:
            out.append((pkg, metadata.version(pkg)))
        except metadata.PackageNotFoundError:
            out.append((pkg, "not installed"))
    return tuple(out)


def versions() -> dict[str, str]:
    """Installed versions of perl-sumo and the packages that shape its numbers."""
    return dict(_installed_versions())


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far [MiB] (``getrusage``'s ``ru_maxrss``);
    NaN where the ``resource`` module is missing (Windows)."""
    try:
        import resource  # POSIX only: an optional module, imported where used
    except ImportError:
        return float("nan")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024**2 if sys.platform == "darwin" else peak / 1024  # bytes / KiB
