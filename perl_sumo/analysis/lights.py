"""The fixed-time traffic lights on the leader's route: their state over time, as SUMO runs them.

For each traffic light of a :class:`~perl_sumo.analysis.road.Road` (a ``traffic light`` mark),
the signal of the route's connection there (the one from the lane the leader drove, else the
rightmost) under the light's program in the network: SUMO starts a ``static`` program's cycle at
``t = offset`` (mod the cycle), so at SUMO time ``t`` the light is in the phase holding
``(t - offset) mod cycle``. Lights whose program is not ``static``, that have several programs,
or that an additional file redefines, get no schedule (their state depends on the run).

The figures draw the states SUMO recorded during the run (``signals.xml``:
:mod:`perl_sumo.analysis.signal_states`, actuated lights included); this schedule is their
fallback for runs saved without that output (before it was written).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

import numpy as np

from perl_sumo.analysis.road import Road
from perl_sumo.sim.sumo.files import SumoConfig, iter_top, tag_name


@dataclass(frozen=True)
class Signal:
    """One fixed-time signal on the route."""

    road_pos_m: float
    """Its stop line's road position [m]."""
    tls: str
    """The traffic light's id."""
    link_index: int
    """The route connection's index in the light's state strings."""
    offset_s: float
    """The program's offset [s]."""
    phases: tuple[tuple[float, str], ...]
    """(duration [s], the link's state character: G g y r u o ...) of each phase, in order."""

    def states(self, times_s: np.ndarray) -> np.ndarray:
        """The link's state character at each SUMO time of ``times_s``."""
        durations = np.array([d for d, _ in self.phases], float)
        ends = np.cumsum(durations)
        at = np.mod(np.asarray(times_s, float) - self.offset_s, ends[-1])
        index = np.minimum(np.searchsorted(ends, at, side="right"), len(ends) - 1)
        return np.array([s for _, s in self.phases])[index]


def redefined_lights(config: SumoConfig, key: str = "sumocfg") -> frozenset[str]:
    """The ids of the ``<tlLogic>`` elements of the configuration's additional files."""
    return frozenset(
        elem.get("id", "")
        for path in config.additional_files
        for elem in iter_top(path, key)
        if tag_name(elem) == "tlLogic"
    )


def route_links(
    net: Any, road: Road, lanes_used: dict[str, int]
) -> tuple[tuple[float, str, int], ...]:
    """``(stop line's road position [m], light id, link index)`` of the route's connection at
    each traffic light of ``road`` in ``net``: the connection from the lane the leader drove
    (``lanes_used``: edge -> lane index), else the rightmost; lights whose connection has no
    link index are left out."""
    links = []
    for mark in road.marks:
        if mark.kind != "traffic light":
            continue
        i = road.edges.index(mark.edge)
        a = net.getEdge(mark.edge)
        targets = [net.getEdge(road.edges[i + 1])] if i + 1 < len(road.edges) else a.getOutgoing()
        conns = [c for b in targets for c in a.getConnections(b) if c.getTLSID()]
        conns.sort(key=lambda c: c.getFromLane().getIndex())
        used = [c for c in conns if c.getFromLane().getIndex() == lanes_used.get(mark.edge)]
        conn = (used or conns)[0]
        if conn.getTLLinkIndex() >= 0:
            links.append((mark.road_pos_m, conn.getTLSID(), conn.getTLLinkIndex()))
    return tuple(links)


def route_signals(
    net: Any, road: Road, lanes_used: dict[str, int], skip: Collection[str] = ()
) -> tuple[Signal, ...]:
    """The :class:`Signal` of each traffic light on ``road`` in ``net`` (read with its
    programs: :func:`perl_sumo.analysis.road.read_network`; :func:`route_links`), ``skip``
    (e.g. :func:`redefined_lights`) and lights without a fixed-time program left out."""
    signals = []
    for road_pos_m, tls, link in route_links(net, road, lanes_used):
        programs = list(net.getTLS(tls).getPrograms().values()) if tls not in skip else []
        if len(programs) != 1 or programs[0].getType() != "static":
            continue
        if any(len(p.state) <= link for p in programs[0].getPhases()):
            continue
        phases = tuple((float(p.duration), p.state[link]) for p in programs[0].getPhases())
        if not phases or sum(d for d, _ in phases) <= 0:
            continue
        signals.append(Signal(road_pos_m, tls, link, float(programs[0].getOffset()), phases))
    return tuple(signals)
