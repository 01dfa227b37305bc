"""The demand of a scenario's route and additional files: vTypes, routes, vehicles, trips, flows.

:func:`read_demand` reads a file (through :mod:`perl_sumo.sim.sumo.files`, so gzipped files too)
into a :class:`Demand`; :func:`flow_vehicle` tells when vehicle ``F.k`` of a ``<flow id="F">``
departs, and :func:`matching_indices` which indices ``k`` of a flow match an id prefix. Nothing
here starts SUMO.

Flow vehicles (checked against SUMO 1.28)
-----------------------------------------
A flow with ``period``, ``vehsPerHour`` or ``number`` (without ``probability``) is
deterministic: vehicle ``k`` of the flow is due at ``begin + k * period``, where ``period`` is
``3600 / vehsPerHour`` or, for ``number`` without a period, ``(end - begin) / number``; the flow
makes ``number`` vehicles, or those due strictly before ``end``. A flow without ``end`` ends at
the configuration's ``end``, else 24 h after its ``begin``. When the configuration begins after
the flow, the vehicles due before ``begin`` are skipped and the numbering restarts at ``.0`` with
the first vehicle due at or after ``begin``. Times are the *desired* departures; SUMO may insert
a vehicle later when its lane is occupied.

Assumption for random flows (``probability``, or ``period="exp(rate)"``): when and how many
vehicles they make is not known before the run. Every index below ``number`` (any index
without ``number``) is accepted, and the flow's ``begin`` (the earliest possible departure) is
what the ``begin``/``end``/``depart_s`` checks use. To choose prefix or vType matches, vehicle
``k`` is placed at its expected time ``begin + (k + 1) / rate``.
"""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from perl_sumo.sim.sumo.files import iter_top, parse_number, parse_time, split_list, tag_name

DEFAULT_VCLASS = "passenger"
"""SUMO's vClass of a vType that gives none."""

DEFAULT_VTYPES = {
    "DEFAULT_VEHTYPE": "passenger",
    "DEFAULT_PEDTYPE": "pedestrian",
    "DEFAULT_BIKETYPE": "bicycle",
    "DEFAULT_TAXITYPE": "taxi",
    "DEFAULT_RAILTYPE": "rail",
    "DEFAULT_CONTAINERTYPE": "ignoring",
}
"""vTypes SUMO always defines (unless a file redefines them) and their vClass."""

FLOW_DEFAULT_DURATION_S = 86400.0
"""A flow without ``end`` in a configuration without ``end`` lasts this long [s]."""

_EPS = 1e-9


@dataclass
class RouteSpec:
    """How a vehicle or flow gets its route."""

    ref: str | None = None
    """``route`` attribute: a route or route distribution id."""
    edges: tuple[tuple[str, ...], ...] = ()
    """Embedded ``<route>`` (or the routes of an embedded ``<routeDistribution>``)."""
    stops: tuple[str, ...] = ()
    """Trip-like: ``from``, ``via``..., ``to`` edges (to be joined by shortest paths)."""
    unchecked: str = ""
    """Why the route cannot be checked statically (TAZ, junctions, positions)."""


@dataclass
class DemandVehicle:
    id: str
    kind: str
    type: str
    route: RouteSpec
    file: Path
    depart: float | None = None
    """Desired departure [s]; None: triggered (unknown); -inf: ``depart="begin"``."""


@dataclass
class Flow:
    id: str
    type: str
    route: RouteSpec
    file: Path
    begin: float = 0.0
    end: float | None = None
    number: int | None = None
    period: float | None = None
    rate: float | None = None
    """Random flows: expected vehicles per second (probability or exp rate)."""

    @property
    def random(self) -> bool:
        return self.rate is not None


@dataclass
class Demand:
    files: list[Path] = field(default_factory=list)
    vtypes: dict[str, tuple[str, ...]] = field(
        default_factory=lambda: {k: (v,) for k, v in DEFAULT_VTYPES.items()}
    )
    """vType (or distribution) id -> vClasses of its members."""
    user_vtypes: set[str] = field(default_factory=set)
    distributions: set[str] = field(default_factory=set)
    """vTypeDistribution ids."""
    routes: dict[str, tuple[tuple[str, ...], ...]] = field(default_factory=dict)
    """Route (or distribution) id -> edge lists of its members."""
    vehicles: dict[str, DemandVehicle] = field(default_factory=dict)
    flows: dict[str, Flow] = field(default_factory=dict)

    def names(self) -> str:
        return ", ".join(p.name for p in self.files) or "no route or additional file"


def read_demand(path: Path, demand: Demand, key: str) -> None:
    demand.files.append(path)
    for elem in iter_top(path, key):
        tag = tag_name(elem)
        what = f"{key}: {path}: <{tag} id='{elem.get('id', '')}'>"
        if tag == "vType":
            _add_vtype(elem, demand)
        elif tag == "vTypeDistribution":
            members = [_add_vtype(v, demand) for v in elem if tag_name(v) == "vType"]
            classes = [c for m in members for c in m]
            for ref in split_list(elem.get("vTypes", "")):
                classes.extend(demand.vtypes.get(ref, ()))
            demand.vtypes[elem.get("id", "")] = tuple(dict.fromkeys(classes))
            demand.user_vtypes.add(elem.get("id", ""))
            demand.distributions.add(elem.get("id", ""))
        elif tag == "route":
            demand.routes[elem.get("id", "")] = (tuple(split_list(elem.get("edges", ""))),)
        elif tag == "routeDistribution":
            demand.routes[elem.get("id", "")] = _route_distribution(elem, demand)
        elif tag in ("vehicle", "trip"):
            depart = elem.get("depart", "0")
            demand.vehicles[elem.get("id", "")] = DemandVehicle(
                elem.get("id", ""),
                tag,
                elem.get("type", "DEFAULT_VEHTYPE"),
                _route_spec(elem, demand),
                path,
                _depart(depart, what),
            )
        elif tag == "flow":
            demand.flows[elem.get("id", "")] = _flow(elem, demand, path, what)


