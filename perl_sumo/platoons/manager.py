"""The platoon manager: forms and maintains platoons of CAVs from what is observed of them.

Pure logic, fed each step by one :class:`Seen` per CAV in the simulation (lane, speed, the
vehicle directly ahead on its lane and the gap to it, the next edges of its route) through
:meth:`PlatoonManager.update`, which returns the step's :class:`Event` s. What it decides, in
this order every step:

1. A member that left the simulation leaves its platoon (``exit``); a platoon whose leader
   left is led by the next member.
2. A follower whose route diverges from its predecessor's within the next
   :data:`ROUTE_EDGES` edges (an off-ramp, a turn) leaves (``leave``, role ``leaving`` until it
   is off its former predecessor's edge or that one is gone); the members behind it go on as a
   platoon of their own (``split``).
   Side joins under way (middle and front joins, :mod:`~perl_sumo.platoons.joins`) renumber
   their platoons or are given up.
3. A follower with a red light between it and its predecessor splits off at once with the
   members behind it (``split``, reason ``red_light``): as the leader of the part behind, SUMO
   stops it at the light, and the part rejoins after green by catching up. So does a follower
   with a link without right of way between it and its predecessor (reason ``yield``: a left
   turn on a minor green, a side street, a ramp's merge): SUMO's junction model takes it
   across, as a free vehicle or a leader (a speed-commanded CAV that joined a vehicle across
   the junction held its catch-up speed through the oncoming traffic of a left turn).
   A follower with a foreign vehicle (or none) directly ahead instead of its predecessor, for
   ``split_time_s`` on end, splits off with the members behind it (``split``, reason
   ``intruder``; a part of one vehicle is free, the event's platoon empty); so does a
   follower whose gap stays above ``split_gap_m`` (``gap``) and a joining CAV that falls back
   beyond ``catchup_dist_m`` for ``split_time_s`` (``abandon``). A platoon whose followers are
   on another lane than its leader changes lanes as a unit, waits or splits
   (:mod:`~perl_sumo.platoons.lanes`; its followers are not split otherwise meanwhile, nor is a
   follower opening a gap for a middle join for its gap); side joiners in place change lanes.
4. A joining CAV within ``join_gap_m`` of its predecessor is a follower (``joined``).
5. Tail joins: a free CAV or a platoon's leader (with its followers) whose vehicle directly
   ahead in its lane (SUMO's leader, which follows the lanes of its route across junctions) is
   a CAV within ``catchup_dist_m``, on a compatible route, joins at
   the tail if the joined platoon stays within ``max_platoon_size``, it is not inside a
   junction and no red light or link without right of way is between them (``join``; a free
   CAV ahead
   forms a new platoon with it, ``form``). The joiner is ``joining`` until step 4. A vehicle
   split off does not join at a tail for ``split_time_s`` (no split-join flicker). Then the
   free CAVs beside a platoon start their middle and front joins (the ``cavs.joins`` options).

A platoon of one vehicle is dissolved (``dissolve``): the vehicle is free. Vehicles are taken in
their id order, so the decisions do not depend on the order SUMO lists them in.

Refusal: nothing here is refused; CAVs that never come within ``catchup_dist_m`` of one another
on one lane and route simply stay free (and are logged ``free``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from perl_sumo.platoons.joins import SideJoins
from perl_sumo.platoons.lanes import LaneChanges, lane_targets
from perl_sumo.platoons.seen import ROUTE_EDGES, Seen, routes_agree
from perl_sumo.scenario.sumo_block import CavConfig

__all__ = ["ROUTE_EDGES", "Event", "PlatoonManager", "Seen", "routes_agree"]

TIME_EPS_S = 1e-9
"""Times within this are the same [s] (the steps are whole milliseconds)."""
ROLES = ("leader", "follower", "joining", "leaving", "free")
"""A CAV's role at a step (the step log's ``role``)."""
KINDS = (
    "form",
    "join",
    "joined",
    "split",
    "leave",
    "exit",
    "dissolve",
    "lane_change",
    "lane_change_wait",
    "open_gap",
    "join_middle",
    "join_front",
    "join_abandon",
)
"""The manager's event kinds."""


@dataclass(frozen=True)
class Event:
    """One manoeuvre: a row of ``events.parquet``."""

    time_s: float
    """Simulation time [s]."""
    vehicle: str
    """The CAV it concerns."""
    platoon: str
    """The platoon it concerns (the new one for ``form``, ``split``; empty for none)."""
    kind: str
    """One of :data:`KINDS`."""
    reason: str = ""
    """Why (``split``: ``intruder``, ``gap``, ``abandon``, ``leave``, ``red_light``,
    ``yield``, ``lane_change``; ``join_abandon``: :mod:`~perl_sumo.platoons.joins`)."""


