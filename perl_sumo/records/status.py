"""A run's status, one vocabulary for the record, the summaries, the step log, the report and the
CLI's exit code.

- ``ok``: the run ended at its duration and no platoon vehicle collided;
- ``collision``: a platoon vehicle collided (gap = spacing minus the predecessor's length < 0
  on the point-mass plant, SUMO's own collision detection in SUMO): a result, not a failure;
- ``diverged``: the closed loop diverged (a follower beyond 3 x ``v_max``, or NaN);
- ``aborted: <reason>``: the run ended early for another reason (a vehicle left the
  simulation, the platoon could not form);
- ``failed: <error>``: the tool itself failed (an exception, a worker that died).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable

OK = "ok"
COLLISION = "collision"
DIVERGED = "diverged"
ABORTED = "aborted"
FAILED = "failed"
KINDS = (OK, COLLISION, DIVERGED, ABORTED, FAILED)
"""Every kind of status, in the order the summaries count them."""

EXIT_OK = 0
"""Exit code: every run ``ok``."""
EXIT_RESULT = 1
"""Exit code: a run ended ``collision``, ``diverged`` or ``aborted``."""
EXIT_BAD_INPUT = 2
"""Exit code: bad input (configuration, files, options) or an output folder that cannot be
written (a file, read-only, full, a file-size limit, locked by another batch)."""
EXIT_FAILED = 3
"""Exit code: the tool failed on a run (``failed: ...``), or a bug."""
EXIT_INTERRUPTED = 130
"""Exit code: interrupted (SIGINT or SIGTERM); finished runs are kept, a rerun resumes."""

EXIT_CODES_HELP = (
    "exit codes: 0 every run ok; 1 a run ended collision, diverged or aborted; "
    "2 bad input, or an output folder that cannot be written (a file, read-only, full, "
    "locked by another batch); 3 a tool failure (a run failed: rerun with --retry-failed) or "
    "a bug; 130 interrupted (finished runs kept; rerun to resume)"
)
"""The exit codes, as each subcommand's ``--help`` states them."""


def from_loop(status: str) -> str:
    """The status of a run whose closed loop returned ``status`` (``ok`` or ``aborted: ...``,
    with or without the ``aborted:`` prefix): a collision becomes ``collision``, a diverged
    platoon ``diverged``; anything else that ended the run early stays ``aborted: <reason>``."""
    text = " ".join(str(status).split())
    if text == OK:
        return OK
    if text in (COLLISION, DIVERGED) or text.startswith(f"{FAILED}:"):
        return text
    reason = text.removeprefix(f"{ABORTED}:").strip()
    if reason.startswith(COLLISION):
        return COLLISION
    if reason.startswith(("the platoon diverged", DIVERGED)):
        return DIVERGED
    return f"{ABORTED}: {reason}" if reason else ABORTED


def with_plant_collisions(status: str, collisions: int) -> str:
    """``status`` corrected by the plant's collision count: a run whose plant counted a
    collision of a platoon vehicle is ``collision``, never ``ok``."""
    return COLLISION if status == OK and collisions > 0 else status


def failed(error: object) -> str:
    """``failed: <error>`` on one line."""
    return f"{FAILED}: " + " ".join(str(error).split())


def kind(status: object) -> str:
    """The kind of ``status`` (one of :data:`KINDS`); an unknown text counts as ``failed``."""
    head = str(status).split(":", 1)[0].strip()
    return head if head in KINDS else FAILED


def counts(statuses: Iterable[object]) -> dict[str, int]:
    """Runs per kind, every kind present (0 when none)."""
    found = Counter(kind(s) for s in statuses)
    return {k: found.get(k, 0) for k in KINDS}


def counts_line(statuses: Iterable[object]) -> str:
    """``"36 runs: 30 ok, 4 collision, 0 diverged, 2 aborted, 0 failed"``."""
    c = counts(statuses)
    total = sum(c.values())
    return f"{total} run{'s' if total != 1 else ''}: " + ", ".join(f"{n} {k}" for k, n in c.items())


def exit_code(statuses: Iterable[object]) -> int:
    """The CLI's exit code for runs that ended with ``statuses``."""
    c = counts(statuses)
    if c[FAILED]:
        return EXIT_FAILED
    if c[COLLISION] or c[DIVERGED] or c[ABORTED]:
        return EXIT_RESULT
    return EXIT_OK