def _add_vtype(elem: ET.Element, demand: Demand) -> tuple[str, ...]:
    classes = (elem.get("vClass", DEFAULT_VCLASS),)
    demand.vtypes[elem.get("id", "")] = classes
    demand.user_vtypes.add(elem.get("id", ""))
    return classes


def _route_distribution(elem: ET.Element, demand: Demand) -> tuple[tuple[str, ...], ...]:
    members: list[tuple[str, ...]] = []
    for r in elem:
        if tag_name(r) != "route":
            continue
        if r.get("refId"):
            members.extend(demand.routes.get(r.get("refId", ""), ()))
        else:
            edges = tuple(split_list(r.get("edges", "")))
            if r.get("id"):
                demand.routes[r.get("id", "")] = (edges,)
            members.append(edges)
    for ref in split_list(elem.get("routes", "")):
        members.extend(demand.routes.get(ref, ()))
    return tuple(members)


def _route_spec(elem: ET.Element, demand: Demand) -> RouteSpec:
    if elem.get("route"):
        return RouteSpec(ref=elem.get("route"))
    for child in elem:
        if tag_name(child) == "route":
            return RouteSpec(edges=(tuple(split_list(child.get("edges", ""))),))
        if tag_name(child) == "routeDistribution":
            return RouteSpec(edges=_route_distribution(child, demand))
    if elem.get("from") or elem.get("to"):
        stops = [elem.get("from", ""), *split_list(elem.get("via", "")), elem.get("to", "")]
        return RouteSpec(stops=tuple(s for s in stops if s))
    other = [
        a
        for a in (
            "fromTaz",
            "toTaz",
            "fromJunction",
            "toJunction",
            "fromXY",
            "toXY",
            "fromLonLat",
            "toLonLat",
        )
        if elem.get(a)
    ]
    return RouteSpec(unchecked=", ".join(other) or "no route")


def _depart(value: str, what: str) -> float | None:
    value = value.strip()
    if value in ("triggered", "containerTriggered", "split", "now"):
        return None
    if value == "begin":
        return -math.inf  # placeholder: the configuration's begin (see _platoon_vehicle)
    return parse_time(value, f"{what} depart")


def _flow(elem: ET.Element, demand: Demand, path: Path, what: str) -> Flow:
    flow = Flow(
        elem.get("id", ""), elem.get("type", "DEFAULT_VEHTYPE"), _route_spec(elem, demand), path
    )
    if elem.get("begin") is not None:
        begin = _depart(elem.get("begin", "0"), what + " begin")
        flow.begin = 0.0 if begin is None or begin == -math.inf else begin
    if elem.get("end") is not None:
        flow.end = parse_time(elem.get("end", ""), f"{what} end")
    if elem.get("number") is not None:
        flow.number = int(parse_number(elem.get("number", ""), f"{what} number"))
    period = elem.get("period")
    if elem.get("probability") is not None:
        flow.rate = parse_number(elem.get("probability", ""), f"{what} probability")
    elif period is not None and period.strip().startswith("exp("):
        flow.rate = parse_number(period.strip()[4:].rstrip(")"), f"{what} period")
    elif period is not None:
        flow.period = parse_time(period, f"{what} period")
    elif elem.get("vehsPerHour") is not None:
        vph = parse_number(elem.get("vehsPerHour", ""), f"{what} vehsPerHour")
        flow.period = 3600.0 / vph if vph > 0 else math.inf
    return flow


def flow_vehicle(flow: Flow, index: int, t0: float, end: float | None) -> tuple[float | None, int]:
    """Desired departure of vehicle ``index`` of ``flow`` (None if never made) and the number of
    vehicles the flow makes (-1: unbounded random flow). Random flows: the flow's begin."""
    if flow.random:
        count = -1 if flow.number is None else flow.number
        start = max(flow.begin, t0)
        return (start if count < 0 or index < count else None), count
    f_end = (
        flow.end
        if flow.end is not None
        else (end if end is not None else flow.begin + FLOW_DEFAULT_DURATION_S)
    )
    if flow.period is not None:
        period = flow.period
        count = due_before(f_end - flow.begin, period)
        if flow.number is not None:
            count = flow.number if flow.end is None else min(flow.number, count)
    elif flow.number is not None:
        period, count = (f_end - flow.begin) / max(flow.number, 1), flow.number
    else:
        return None, 0  # no rate at all: SUMO refuses such a flow
    skipped = due_before(t0 - flow.begin, period) if t0 > flow.begin else 0
    count = max(count - skipped, 0)
    if index >= count:
        return None, count
    return flow.begin + (skipped + index) * period, count


def due_before(span: float, period: float) -> int:
    """Number of k >= 0 with k * period < span."""
    if span <= 0:
        return 0
    if not period > 0 or math.isinf(period):
        return 1
    return math.ceil(span / period - _EPS)


def matching_indices(flow_id: str, prefix: str) -> Iterator[int]:
    """Indices k, increasing, with ``f"{flow_id}.{k}"`` starting with ``prefix``."""
    stem = flow_id + "."
    if stem.startswith(prefix):
        yield from itertools.count()
        return
    if not prefix.startswith(stem):
        return
    rest = prefix[len(stem) :]
    if not rest.isdigit():
        return
    if rest[0] == "0":
        if rest == "0":
            yield 0
        return
    base, width = int(rest), 1
    while True:
        yield from range(base * width, base * width + width)
        width *= 10
