"""The ``simpla`` baseline's side of a CAV-traffic run (:mod:`perl_sumo.experiments.cav_traffic`):
its files and, each step, the platoons and roles simpla gave the CAVs (read from their vTypes,
:mod:`perl_sumo.sim.sumo.simpla`) as the step log's ``platoon_id`` and ``role`` and as events (a
CAV's role changing: ``join`` when it starts to catch up, ``joined`` when it follows, ``form``
when it leads, ``leave`` when it is free again; reason ``simpla``)."""

from __future__ import annotations

from pathlib import Path

from perl_sumo.experiments.cav_log import FixedRoles
from perl_sumo.platoons.manager import Event
from perl_sumo.scenario.schema import Scenario
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.cavs import CavReading
from perl_sumo.sim.sumo.simpla import SIMPLA, Simpla, simpla_config, simpla_vtype_xml

KINDS = {"joining": "join", "follower": "joined", "leader": "form", "free": "leave"}
"""The event of a CAV's new role."""


def simpla_files(scenario: Scenario, sumocfg: Path, folder: Path) -> tuple[Path, Path]:
    """simpla's vType file (for SUMO) and configuration (for simpla), written into ``folder``."""
    vtypes, config = folder / "simpla.add.xml", folder / "simpla.cfg.xml"
    vtypes.write_text(simpla_vtype_xml(scenario, sumocfg))
    config.write_text(simpla_config(scenario))
    return vtypes, config


class SimplaPlatoons:
    """What simpla did at each step (module doc)."""

    def __init__(self, simpla: Simpla, backend: SumoBackend):
        self.simpla = simpla
        self.backend = backend
        self.events: list[Event] = []
        self.last: dict[str, tuple[str, str]] = {}
        """Each CAV's (platoon id, role) at the last step."""

    def step(self, time_s: float, readings: dict[str, CavReading]) -> tuple[FixedRoles, list[int]]:
        """The roles of the CAVs of ``readings`` now, and the size of each platoon of two or
        more (events appended)."""
        get_type = self.backend.api.vehicle.getTypeID
        now = self.simpla.roles({vid: get_type(vid) for vid in readings})
        for vid, (pid, role) in now.items():
            if role != self.last.get(vid, ("", "free"))[1]:
                self.events.append(Event(time_s, vid, pid, KINDS[role], SIMPLA))
        self.last = now
        sizes: dict[str, int] = {}
        for pid, _ in now.values():
            if pid:
                sizes[pid] = sizes.get(pid, 0) + 1
        of = {vid: pid for vid, (pid, _) in now.items() if pid}
        roles = FixedRoles(of, {vid: role for vid, (_, role) in now.items()})
        return roles, [n for n in sizes.values() if n > 1]
