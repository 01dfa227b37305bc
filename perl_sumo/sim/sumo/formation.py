"""Taking over vehicles in SUMO as the platoon: waiting for them to depart and to form a platoon
(one lane, in order, gaps, no intruder), then taking control of them.

:class:`TakeOver` is used by :class:`~perl_sumo.sim.sumo.placement.Placement` (whose module
doc describes the take-over). :func:`formation_problem` is what it waits on (bounded by
``formation_timeout_s``):
the platoon is formed when every member is driving off junctions, each follower's predecessor
is on its lane or its best continuation (no lane change needed), each follower is behind its
predecessor along its route, each front-to-front spacing is within ``gap_tolerance_m`` of the
reference spacing, and the vehicle directly ahead of each follower (``vehicle.getLeader``) is
its predecessor: no foreign vehicle inside.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from perl_sumo.errors import PlantError
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.modes import set_platoon_modes
from perl_sumo.sim.sumo.warmup import EPS_S, Warmup

NOT_REACHABLE_M = 1e6
"""A driving distance at or beyond this is SUMO's "not reachable on the route" [m]."""
LEADER_SEARCH_MARGIN_M = 1.0
"""Beyond the spacing to its predecessor, how far ahead of a follower a foreign vehicle is
looked for [m]."""


def follows_lane_of(vehicle_api: Any, vid: str, pred: str) -> bool:
    """Whether ``pred`` is on ``vid``'s lane or on its best continuation (no lane change)."""
    lane, target = vehicle_api.getLaneID(vid), vehicle_api.getLaneID(pred)
    for entry in vehicle_api.getBestLanes(vid):
        if entry[0] == lane:
            return target == lane or target in entry[5]
    return False


def formation_problem(
    vehicle_api: Any, ids: Sequence[str], spacing_m: float, tolerance_m: float
) -> tuple[str | None, list[float]]:
    """What keeps ``ids`` (leader first, all present) from being a formed platoon (``None``:
    formed), and each vehicle's front-to-front distance to the leader along its route [m]."""
    if any(vehicle_api.getRoadID(vid).startswith(":") for vid in ids):
        return "a vehicle is on a junction", []
    road, pos = vehicle_api.getRoadID(ids[0]), vehicle_api.getLanePosition(ids[0])
    lane_index = vehicle_api.getLaneIndex(ids[0])
    dist = [0.0]
    for j in range(1, len(ids)):
        vid, pred = ids[j], ids[j - 1]
        if not follows_lane_of(vehicle_api, vid, pred):
            return (
                f"follower '{vid}' (lane '{vehicle_api.getLaneID(vid)}') is not on the lane of "
                f"its predecessor '{pred}' ('{vehicle_api.getLaneID(pred)}')"
            ), []
        d = vehicle_api.getDrivingDistance(vid, road, pos, lane_index)
        if not dist[-1] < d < NOT_REACHABLE_M:
            return (
                f"follower '{vid}' is not behind '{pred}' along its route "
                f"(distance to the leader {d:.1f} m)"
            ), []
        dist.append(d)
    for j in range(1, len(ids)):
        vid, pred = ids[j], ids[j - 1]
        spacing = dist[j] - dist[j - 1]
        ahead = vehicle_api.getLeader(vid, spacing + LEADER_SEARCH_MARGIN_M)
        if ahead and ahead[0] and ahead[0] != pred:
            return f"vehicle '{ahead[0]}' is between '{pred}' and '{vid}'", []
        if abs(spacing - spacing_m) > tolerance_m:
            return (
                f"spacing {spacing:.1f} m of '{vid}' behind '{pred}' is not within "
                f"{tolerance_m:g} m of {spacing_m:g} m"
            ), []
    return None, dist


