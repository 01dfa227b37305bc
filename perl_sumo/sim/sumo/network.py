"""Checks of routes against the SUMO network (read with ``sumolib``): edges, vClasses, lanes.

Each check raises a one-line :class:`~perl_sumo.errors.ConfigError` naming the route and edge.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import sumolib

from perl_sumo.errors import ConfigError
from perl_sumo.sim.sumo.files import one_line


def read_net(path: Path, key: str, **options: bool) -> Any:
    """The network ``path`` (``sumolib.net.Net``; ``options`` are ``readNet``'s, e.g.
    ``withInternal``, ``withPrograms``); ConfigError if it cannot be read."""
    try:
        return sumolib.net.readNet(str(path), withFoes=False, **options)
    except Exception as exc:  # a broken network: sumolib raises whatever its parser raises
        raise ConfigError(f"{key}: cannot read the network {path} ({one_line(exc)})") from None


def check_edges(
    net: Any,
    net_path: Path,
    edges: tuple[str, ...],
    classes: Iterable[str],
    what: str,
    key: str,
    note: str,
    connected: bool = True,
) -> None:
    """Every edge exists and allows each vClass; consecutive edges connected for each vClass."""
    if not edges:
        raise ConfigError(f"{key}: {what} has no edges")
    for e in edges:
        if not net.hasEdge(e):
            raise ConfigError(f"{key}: edge '{e}' of {what} is not in the network {net_path}")
    for vclass in classes:
        for e in edges:
            if not net.getEdge(e).allows(vclass):
                raise ConfigError(
                    f"{key}: edge '{e}' of {what} does not allow vClass '{vclass}'{note}"
                )
        if not connected:
            continue
        for a, b in itertools.pairwise(edges):
            ea, eb = net.getEdge(a), net.getEdge(b)
            if eb not in ea.getOutgoing():
                raise ConfigError(f"{key}: edges '{a}' and '{b}' of {what} are not connected")
            if eb not in ea.getAllowedOutgoing(vclass):
                raise ConfigError(
                    f"{key}: edges '{a}' and '{b}' of {what} are connected only "
                    f"for other vClasses than '{vclass}'{note}"
                )


def check_lanes(
    edges: tuple[str, ...], net: Any, depart_lane: int, vclass: str, what: str, key: str
) -> None:
    """Follow the lane connections from ``depart_lane`` of the first edge, lane changes off."""
    first = net.getEdge(edges[0])
    if depart_lane >= first.getLaneNumber():
        raise ConfigError(
            f"{key}: edge '{edges[0]}' of {what} has no lane {depart_lane} to insert the platoon on"
        )
    lane = first.getLane(depart_lane)
    if not lane.allows(vclass):
        raise ConfigError(
            f"{key}: lane '{lane.getID()}' of {what}, where the platoon is "
            f"inserted, does not allow vClass '{vclass}'"
        )
    lanes = [lane]
    for a, b in itertools.pairwise(edges):
        target = net.getEdge(b)
        nxt = {
            c.getToLane().getID(): c.getToLane()
            for ln in lanes
            for c in ln.getOutgoing()
            if c.getTo() is target and c.getToLane().allows(vclass) and c.allows(vclass)
        }
        if not nxt:
            held = ", ".join(ln.getID() for ln in lanes)
            raise ConfigError(
                f"{key}: with lane changes off the platoon cannot leave edge "
                f"'{a}' for edge '{b}' of {what}: no connection from lane {held} "
                f"(reached from lane {depart_lane} of '{edges[0]}') for vClass "
                f"'{vclass}'"
            )
        lanes = list(nxt.values())
