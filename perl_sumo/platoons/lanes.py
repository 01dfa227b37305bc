"""A platoon's lane change as a unit (step 3 of :class:`~perl_sumo.platoons.manager.
PlatoonManager`).

A platoon's leader is driven by SUMO and changes lanes when its route needs it (strategic changes
only: a lane that ends, a lane drop, the lane of its next turn or exit). Its followers (no lane
changes of their own) follow it as a unit:

* The followers on their leader's edge but on another of its lanes are the platoon's *targets*,
  each towards the adjacent lane on the leader's side (one lane at a time); a follower not yet on
  its leader's edge (or inside a junction) waits until it is.
* When every target's gap in its target lane is free (the caller's check:
  :meth:`~perl_sumo.sim.sumo.cavs.CavFleet.target_gaps_free`) they are commanded to change at
  once (``lane_change``, one event per follower).
* Otherwise the platoon waits (``lane_change_wait``, once, naming the first blocked follower)
  with its followers in their places under the MPC (a follower whose predecessor changed lanes is
  not an intruder meanwhile), for at most ``lane_change_wait_s``; then it splits ahead of the
  first blocked follower (``split``, reason ``lane_change``): the part ahead changes, the part
  behind goes on as a platoon of its own, its new leader driven by SUMO.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from perl_sumo.platoons.seen import Seen


def lane_index(lane: str) -> int:
    """The index of SUMO lane ``lane`` on its edge."""
    return int(lane.rpartition("_")[2])


def lane_targets(platoons: Mapping[str, list[str]], seen: Mapping[str, Seen]) -> dict[str, int]:
    """Follower -> the lane index it is to change to (module doc), over every platoon."""
    out: dict[str, int] = {}
    for members in platoons.values():
        lead = seen.get(members[0])
        if lead is None or lead.lane.startswith(":"):
            continue  # (gone: out of its platoon at the next update)
        edge, _, index = lead.lane.rpartition("_")  # (lane_index and Seen.edge at once)
        want = int(index)
        for vid in members[1:]:
            s = seen.get(vid)
            if s is None or s.lane.startswith(":"):
                continue
            on, _, index = s.lane.rpartition("_")
            if on != edge:
                continue
            own = int(index)
            if own != want:
                out[vid] = own + (1 if want > own else -1)
    return out


class LaneChanges:
    """The platoons waiting to change lanes, and what each step decides (module doc).

    Parameters
    ----------
    wait_s
        Longest wait for every target gap to be free before the platoon splits [s].
    dt_s
        The step [s].
    """

    def __init__(self, wait_s: float, dt_s: float):
        self._limit = max(1, math.ceil(wait_s / dt_s - 1e-9))
        self.waiting: dict[str, int] = {}
        """Platoon -> steps it has waited so far."""

    def decide(
        self, members: list[str], targets: Mapping[str, int], free: Mapping[str, bool], pid: str
    ) -> tuple[str, str]:
        """What platoon ``pid`` does this step: ``("change", "")`` (every target gap free),
        ``("wait", first blocked)`` (its first step of waiting: ``("wait_start", ...)``) or
        ``("split", first blocked)`` (waited too long); ``("", "")``: no target."""
        mine = [vid for vid in members[1:] if vid in targets]
        if not mine:
            self.waiting.pop(pid, None)
            return "", ""
        blocked = [vid for vid in mine if not free.get(vid, False)]
        if not blocked:
            self.waiting.pop(pid, None)
            return "change", ""
        waited = self.waiting.get(pid, 0) + 1
        if waited > self._limit:
            self.waiting.pop(pid, None)
            return "split", blocked[0]
        self.waiting[pid] = waited
        return ("wait_start" if waited == 1 else "wait"), blocked[0]

    def keep(self, live: set[str]) -> None:
        """Forget the platoons not in ``live``."""
        self.waiting = {pid: n for pid, n in self.waiting.items() if pid in live}