class PlatoonManager:
    """Platoons of CAVs formed and maintained from observations (module doc).

    Parameters
    ----------
    cfg
        The scenario's ``sumo.cavs`` block (max size, catch-up distance, join and split gaps
        and time).
    dt_s
        The step [s] (timers count steps).
    """

    def __init__(
        self,
        cfg: CavConfig,
        dt_s: float,
        spacing: Callable[[float], float] | None = None,
        d_min_m: float = 0.0,
    ):
        if spacing is None and set(cfg.joins) - {"tail"}:
            raise ValueError("middle and front joins need the desired spacing")
        self.cfg = cfg
        self.dt_s = dt_s
        self.platoons: dict[str, list[str]] = {}
        """Platoon id -> its members, leader first."""
        self.of: dict[str, str] = {}
        """CAV -> its platoon id (members only)."""
        self.joining: set[str] = set()
        """Members still catching up."""
        self.leaving: dict[str, str] = {}
        """CAVs that left a platoon -> their former predecessor."""
        self.events: list[Event] = []
        """Every event so far."""
        self._ids = itertools.count()
        self._timers: dict[tuple[str, str], int] = {}
        self._persist = max(1, math.ceil(cfg.split_time_s / dt_s - 1e-9))
        self._barred: dict[str, float] = {}  # split off: the time from which it may join
        self.lanes = LaneChanges(cfg.lane_change_wait_s, dt_s)
        """The platoons waiting to change lanes (:mod:`~perl_sumo.platoons.lanes`)."""
        self.lane_commands: list[tuple[str, int]] = []
        """The step's lane changes to command: (follower, lane index on its edge)."""
        self._changing: set[str] = set()  # followers of platoons changing lanes this step
        self.side = SideJoins(self, spacing or (lambda v: math.nan), d_min_m)
        """The middle and front joins under way (:mod:`~perl_sumo.platoons.joins`)."""

    # ------------------------------------------------------------------ reading

    def role(self, vid: str) -> str:
        """``vid``'s role (:data:`ROLES`)."""
        pid = self.of.get(vid)
        if pid is None:
            if vid in self.leaving:
                return "leaving"
            return "joining" if vid in self.side.merging else "free"
        if self.platoons[pid][0] == vid:
            return "leader"
        return "joining" if vid in self.joining else "follower"

    def predecessor(self, vid: str) -> str:
        """The member ahead of follower ``vid`` in its platoon (empty: a leader or free)."""
        pid = self.of.get(vid)
        if pid is None:
            return ""
        members = self.platoons[pid]
        i = members.index(vid)
        return members[i - 1] if i else ""

    # ------------------------------------------------------------------ the step

    def lane_targets(self, seen: Mapping[str, Seen]) -> dict[str, int]:
        """Follower -> the lane index it is to change to, to follow its leader
        (:func:`~perl_sumo.platoons.lanes.lane_targets`): whose target gaps the caller checks
        for :meth:`update`."""
        return {**lane_targets(self.platoons, seen), **self.side.targets(seen)}

    @property
    def claims(self) -> dict[str, str]:
        """CAV -> the platoon it is in or joins from the side (whose members' gaps to it a lane
        change check takes as its own platoon's)."""
        merging = self.side.merging
        if not merging:  # (every step's log asks: no copy then; read only)
            return self.of
        return {**self.of, **{vid: m.pid for vid, m in merging.items()}}

    def may_join(self, time_s: float, vid: str) -> bool:
        """Whether free CAV ``vid`` may join (not leaving, not split off within
        ``split_time_s``)."""
        return vid not in self.leaving and self._barred.get(vid, -math.inf) <= time_s

    def bar(self, time_s: float, vid: str) -> None:
        """``vid`` may not join for ``split_time_s``."""
        self._barred[vid] = time_s + self.cfg.split_time_s - TIME_EPS_S

    def update(
        self, time_s: float, seen: Mapping[str, Seen], free: Mapping[str, bool] | None = None
    ) -> list[Event]:
        """Apply a step's observations ``seen`` (every CAV in the simulation) at ``time_s``;
        ``free``: whether each of :meth:`lane_targets`' followers has its target gap free
        (none given: none free); the step's events (module doc). The lane changes to command
        are then in :attr:`lane_commands`."""
        start = len(self.events)
        self._exits(time_s, seen)
        self._leaves(time_s, seen)
        self.side.progress(time_s, seen)
        targets = lane_targets(self.platoons, seen)
        busy = {pid for pid, members in self.platoons.items() if targets.keys() & members}
        self._changing = {vid for pid in busy for vid in self.platoons[pid]}
        self._splits(time_s, seen)
        self._lane_changes(time_s, seen, free or {})
        self.lane_commands += self.side.lane_commands(time_s, seen, free or {})
        self._joined(time_s, seen)
        self._tail_joins(time_s, seen)
        self.side.start(time_s, seen, busy)
        live = set(self.of) | set(self.leaving)
        self._timers = {key: n for key, n in self._timers.items() if key[0] in live}
        return self.events[start:]

    def record(self, time_s: float, vid: str, pid: str, kind: str, reason: str = "") -> None:
        self.events.append(Event(time_s, vid, pid, kind, reason))

    def _exits(self, time_s: float, seen: Mapping[str, Seen]) -> None:
        for vid in sorted(v for v in self.leaving if v not in seen):
            del self.leaving[vid]
        for vid, pid in sorted(self.of.items()):
            if vid not in seen:
                self.record(time_s, vid, pid, "exit")
                self._remove(time_s, vid)
        for vid, before in sorted(self.leaving.items()):
            if before not in seen or seen[before].edge != seen[vid].edge:
                del self.leaving[vid]

    def _leaves(self, time_s: float, seen: Mapping[str, Seen]) -> None:
        for vid in sorted(self.of):
            if vid not in self.of:
                continue
            ahead = self.predecessor(vid)
            if ahead and not routes_agree(seen[vid].route, seen[ahead].route):
                pid = self.of.pop(vid)
                members = self.platoons[pid]
                i = members.index(vid)
                back = members[i + 1 :]
                del members[i:]
                self.joining.discard(vid)
                self.record(time_s, vid, pid, "leave")
                self.leaving[vid] = ahead
                if back:  # the members behind go on as a platoon of their own
                    self._cut(time_s, back, "leave")
                self._dissolve_if_alone(time_s, pid)

    def _splits(self, time_s: float, seen: Mapping[str, Seen]) -> None:
        cfg, opening = self.cfg, self.side.opening  # (a gap opened: no gap split)
        for vid in sorted(self.of):
            ahead = self.predecessor(vid)
            if not ahead:
                continue
            s = seen[vid]
            if s.red_m < s.gap_m:  # a red light between it and its predecessor: cut now
                self._split(time_s, vid, "red_light")
                continue
            if s.yield_m < s.gap_m:  # it must yield between it and its predecessor: SUMO's
                self._split(time_s, vid, "yield")  # junction model takes it across, free
                continue
            reasons = []
            if vid in self._changing:
                pass  # its platoon changes lanes: it waits for its gap (step 3b), not split here
            elif s.ahead != ahead:  # a foreign vehicle, or its predecessor on another lane
                reasons.append("intruder")
            elif vid in self.joining:
                if s.gap_m > cfg.catchup_dist_m:
                    reasons.append("abandon")
            elif s.gap_m > cfg.split_gap_m and vid not in opening:
                reasons.append("gap")
            for reason in ("intruder", "gap", "abandon"):
                key = (vid, reason)
                if reason in reasons:
                    self._timers[key] = self._timers.get(key, 0) + 1
                else:
                    self._timers.pop(key, None)
            due = [r for r in reasons if self._timers[(vid, r)] >= self._persist]
            if due:
                self._split(time_s, vid, due[0])

    def _lane_changes(
        self, time_s: float, seen: Mapping[str, Seen], free: Mapping[str, bool]
    ) -> None:
        """Each platoon follows its leader's lane change as a unit, waits, or splits
        (:mod:`~perl_sumo.platoons.lanes`)."""
        before, self.lane_commands = set(self.lane_commands), []
        targets = lane_targets(self.platoons, seen)
        for pid in sorted(self.platoons):
            members = self.platoons.get(pid)
            if members is None:
                continue
            what, vid = self.lanes.decide(members, targets, free, pid)
            if what == "change":
                for follower in members[1:]:
                    if follower in targets:
                        command = (follower, targets[follower])
                        self.lane_commands.append(command)
                        if command not in before:  # (not yet carried out: no second event)
                            self.record(time_s, follower, pid, "lane_change")
            elif what == "wait_start":
                self.record(time_s, vid, pid, "lane_change_wait")
            elif what == "split":
                self._split(time_s, vid, "lane_change")
        self.lanes.keep(set(self.platoons))

    def _joined(self, time_s: float, seen: Mapping[str, Seen]) -> None:
        for vid in sorted(self.joining):
            if seen[vid].gap_m <= self.cfg.join_gap_m and seen[vid].ahead == self.predecessor(vid):
                self.joining.discard(vid)
                self.record(time_s, vid, self.of[vid], "joined")

    def _tail_joins(self, time_s: float, seen: Mapping[str, Seen]) -> None:
        cfg = self.cfg
        self._barred = {v: t for v, t in self._barred.items() if t > time_s and v in seen}
        for vid in sorted(seen):
            if (
                vid in self._barred
                or vid in self.leaving
                or vid in self.side.merging
                or (vid in self.of and self.platoons[self.of[vid]][0] != vid)
            ):
                continue  # only free CAVs and leaders join
            s = seen[vid]
            ahead = s.ahead
            if s.lane.startswith(":"):
                continue  # inside a junction (where it may be waiting to turn): no join
            if (
                not ahead
                or ahead not in seen
                or ahead in self.leaving
                or ahead in self.side.merging
                or s.gap_m > cfg.catchup_dist_m
            ):
                continue
            if min(s.red_m, s.yield_m) < s.gap_m or not routes_agree(s.route, seen[ahead].route):
                continue  # (no join across a red light or a link where it must yield)
            pid = self.of.get(ahead)
            if pid is not None and self.platoons[pid][-1] != ahead:
                continue  # ahead is inside a platoon: no middle joins
            own = self.platoons[self.of[vid]] if vid in self.of else [vid]
            size = len(own) + (len(self.platoons[pid]) if pid is not None else 1)
            if size > cfg.max_platoon_size or (pid is not None and pid == self.of.get(vid)):
                continue
            if pid is None:
                pid = self.new_platoon([ahead])
                self.record(time_s, ahead, pid, "form")
            old = self.of.get(vid)
            if old is not None:
                del self.platoons[old]
            for member in own:
                self.of[member] = pid
            self.platoons[pid].extend(own)
            self.joining.add(vid)
            self.record(time_s, vid, pid, "join")
            for key in [key for key in self._timers if key[0] in own]:
                del self._timers[key]

    # ------------------------------------------------------------------ membership

    def new_platoon(self, members: list[str]) -> str:
        pid = f"cp{next(self._ids)}"
        self.platoons[pid] = members
        for vid in members:
            self.of[vid] = pid
        return pid

    def _split(self, time_s: float, vid: str, reason: str) -> None:
        """Cut ``vid``'s platoon ahead of ``vid``: it leads the part behind as a new platoon."""
        pid = self.of[vid]
        members = self.platoons[pid]
        i = members.index(vid)
        back = members[i:]
        del members[i:]
        self._cut(time_s, back, reason)
        self._dissolve_if_alone(time_s, pid)

    def _cut(self, time_s: float, back: list[str], reason: str) -> None:
        """``back``, cut off its platoon, goes on as a platoon of its own (one vehicle: free),
        and may not join at a tail for ``split_time_s``."""
        head = back[0]
        self.joining.discard(head)
        self.bar(time_s, head)
        if len(back) == 1:
            self.of.pop(head, None)
            self.record(time_s, head, "", "split", reason)
            return
        self.record(time_s, head, self.new_platoon(back), "split", reason)

    def _drop_leader(self, time_s: float, vid: str) -> None:
        """Take ``vid`` (a leader or, dissolved, free) out of its platoon."""
        pid = self.of.pop(vid, None)
        if pid is None:
            return
        members = self.platoons[pid]
        members.remove(vid)
        if members:
            self.joining.discard(members[0])  # the new leader is not joining anything
        self._dissolve_if_alone(time_s, pid)

    def _remove(self, time_s: float, vid: str) -> None:
        """``vid`` is gone: out of its platoon, the next member leading where it led."""
        self.joining.discard(vid)
        self._drop_leader(time_s, vid)

    def _dissolve_if_alone(self, time_s: float, pid: str) -> None:
        members = self.platoons.get(pid)
        if members is None:
            return
        if len(members) <= 1:
            for vid in members:
                self.of.pop(vid, None)
                self.joining.discard(vid)
                self.record(time_s, vid, pid, "dissolve")
            del self.platoons[pid]
