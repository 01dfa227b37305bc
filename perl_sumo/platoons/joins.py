"""Middle and front joins from the lane beside a platoon (``cavs.joins`` options ``middle`` and
``front``; in steps 2, 3 and 5 of :class:`~perl_sumo.platoons.manager.PlatoonManager`).

A free CAV J on the lane beside a platoon (the same edge, the adjacent lane, a route that agrees
with the platoon's over :data:`~perl_sumo.platoons.seen.ROUTE_EDGES` edges, the platoon below
``max_platoon_size`` and not changing lanes) joins it from the side:

* **middle** (``join_middle``): J's front is between those of two consecutive members P (ahead)
  and F (behind) on one lane. F opens the gap (``open_gap``): its MPC's desired spacing to P
  grows by one desired spacing at :data:`OPEN_MPS` (a reference change,
  :mod:`~perl_sumo.experiments.cav_platoons`; the members behind F move back with it).
* **front** (``join_front``): J's front is ahead of the platoon leader L's, by at most
  ``catchup_dist_m``.

Meanwhile J (role ``joining``, not yet a member) is driven by SUMO with its safe-speed checks
on, at the speed :meth:`SideJoins.speeds` commands: its front one desired spacing behind P's
(ahead of L's). Once its spacing to the member ahead and to the one behind are each within
:data:`SLOT_TOL_M` of the desired spacing and at least ``d_min`` and its gap in the platoon's
lane is free (the caller's check, as for a lane change as a unit) it is commanded to change
lanes (``lane_change``); once it is on the platoon's lane, directly behind P (ahead of L), the
platoon renumbers (``joined``): J is a member between P and F, or leads the platoon (a new
platoon id, L its first follower). A join is given up (``join_abandon``: J is free again and
may not join for ``split_time_s``; F closes its gap), the event's reason saying why, when J, P,
F or L is gone (``gone``) or no longer where the join needs it (``moved``: P and F consecutive
members, L the leader), J changed to the platoon's lane elsewhere than its slot
(``elsewhere``), it has not come this far within :data:`MERGE_TIMEOUT_S` (``timeout``), the
platoon grew to ``max_platoon_size`` (``size``), J's route no longer agrees (``route``) or the
platoon changes lanes (``lane_change``).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

from perl_sumo.platoons.lanes import lane_index
from perl_sumo.platoons.seen import Seen, routes_agree
from perl_sumo.scenario.sumo_block import CavConfig

OPEN_MPS = 2.0
"""How fast the gap for a middle join opens (F's desired spacing grows) [m/s]."""
ALIGN_GAIN_PER_S = 0.5
"""A side joiner's speed: its reference's plus this times its position error [1/s] ..."""
ALIGN_MPS = 2.0
"""... within +- this [m/s]."""
SLOT_TOL_M = 1.0
"""How far from the desired spacing a side joiner may be when it changes lanes [m]."""
MERGE_TIMEOUT_S = 40.0
"""Longest time from the start of a side join to its lane change [s]."""


class Platoons(Protocol):
    """What side joins need of the platoon manager (:class:`~perl_sumo.platoons.manager.
    PlatoonManager`): its platoons and the means to change them."""

    cfg: CavConfig
    platoons: dict[str, list[str]]
    of: dict[str, str]
    joining: set[str]

    def record(self, time_s: float, vid: str, pid: str, kind: str, reason: str = "") -> None:
        """Record an event."""

    def new_platoon(self, members: list[str]) -> str:
        """A new platoon of ``members`` (its id)."""

    def may_join(self, time_s: float, vid: str) -> bool:
        """Whether free CAV ``vid`` may join now."""

    def bar(self, time_s: float, vid: str) -> None:
        """Keep ``vid`` from joining for a while."""


@dataclass
class Merge:
    """One side join under way."""

    pid: str
    """The platoon J joins."""
    ahead: str
    """P: the member J goes behind (empty: a front join)."""
    behind: str
    """F (middle) or L (front): the member J goes ahead of."""
    since_s: float
    """When it started [s]."""
    gap_m: float = 0.0
    """The extra spacing F opens (middle): one desired spacing at P's speed at the start [m]."""
    commanded: bool = False
    """Whether J's lane change was commanded (its ``lane_change`` event given)."""


def _beside(a: Seen, b: Seen) -> bool:
    """Whether ``a`` and ``b`` are on adjacent lanes of one (non-internal) edge."""
    if a.lane.startswith(":") or a.edge != b.edge:
        return False
    return abs(lane_index(a.lane) - lane_index(b.lane)) == 1


class SideJoins:
    """The middle and front joins of one manager (module doc).

    Parameters
    ----------
    manager
        The platoon manager whose platoons they join (its ``cfg.joins`` says which kinds).
    spacing
        The desired spacing (front to front) behind a vehicle at a speed [m/s] -> [m].
    d_min_m
        The least spacing a side joiner may change lanes at [m].
    """

    def __init__(self, manager: Platoons, spacing: Callable[[float], float], d_min_m: float):
        self.manager = manager
        self.kinds = set(manager.cfg.joins) - {"tail"}
        self.spacing = spacing
        self.d_min_m = d_min_m
        self.merging: dict[str, Merge] = {}
        """J -> its join under way."""

    @property
    def opening(self) -> dict[str, float]:
        """F -> the extra spacing it opens to P [m], for every middle join under way."""
        return {m.behind: m.gap_m for m in self.merging.values() if m.ahead}

    # ------------------------------------------------------------------ the step

    def progress(self, time_s: float, seen: Mapping[str, Seen]) -> None:
        """Renumber the platoons whose side joiners are on their lane; give up the joins that
        cannot go on (module doc)."""
        mgr = self.manager
        for vid in sorted(self.merging):
            m = self.merging[vid]
            members = mgr.platoons.get(m.pid, [])
            s = seen.get(vid)
            if s is None or m.behind not in members or (m.ahead and m.ahead not in members):
                self._abandon(time_s, vid, "gone")
                continue
            i = members.index(m.behind)
            if (members[i - 1] != m.ahead or i == 0) if m.ahead else i != 0:
                self._abandon(time_s, vid, "moved")
                continue
            ref = seen[m.ahead or m.behind]
            if not s.lane.startswith(":") and s.lane == ref.lane:  # it changed lanes
                if (s.ahead == m.ahead) if m.ahead else (seen[m.behind].ahead == vid):
                    self._renumber(time_s, vid, m, i)
                else:
                    self._abandon(time_s, vid, "elsewhere")
                continue
            if time_s - m.since_s > MERGE_TIMEOUT_S:
                self._abandon(time_s, vid, "timeout")
            elif len(members) >= mgr.cfg.max_platoon_size:
                self._abandon(time_s, vid, "size")
            elif not routes_agree(s.route, ref.route):
                self._abandon(time_s, vid, "route")

    def _renumber(self, time_s: float, vid: str, m: Merge, i: int) -> None:
        mgr = self.manager
        del self.merging[vid]
        members = mgr.platoons[m.pid]
        if m.ahead:
            members.insert(i, vid)
            mgr.of[vid] = m.pid
            mgr.record(time_s, vid, m.pid, "joined")
            return
        del mgr.platoons[m.pid]  # a new leader: a new platoon (its offsets from SUMO's gaps)
        pid = mgr.new_platoon([vid, *members])
        mgr.record(time_s, vid, pid, "joined")

    def _abandon(self, time_s: float, vid: str, reason: str) -> None:
        m = self.merging.pop(vid)
        self.manager.record(time_s, vid, m.pid, "join_abandon", reason)
        self.manager.bar(time_s, vid)

    def targets(self, seen: Mapping[str, Seen]) -> dict[str, int]:
        """J -> the platoon's lane index, for each side joiner in place (module doc)."""
        out = {}
        for vid, m in self.merging.items():
            s, ref, behind = seen.get(vid), seen.get(m.ahead or m.behind), seen.get(m.behind)
            if s is None or ref is None or behind is None or not _beside(s, ref):
                continue  # (gone: given up at the next update)
            d = self.spacing(ref.speed_mps)
            if m.ahead:
                if behind.lane != ref.lane:
                    continue
                spacings: tuple[float, ...] = (ref.pos_m - s.pos_m, s.pos_m - behind.pos_m)
            else:
                spacings = (s.pos_m - ref.pos_m,)
            if all(x >= self.d_min_m and abs(x - d) <= SLOT_TOL_M for x in spacings):
                out[vid] = lane_index(ref.lane)
        return out

    def lane_commands(
        self, time_s: float, seen: Mapping[str, Seen], free: Mapping[str, bool]
    ) -> list[tuple[str, int]]:
        """The lane changes of the side joiners in place whose gaps are free (``lane_change``
        at the first)."""
        out = []
        for vid, index in sorted(self.targets(seen).items()):
            if free.get(vid, False):
                out.append((vid, index))
                m = self.merging[vid]
                if not m.commanded:
                    m.commanded = True
                    self.manager.record(time_s, vid, m.pid, "lane_change")
        return out

    def start(self, time_s: float, seen: Mapping[str, Seen], busy: set[str]) -> None:
        """Start the side joins of the free CAVs beside a platoon (module doc), and give up
        those into a platoon that changes lanes; ``busy``: the platoons changing lanes."""
        for vid in sorted(v for v, m in self.merging.items() if m.pid in busy):
            self._abandon(time_s, vid, "lane_change")
        if not self.kinds:
            return
        mgr = self.manager
        taken = {m.pid for m in self.merging.values()}  # one side join per platoon at a time
        for vid in sorted(seen):
            if vid in mgr.of or vid in self.merging or not mgr.may_join(time_s, vid):
                continue
            s = seen[vid]
            for pid in sorted(mgr.platoons):
                members = mgr.platoons[pid]
                if pid in taken or pid in busy or len(members) >= mgr.cfg.max_platoon_size:
                    continue
                merge = self._slot(vid, s, pid, members, seen, time_s)
                if merge is not None:
                    self.merging[vid] = merge
                    taken.add(pid)
                    kind = "join_middle" if merge.ahead else "join_front"
                    mgr.record(time_s, vid, pid, kind)
                    if merge.ahead:
                        mgr.record(time_s, merge.behind, pid, "open_gap")
                    break

    def _slot(
        self,
        vid: str,
        s: Seen,
        pid: str,
        members: list[str],
        seen: Mapping[str, Seen],
        time_s: float,
    ) -> Merge | None:
        """J's side join into platoon ``pid`` (None: none fits)."""
        lead = seen[members[0]]
        if "front" in self.kinds and _beside(s, lead) and routes_agree(lead.route, s.route):
            if 0.0 < s.pos_m - lead.pos_m <= self.manager.cfg.catchup_dist_m + s.length_m:
                return Merge(pid, "", members[0], time_s)
        if "middle" not in self.kinds:
            return None
        joining = self.manager.joining
        for ahead, behind in itertools.pairwise(members):
            p, f = seen[ahead], seen[behind]
            if behind in joining or f.lane != p.lane or not _beside(s, p):
                continue
            if f.pos_m < s.pos_m < p.pos_m and routes_agree(s.route, p.route):
                return Merge(pid, ahead, behind, time_s, self.spacing(p.speed_mps))
        return None

    def speeds(self, seen: Mapping[str, Seen]) -> list[tuple[str, float]]:
        """Each side joiner's speed for the coming step [m/s]: its reference's (P's or L's)
        plus :data:`ALIGN_GAIN_PER_S` times the error of its front to one desired spacing
        behind P's (ahead of L's), within :data:`ALIGN_MPS`; the reference's speed alone when
        they are not on one edge."""
        out = []
        for vid, m in sorted(self.merging.items()):
            s, ref = seen[vid], seen[m.ahead or m.behind]
            speed = ref.speed_mps
            if s.edge == ref.edge and not s.lane.startswith(":"):
                d = self.spacing(ref.speed_mps)
                target = ref.pos_m - d if m.ahead else ref.pos_m + d
                step = ALIGN_GAIN_PER_S * (target - s.pos_m)
                speed += min(max(step, -ALIGN_MPS), ALIGN_MPS)
            out.append((vid, max(speed, 0.0)))
        return out
