"""The status vocabulary under its old name, for the run loop's import: it lives in
:mod:`perl_sumo.records.status` (below ``experiments`` and ``analysis``); import it from there."""

from __future__ import annotations

from perl_sumo.records.status import (
    ABORTED,
    COLLISION,
    DIVERGED,
    EXIT_BAD_INPUT,
    EXIT_CODES_HELP,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_RESULT,
    FAILED,
    KINDS,
    OK,
    counts,
    counts_line,
    exit_code,
    failed,
    from_loop,
    kind,
    with_plant_collisions,
)

__all__ = [
    "ABORTED",
    "COLLISION",
    "DIVERGED",
    "EXIT_BAD_INPUT",
    "EXIT_CODES_HELP",
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_RESULT",
    "FAILED",
    "KINDS",
    "OK",
    "counts",
    "counts_line",
    "exit_code",
    "failed",
    "from_loop",
    "kind",
    "with_plant_collisions",
]
