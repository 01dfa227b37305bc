"""The traffic lights on the leader's route in the states SUMO switched them to during a run.

A SUMO run on a network with traffic lights writes ``signals.xml`` (SUMO's SaveTLSSwitchStates
output, :mod:`perl_sumo.sim.sumo.traffic_outputs`): every light's state string each time it
changes, the first at the simulation's begin. :func:`recorded_signals` reads it for the route's
connection at each light (:func:`perl_sumo.analysis.lights.route_links`), so actuated lights,
re-programmed ones and those an additional file loads are drawn as they were, not as a static
programme would have run them.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from perl_sumo.analysis.lights import route_links
from perl_sumo.analysis.road import Road
from perl_sumo.errors import ConfigError
from perl_sumo.sim.sumo.files import iter_top, tag_name


@dataclass(frozen=True)
class RecordedSignal:
    """One signal on the route, in the states SUMO recorded."""

    road_pos_m: float
    """Its stop line's road position [m]."""
    tls: str
    """The traffic light's id."""
    link_index: int
    """The route connection's index in the light's state strings."""
    switches: tuple[tuple[float, str], ...]
    """(SUMO time [s], the link's state character from then on), in time order."""

    def states(self, times_s: np.ndarray) -> np.ndarray:
        """The link's state character at each SUMO time of ``times_s`` (before the first
        record: the first state)."""
        at = np.array([t for t, _ in self.switches], float)
        index = np.searchsorted(at, np.asarray(times_s, float), side="right") - 1
        return np.array([s for _, s in self.switches])[np.maximum(index, 0)]


def read_switches(path: Path, key: str = "signals") -> dict[str, list[tuple[float, str]]]:
    """Light id -> its (SUMO time [s], state string) records of SUMO's ``<tlsStates>`` output
    ``path``, in file (time) order; ConfigError ``"<key>: ..."`` for a file that is not one."""
    out: dict[str, list[tuple[float, str]]] = defaultdict(list)
    for elem in iter_top(Path(path), key):
        if tag_name(elem) != "tlsState":
            continue
        try:
            t = float(elem.get("time", ""))
        except ValueError:
            raise ConfigError(f"{key}: {path}: tlsState time {elem.get('time')!r}") from None
        out[elem.get("id", "")].append((t, elem.get("state", "")))
    return dict(out)


def recorded_signals(
    net: Any, road: Road, lanes_used: dict[str, int], path: Path, key: str = "signals"
) -> tuple[RecordedSignal, ...]:
    """The :class:`RecordedSignal` of each traffic light on ``road`` whose states the run's
    ``signals.xml`` ``path`` holds (``net``, ``lanes_used``: as
    :func:`~perl_sumo.analysis.lights.route_links`)."""
    switches = read_switches(path, key)
    signals = []
    for road_pos_m, tls, link in route_links(net, road, lanes_used):
        records = [(t, s[link]) for t, s in switches.get(tls, ()) if link < len(s)]
        if records:
            signals.append(RecordedSignal(road_pos_m, tls, link, tuple(records)))
    return tuple(signals)
