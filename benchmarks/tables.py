"""The benchmark's machine description, log line and fixed-width tables."""

from __future__ import annotations

import os
import platform
import sys
from importlib import metadata

import numpy as np


def machine() -> dict:
    cpu = platform.processor()
    try:
        cpu = next(
            line.split(":", 1)[1].strip()
            for line in open("/proc/cpuinfo")
            if line.startswith("model name")
        )
    except (OSError, StopIteration):
        pass
    versions = {}
    for pkg in ("perl-sumo", "osqp", "numpy", "scipy", "libsumo", "eclipse-sumo"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "versions": versions,
    }


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def table(rows: list[dict], cols: list[tuple[str, str, str]]) -> str:
    """Rows as a fixed-width table; cols are (key, header, format)."""
    widths = [max(len(h), 8) for _, h, _ in cols]
    out = ["  ".join(h.rjust(w) for (_, h, _), w in zip(cols, widths, strict=True))]
    for r in rows:
        cells = []
        for (key, _, fmt), w in zip(cols, widths, strict=True):
            v = r.get(key)
            cells.append(
                (
                    "-" if v is None or (isinstance(v, float) and np.isnan(v)) else format(v, fmt)
                ).rjust(w)
            )
        out.append("  ".join(cells))
    return "\n".join(out)