class TakeOver:
    """Vehicles of the configuration's demand taken over as the platoon.

    Parameters
    ----------
    backend
        The running simulation.
    warmup
        SUMO stepped while waiting (its departures tell the members).
    sumo
        The scenario's SUMO block: ``leader``, ``followers`` (or ``follower_prefix`` /
        ``follower_vtype``), ``gap_tolerance_m``, ``formation_timeout_s``.
    n_followers
        Number of followers I.
    spacing_m
        The front-to-front spacing the platoon must have formed [m].
    dt_s
        SUMO's step [s].
    free_leader, native_followers
        Whether the leader and the followers keep SUMO's speed mode.
    baseline_vtype
        The vType the followers are switched to (a baseline's), else ``None``.
    """

    def __init__(
        self,
        backend: SumoBackend,
        warmup: Warmup,
        sumo: SumoScenario,
        n_followers: int,
        spacing_m: float,
        dt_s: float,
        free_leader: bool,
        native_followers: bool,
        baseline_vtype: str | None,
    ):
        self.backend = backend
        self.warmup = warmup
        self.sumo = sumo
        self.n = n_followers
        self.spacing_m = spacing_m
        self.dt_s = dt_s
        self.free_leader = free_leader
        self.native_followers = native_followers
        self.baseline_vtype = baseline_vtype

    def members(self) -> list[str]:
        """Wait until the leader and the I followers all drive; their ids, leader first.

        Raises
        ------
        PlantError
            A member left the simulation first, or waiting was hopeless.
        """
        api = self.backend.api
        while True:
            present = set(api.vehicle.getIDList())
            wanted = self._candidates()
            missing = [vid for vid in wanted if vid not in present]
            for vid in wanted:
                if vid in self.warmup.departed and vid not in present:
                    raise PlantError(
                        f"vehicle '{vid}' left the simulation before the "
                        f"take-over at SUMO time {api.simulation.getTime():.1f} s"
                    )
            if len(wanted) == self.n + 1 and not missing:
                return wanted
            self.warmup.wait(self._awaited(wanted, missing))

    def formed(self, ids: list[str], present_sumo_s: float) -> np.ndarray:
        """Wait (at most ``formation_timeout_s`` after ``present_sumo_s``) until ``ids`` form
        a platoon (:func:`formation_problem`); each one's front-to-front distance along its
        route to the leader, shape ``(I + 1,)`` [m].

        Raises
        ------
        PlantError
            The platoon did not form in time, or a member left the simulation.
        """
        api = self.backend.api
        problem = None
        while True:
            for vid in ids:
                if vid not in set(api.vehicle.getIDList()):
                    raise PlantError(
                        f"platoon did not form ({problem}; then vehicle '{vid}' left the "
                        f"simulation at SUMO time {api.simulation.getTime():.1f} s)"
                    )
            problem, dist = formation_problem(
                api.vehicle, ids, self.spacing_m, self.sumo.gap_tolerance_m
            )
            if problem is None:
                return np.asarray(dist)
            now = api.simulation.getTime() - self.dt_s
            if now >= present_sumo_s + self.sumo.formation_timeout_s - EPS_S:
                raise PlantError(
                    f"platoon did not form ({problem}; at SUMO time {now:.1f} s, "
                    f"formation_timeout_s = {self.sumo.formation_timeout_s:g} s)"
                )
            self.warmup.wait(f"the platoon to form ({problem})")

    def take(self, ids: list[str]) -> None:
        """Take control of the formed platoon ``ids``: its modes and the followers' vType."""
        api = self.backend.api
        for j, vid in enumerate(ids):
            set_platoon_modes(api, j, vid, self.free_leader, self.native_followers)
            if j and self.baseline_vtype is not None:
                api.vehicle.setType(vid, self.baseline_vtype)

    def _awaited(self, wanted: list[str], missing: list[str]) -> str:
        """What the take-over waits for, in words."""
        match = (
            f"of vType '{self.sumo.follower_vtype}'"
            if self.sumo.follower_vtype
            else f"with id prefix '{self.sumo.follower_prefix}'"
        )
        if missing:
            return f"vehicle '{missing[0]}' to depart"
        if len(wanted) <= self.n:
            return f"{self.n - len(wanted) + 1} more vehicle(s) {match} to depart"
        return "the platoon"

    def _candidates(self) -> list[str]:
        """The platoon as far as known: the leader and the first I followers departed."""
        sumo = self.sumo
        if sumo.followers:
            return [sumo.leader, *sumo.followers]
        types = self.warmup.types
        found = [
            vid
            for vid in self.warmup.departed  # follower_prefix "" with a vType
            if vid.startswith(sumo.follower_prefix)
            and vid != sumo.leader
            and (not sumo.follower_vtype or types.get(vid) == sumo.follower_vtype)
        ]
        return [sumo.leader, *found[: self.n]]
