"""SUMO before ``t_0``: stepping it while remembering the departures, and giving up when waiting
for the platoon is hopeless (``wait_timeout_s``, or the simulation ending)."""

from __future__ import annotations

from perl_sumo.errors import PlantError
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.modes import FORMATION_LANE_CHANGE_MODE

EPS_S = 1e-9
"""Tolerance of SUMO time comparisons [s]."""


class Warmup:
    """SUMO stepped before the platoon is placed.

    Parameters
    ----------
    backend
        The running simulation.
    sumo
        The scenario's SUMO block: ``depart_s``, ``wait_timeout_s`` and, for a take-over, which
        vehicles are platoon members (``leader``, ``followers``, ``follower_prefix``,
        ``follower_vtype``).
    """

    def __init__(self, backend: SumoBackend, sumo: SumoScenario):
        self.backend = backend
        self.sumo = sumo
        self.departed: list[str] = []
        """The vehicles that departed so far, in order."""
        self.types: dict[str, str] = {}
        """With ``follower_vtype``: the vType of each departed vehicle."""

    def advance(self) -> None:
        """One SUMO step, remembering the departures (in order) and, with ``follower_vtype``,
        their vTypes; a take-over's members get lane-change mode
        :data:`~perl_sumo.sim.sumo.modes.FORMATION_LANE_CHANGE_MODE` as they depart."""
        api = self.backend.api
        self.backend.step()
        departed = api.simulation.getDepartedIDList()
        self.departed += departed
        if self.sumo.follower_vtype:
            for vid in departed:
                try:
                    self.types[vid] = api.vehicle.getTypeID(vid)
                except self.backend.errors:
                    pass  # arrived in the step it departed: never a follower
        if self.sumo.leader:  # a platoon member keeps its lane from its departure on
            for vid in departed:
                if self.member(vid):
                    try:
                        api.vehicle.setLaneChangeMode(vid, FORMATION_LANE_CHANGE_MODE)
                    except self.backend.errors:
                        pass  # arrived in the step it departed

    def member(self, vid: str) -> bool:
        """Whether departed vehicle ``vid`` may be taken over as a platoon vehicle."""
        sumo = self.sumo
        if vid == sumo.leader or vid in sumo.followers:
            return True
        if sumo.follower_vtype:
            return self.types.get(vid) == sumo.follower_vtype
        return bool(sumo.follower_prefix) and vid.startswith(sumo.follower_prefix)

    def run_until(self, t_s: float) -> None:
        """Step until SUMO's time is ``t_s`` [s]."""
        while self.backend.api.simulation.getTime() < t_s - EPS_S:
            self.advance()

    def wait(self, what: str) -> None:
        """Step once while waiting for ``what``; raise once waiting is hopeless.

        Raises
        ------
        PlantError
            ``wait_timeout_s`` after ``depart_s`` has passed, or the simulation ended.
        """
        sim = self.backend.api.simulation
        now = sim.getTime()
        if now > self.sumo.depart_s + self.sumo.wait_timeout_s + EPS_S:
            raise PlantError(
                f"gave up waiting for {what} at SUMO time {now:.1f} s "
                f"(wait_timeout_s = {self.sumo.wait_timeout_s:g} s after depart_s)"
            )
        if sim.getMinExpectedNumber() == 0 or 0 <= sim.getEndTime() <= now + EPS_S:
            raise PlantError(f"the SUMO simulation ended at {now:.1f} s while waiting for {what}")
        self.advance()
