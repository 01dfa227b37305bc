"""What a CAV-traffic run leaves (:mod:`perl_sumo.experiments.cav_traffic`): its step log, one
row per CAV in the simulation and step, and its events, one per manoeuvre (``events.parquet``),
with its status and metrics."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import pandas as pd

from perl_sumo.platoons.manager import Event
from perl_sumo.sim.sumo.cavs import CavReading

STEP_COLUMNS = (
    "time_s",
    "vehicle_id",
    "platoon_id",
    "role",
    "lane",
    "p_m",
    "v_mps",
    "a_mps2",
    "gap_m",
    "u_mpc_mps",
    "u_cmd_mps",
    "u_applied_mps",
)
"""The step log's columns (``p_m``: the platoon's coordinate, a free CAV's odometer)."""
EVENT_COLUMNS = ("time_s", "vehicle", "platoon", "kind", "reason")
"""``events.parquet``'s columns."""


@dataclass
class CavTrafficResult:
    """What a CAV-traffic run leaves (:func:`~perl_sumo.experiments.cav_traffic.
    run_cav_traffic`)."""

    scenario: str
    controller: str
    error: str
    seed: int
    status: str
    """``ok``, ``collision`` or ``aborted: <reason>``."""
    steps: pd.DataFrame
    """One row per CAV and step (:data:`STEP_COLUMNS`)."""
    events: pd.DataFrame
    """One row per manoeuvre (:data:`EVENT_COLUMNS`)."""
    metrics: dict[str, float] = field(default_factory=dict)
    """``cavs``, ``departed``, ``drawn_share``, ``cav_collisions``, ``near_miss_steps``,
    ``platoons_formed``, ``mean_platoon_size`` (over the steps and platoons), ``max_platoon_size``,
    ``controlled_steps``, ``mpc_fallbacks``, ``mpc_built`` (MPCs built; the others reused),
    ``speed_capped_steps`` (a follower's command above its lane's allowed speed, capped)."""
    message: str = ""

    def write(self, folder: Path | str) -> None:
        """``steps.parquet`` and ``events.parquet`` into ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.steps.to_parquet(folder / "steps.parquet", index=False)
        self.events.to_parquet(folder / "events.parquet", index=False)


class Roles(Protocol):
    """Who is in which platoon (the platoon manager, or simpla's view of a baseline run)."""

    of: dict[str, str]
    """Each member's platoon id."""

    def role(self, vid: str) -> str:
        """``vid``'s role (:data:`~perl_sumo.platoons.manager.ROLES`)."""
        ...


@dataclass
class FixedRoles:
    """:class:`Roles` given for one step: each CAV's platoon id (members, and side joiners the
    platoon they join) and role."""

    of: dict[str, str]
    roles: dict[str, str]

    def role(self, vid: str) -> str:
        return self.roles.get(vid, "free")


class CavStepLog:
    """The columns of :data:`STEP_COLUMNS`, a chunk each step, joined by :meth:`tables`: a tuple
    per column (no column grows long, so no step copies one; a tuple of numbers and strings is
    untracked by Python's garbage collector at its first collection, a list is walked at every
    collection of its generation: 4 ms per middle-generation collection at share 1)."""

    def __init__(self) -> None:
        self.chunks: list[tuple[tuple, ...]] = []
        """Each step's rows: one tuple per column of :data:`STEP_COLUMNS`."""
        self.vehicles: set[str] = set()
        """The CAVs logged so far."""

    def add(
        self,
        time_s: float,
        readings: dict[str, CavReading],
        manager: Roles,
        offset: dict[str, float],
        accelerations: dict[str, float],
        logged: dict[str, tuple[float, float, float]],
    ) -> None:
        """Every CAV of ``readings`` at ``time_s``: its platoon and role (``manager``), its
        position (odometer plus its ``offset``), the controlled ones' lag accelerations and
        commands (``accelerations``, ``logged`` [m/s]: MPC, sent, applied)."""
        vids, rows = list(readings), list(readings.values())
        seen = [r.seen for r in rows]
        of, role, at, lag = manager.of.get, manager.role, offset.get, accelerations.get
        nan3 = (math.nan, math.nan, math.nan)
        commands = [logged.get(x, nan3) for x in vids]
        columns: tuple[list, ...] = (
            [time_s] * len(vids),
            vids,
            [of(x, "") for x in vids],
            [role(x) for x in vids],
            [s.lane for s in seen],
            [r.odometer_m + at(x, 0.0) for x, r in zip(vids, rows, strict=True)],
            [s.speed_mps for s in seen],
            [lag(x, r.a_mps2) for x, r in zip(vids, rows, strict=True)],
            [s.gap_m for s in seen],
            *([c[k] for c in commands] for k in range(3)),  # MPC, sent, applied
        )
        self.chunks.append(tuple(tuple(column) for column in columns))
        self.vehicles.update(vids)

    def tables(self, events: list[Event]) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The step log and ``events`` as tables."""
        chunks = self.chunks
        steps = pd.DataFrame(
            {
                c: list(itertools.chain.from_iterable(chunk[k] for chunk in chunks))
                for k, c in enumerate(STEP_COLUMNS)
            }
        )
        rows = [dataclasses.astuple(e) for e in events]
        return steps, pd.DataFrame(rows, columns=list(EVENT_COLUMNS))
