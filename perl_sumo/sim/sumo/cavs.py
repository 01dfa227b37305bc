"""The CAVs of a running SUMO simulation: tagged at departure, read every step, commanded while
they are platoon followers.

:class:`CavFleet` is the SUMO side of CAV traffic (:mod:`perl_sumo.experiments.cav_traffic`):
each step it tags the vehicles that departed (:class:`~perl_sumo.platoons.draw.CavDraw`; a
drawn CAV is switched to the CAV vType with ``vehicle.setType``), forgets those that arrived,
and reads every CAV (:class:`CavReading`: lane, odometer, speed, acceleration, the vehicle
directly ahead within the look-ahead and its gap, its route from its current edge, the distance
to the next traffic light when it is red and to its lane's end when the link there has no right
of way). A CAV
under control (a platoon follower or joiner) gets speed mode :data:`FOLLOWER_SPEED_MODE` and
lane-change mode
:data:`~perl_sumo.sim.sumo.modes.LANE_CHANGE_MODE` and is commanded its speed each step; a
platoon leader and a free CAV keep SUMO's speed mode (:data:`FREE_SPEED_MODE`) and change
lanes only strategically (:data:`~perl_sumo.sim.sumo.modes.FORMATION_LANE_CHANGE_MODE`, the
changes their routes need): a CAV that looks for a platoon keeps its lane, so that the CAVs
behind it can catch up (with SUMO's default lane changes a free CAV moves away for speed gain
and the CAVs of one route-file platoon seldom meet on one lane).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from perl_sumo.platoons.draw import CavDraw
from perl_sumo.platoons.seen import ROUTE_EDGES, Seen
from perl_sumo.scenario.schema import Scenario
from perl_sumo.sim.sumo.baselines import default_params, vtype_id, vtype_xml
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.files import find_vtype, read_sumocfg
from perl_sumo.sim.sumo.modes import FORMATION_LANE_CHANGE_MODE, LANE_CHANGE_MODE
from perl_sumo.sim.sumo.signals import RED

FOLLOWER_SPEED_MODE = 88
"""TraCI speed mode of a CAV under control: SUMO applies the commanded speed (no safe-speed,
acceleration or deceleration checks, bits 0-2 off; speed limit disregarded, bit 6 on: the loop
caps the command at the lane's allowed speed itself) except
that it yields where its link has no right of way (bit 3) and brakes for a red light it would
otherwise pass (bit 4). Unlike the one platoon's followers
(:data:`~perl_sumo.sim.sumo.modes.SPEED_MODE` 96, which drive on the priority road), CAV
followers turn across other streams: with mode 96 a left-turning follower of the arterial ran
into oncoming traffic inside the junction (6 collisions at share 1.0)."""
LANE_CHANGE_HEADWAY_S = 1.0
"""A CAV changes into a gap only when a foreign vehicle ahead of it in the target lane is at
least this times its speed away, and one behind it this times that one's speed [s]."""
MEMBER_GAP_M = 2.5
"""... and a vehicle of its own platoon (under the same MPC) this far [m] (both beyond the rear
vehicle's minGap: SUMO's neighbour distance)."""
LANE_CHANGE_HOLD_S = 0.5
"""How long SUMO holds a commanded lane change [s]."""
FREE_SPEED_MODE = 31
"""SUMO's default speed mode (every check on), given back to a CAV released from control."""


@dataclass(slots=True)
class CavReading:
    """One CAV at one step, as SUMO reports it (read only; not ``frozen``, as
    :class:`~perl_sumo.platoons.seen.Seen`)."""

    seen: Seen
    """What the platoon manager needs (lane, speed, vehicle ahead and gap, route)."""
    odometer_m: float
    """Distance driven along its route (``vehicle.getDistance``) [m]."""
    a_mps2: float
    """SUMO's acceleration over the last step [m/s^2]."""
    length_m: float
    """Its length [m]."""
    allowed_mps: float
    """The speed it may drive on its lane (the lane's limit times its speed factor) [m/s]."""


READ_VARS = (
    "VAR_LANE_ID",
    "VAR_LEADER",
    "VAR_ROUTE_INDEX",
    "VAR_NEXT_LINKS",
    "VAR_LANEPOSITION",
    "VAR_SPEED",
    "VAR_DISTANCE",
    "VAR_ACCELERATION",
    "VAR_LENGTH",
    "VAR_ALLOWED_SPEED",
    "VAR_ROAD_ID",
    "VAR_LANE_INDEX",
)
"""What :meth:`CavFleet.read` subscribes to for each CAV (TraCI constants' names): the leader
within the look-ahead (``("", -1)`` or ``None``: none; its distance is from the CAV's front plus
its minGap to the other's rear) and the rest of :class:`CavReading`; ``VAR_ROAD_ID`` and
``VAR_LANE_INDEX`` as well because simpla reads its own subscription of a CAV (these, the lane and
the speed), which ours replaces."""


class CavFleet:
    """The CAVs in one SUMO simulation (module doc).

    Parameters
    ----------
    backend
        The running simulation.
    draw
        Which departing vehicles are CAVs.
    lookahead_m
        How far ahead the vehicle directly ahead is looked for [m].
    vtype
        The vType a drawn CAV is switched to (default ``cavs.vtype``); with ``retype_named``
        the CAVs named by their vType too (a baseline's vType).
    """

    def __init__(
        self,
        backend: SumoBackend,
        draw: CavDraw,
        lookahead_m: float,
        vtype: str | None = None,
        retype_named: bool = False,
    ):
        self.backend = backend
        self.draw = draw
        self.lookahead_m = lookahead_m
        self.vtype = draw.cfg.vtype if vtype is None else vtype
        self.retype_named = retype_named
        self.ids: list[str] = []
        """The CAVs in the simulation, in departure order."""
        self.drawn_ids: set[str] = set()
        """The CAVs switched to the CAV vType (drawn, not named by vType)."""
        self.departed = 0
        """Vehicles that departed so far (all, CAVs or not)."""
        self.mode: dict[str, str] = {}
        """Each CAV's modes: ``controlled``, ``leader`` or ``free``."""
        self._routes: dict[str, tuple[str, ...]] = {}
        self._min_gap: dict[str, float] = {}
        self._lane_lengths: dict[str, float] = {}
        self._signals: bool | None = None  # whether the network has traffic lights

    def update(self) -> None:
        """Tag the step's departures, forget the arrivals."""
        api = self.backend.api
        departed = list(api.simulation.getDepartedIDList())
        self.departed += len(departed)
        pairs = [(vid, api.vehicle.getTypeID(vid)) for vid in departed]
        for vid, drawn in self.draw.pick(pairs):
            if drawn or self.retype_named:
                api.vehicle.setType(vid, self.vtype)
            if drawn:
                self.drawn_ids.add(vid)
            self.ids.append(vid)
            api.vehicle.setLaneChangeMode(vid, FORMATION_LANE_CHANGE_MODE)
            self.mode[vid] = "free"
            self._routes[vid] = tuple(api.vehicle.getRoute(vid))
            self._min_gap[vid] = api.vehicle.getMinGap(vid)
        arrived = set(api.simulation.getArrivedIDList())
        if arrived:
            self.ids = [vid for vid in self.ids if vid not in arrived]
            for vid in arrived:
                self.mode.pop(vid, None)
                self._routes.pop(vid, None)
                self._min_gap.pop(vid, None)

    def read(self) -> dict[str, CavReading]:
        """Every CAV in the simulation now (those still to be inserted are skipped), from one
        subscription per CAV (:data:`READ_VARS`, made at its first read) and its next light
        (not asked on a network without traffic lights)."""
        api, out = self.backend.api, {}
        vehicle, tc = api.vehicle, self.backend.tc
        results = vehicle.getAllSubscriptionResults()
        if self._signals is None:  # (a network without traffic lights has no next one)
            self._signals = api.trafficlight.getIDCount() > 0
        next_tls, signals = vehicle.getNextTLS, self._signals
        routes, min_gap = self._routes, self._min_gap
        lane_id, leader, index, next_links = (
            tc.VAR_LANE_ID,
            tc.VAR_LEADER,
            tc.VAR_ROUTE_INDEX,
            tc.VAR_NEXT_LINKS,
        )
        position, speed, distance = tc.VAR_LANEPOSITION, tc.VAR_SPEED, tc.VAR_DISTANCE
        acceleration, length, allowed = tc.VAR_ACCELERATION, tc.VAR_LENGTH, tc.VAR_ALLOWED_SPEED
        for vid in self.ids:
            r = results.get(vid)
            if r is None or distance not in r:  # (simpla subscribes a CAV at departure)
                self.backend.subscribe_vehicle(vid, self._read_vars, self.lookahead_m)
                r = vehicle.getSubscriptionResults(vid)
            lane = r[lane_id]
            if not lane:  # teleporting or not yet on the road
                continue
            found = r[leader]
            ahead, gap = ("", math.inf) if not found or not found[0] else found
            gap += min_gap[vid]  # SUMO's distance is from the front plus minGap
            at = max(r[index], 0)
            upcoming = next_tls(vid) if signals else ()  # (no subscription gives its tuple)
            red = math.inf
            if upcoming and upcoming[0][3] in RED:
                red = float(upcoming[0][2])
            links = r[next_links]
            must_yield = math.inf
            if links and not links[0][1]:  # the link at its lane's end has no right of way
                must_yield = self._lane_length(lane) - r[position]
            edges = routes[vid][at : at + ROUTE_EDGES + 1]
            seen = Seen(
                lane,
                r[speed],
                str(ahead),
                float(gap),
                edges,
                red,
                must_yield,
                r[position],
                r[length],
            )
            out[vid] = CavReading(seen, r[distance], r[acceleration], r[length], r[allowed])
        return out

    @property
    def _read_vars(self) -> list[int]:
        tc = self.backend.tc
        return [getattr(tc, name) for name in READ_VARS]

    def _lane_length(self, lane: str) -> float:
        length = self._lane_lengths.get(lane)
        if length is None:
            length = self._lane_lengths[lane] = self.backend.api.lane.getLength(lane)
        return length

    def front(self, vid: str) -> tuple[float, float, float]:
        """A vehicle's speed, acceleration and length (a foreign vehicle ahead of a follower)."""
        vehicle = self.backend.api.vehicle
        return vehicle.getSpeed(vid), vehicle.getAcceleration(vid), vehicle.getLength(vid)

    def set_modes(self, modes: Iterable[tuple[str, str]]) -> None:
        """Give each (CAV, mode) pair's CAV its SUMO modes where they changed (module doc)."""
        vehicle = self.backend.api.vehicle
        for vid, mode in modes:
            if self.mode.get(vid) == mode:
                continue
            if mode == "controlled":
                vehicle.setSpeedMode(vid, FOLLOWER_SPEED_MODE)
                vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE)
            else:
                vehicle.setSpeed(vid, -1.0)  # SUMO drives it again
                vehicle.setSpeedMode(vid, FREE_SPEED_MODE)
                vehicle.setLaneChangeMode(vid, FORMATION_LANE_CHANGE_MODE)
            self.mode[vid] = mode

    def command(self, speeds: Iterable[tuple[str, float]]) -> None:
        """Command the controlled CAVs' speeds [m/s] for the coming step."""
        set_speed = self.backend.api.vehicle.setSpeed
        for vid, speed in speeds:
            set_speed(vid, speed)

    def target_gaps_free(
        self, targets: Mapping[str, int], platoon_of: Mapping[str, str]
    ) -> dict[str, bool]:
        """Whether each CAV of ``targets`` (CAV -> lane index on its edge, an adjacent lane) has
        its gap there free: the vehicles ahead and behind it in that lane (SUMO's
        ``getNeighbors``) at least :data:`MEMBER_GAP_M` away when they are of its own platoon
        (``platoon_of``), else :data:`LANE_CHANGE_HEADWAY_S` times the rear one's speed (beyond
        the rear one's minGap)."""
        vehicle, out = self.backend.api.vehicle, {}
        for vid, index in targets.items():
            right = index < vehicle.getLaneIndex(vid)
            own, speed = platoon_of.get(vid), vehicle.getSpeed(vid)
            free = True
            for leaders in (True, False):
                mode = int(right) | (2 if leaders else 0)
                for other, dist in vehicle.getNeighbors(vid, mode):
                    if own is not None and platoon_of.get(other) == own:
                        need = MEMBER_GAP_M
                    else:
                        rear = speed if leaders else vehicle.getSpeed(other)
                        need = LANE_CHANGE_HEADWAY_S * rear
                    free = free and dist >= need
            out[vid] = free
        return out

    def change_lanes(self, commands: Iterable[tuple[str, int]]) -> None:
        """Command each (CAV, lane index) pair's lane change (SUMO carries it out at its next
        step: lane-change mode 0 does not check the gaps, :meth:`target_gaps_free` did)."""
        change = self.backend.api.vehicle.changeLane
        for vid, index in commands:
            change(vid, index, LANE_CHANGE_HOLD_S)

    def collisions(self) -> list[tuple[str, str]]:
        """``(collider, victim)`` of each collision SUMO reports this step with a CAV in it
        (``simulation.getCollisions``: the entries of its collision output)."""
        mode = self.mode
        return [
            (c.collider, c.victim)
            for c in self.backend.api.simulation.getCollisions()
            if c.collider in mode or c.victim in mode
        ]


def baseline_vtype_file(scenario: Scenario, model: str, sumocfg: Path, folder: Path) -> Path:
    """The additional file defining the baseline's vType: ``cavs.vtype``'s attributes from the
    configuration's files with ``model`` as car-following model, its parameters matched to the
    scenario's spacing policy at the leader's ``speed_mps`` (as the one-platoon baselines')."""
    assert scenario.sumo is not None and scenario.sumo.cavs is not None
    base = find_vtype(read_sumocfg(sumocfg), scenario.sumo.cavs.vtype) or {}
    params = default_params(model, scenario.spacing_rule, scenario.leader.speed_mps)
    path = folder / f"{vtype_id(model)}.add.xml"
    path.write_text(vtype_xml(vtype_id(model), base, model, params))
    return path
