"""Validate a scenario's ``sumo`` block against its SUMO files before SUMO starts.

:func:`check_sumo_scenario` parses the ``.sumocfg``, the route and additional files (streamed
with :mod:`xml.etree.ElementTree`) and the network (``sumolib.net.readNet``, read once) without
starting SUMO. Every problem is a one-line :class:`~perl_sumo.errors.ConfigError`
``"<where>.<key>: ..."`` that names the culprit: the file, the vehicle, the route, the edge.

What is checked
---------------
Files: the ``.sumocfg`` (relative to ``base_dir`` unless absolute) exists and is XML; it names a
``net-file`` that exists; every ``route-files`` and ``additional-files`` entry (comma- or
space-separated, relative to the ``.sumocfg``'s folder) exists and is XML. ``depart_s`` lies in
the configuration's ``[begin, end)``.

Insertion mode (no ``leader``): ``route`` is a ``<route>`` (or ``<routeDistribution>``) and
``vtype`` a ``<vType>`` (or ``<vTypeDistribution>``, or one of SUMO's default types) of those
files; every edge of the route is in the network and allows the vType's ``vClass`` (default
``passenger``); consecutive edges are connected for that vClass; the first edge holds the platoon
(``platoon_length_m``) and ``depart_pos_m``; and, because the plant inserts the platoon on lane
``depart_lane`` with lane changes off, following the lane connections from that lane reaches
every edge of the route.

Take-over mode (``leader`` set): the leader and every follower are vehicles or trips of the
files, or ``F.N`` made by ``<flow id="F">`` (SUMO names flow vehicles ``F.0``, ``F.1``, ...);
with ``follower_prefix`` (``follower_vtype``), the followers are the first ``n_followers`` such
vehicles, in departure order, whose id starts with the prefix (whose ``type`` is that vType, which
must be defined and not be a ``<vTypeDistribution>``: SUMO gives each of its vehicles one of its
members) and that depart behind the leader (at or after it) and by ``depart_s``; there must be
enough of them. Each platoon vehicle must depart: not before the configuration's ``begin`` (SUMO
discards it), before its ``end``, and not after ``depart_s`` (it must be on the road when it is
taken over). Its route's edges exist, allow its vType's vClass and are connected (a trip's
``from``/``via``/``to`` edges must be joined by a path for that vClass).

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

Not checked: ``<include>`` elements, TAZ-, junction- and position-based trips (``fromTaz``,
``fromJunction``, ``fromXY``...), the order of vehicles on the road, and whether the route files
are sorted by departure (SUMO ignores out-of-order entries that are loaded too late), and, for
``follower_vtype``, vehicles typed by a ``<vTypeDistribution>`` (their vType is drawn at random).
"""

from __future__ import annotations

import difflib
import gzip
import itertools
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.schema import SumoScenario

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
_OPTION_NAMES = {  # sumocfg option -> its long name (SUMO also accepts the synonyms)
    "net-file": "net-file",
    "net": "net-file",
    "n": "net-file",
    "route-files": "route-files",
    "routes": "route-files",
    "r": "route-files",
    "additional-files": "additional-files",
    "additional": "additional-files",
    "a": "additional-files",
    "begin": "begin",
    "b": "begin",
    "end": "end",
    "e": "end",
}


@dataclass(frozen=True)
class SumoFiles:
    """The files of a validated ``sumo`` block and the vehicles it takes over."""

    sumocfg: Path
    """The configuration [resolved path]."""
    net: Path
    """Its ``net-file`` [resolved path]."""
    route_files: tuple[Path, ...]
    """Its ``route-files``, in order [resolved paths]."""
    additional_files: tuple[Path, ...] = ()
    """Its ``additional-files``, in order [resolved paths]."""
    begin_s: float | None = None
    """The configuration's ``begin`` if it gives one [s]."""
    end_s: float | None = None
    """The configuration's ``end`` if it gives one (a negative ``end`` means none) [s]."""
    leader: str = ""
    """Take-over mode: the leader's id; empty in insertion mode."""
    followers: tuple[str, ...] = ()
    """Take-over mode: the followers' ids front to back (``follower_prefix`` or
    ``follower_vtype`` resolved to the first ``n_followers`` matches in departure order); empty in
    insertion mode."""


# ---------------------------------------------------------------------------------- demand model


@dataclass
class _RouteSpec:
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
class _Vehicle:
    id: str
    kind: str
    type: str
    route: _RouteSpec
    file: Path
    depart: float | None = None
    """Desired departure [s]; None: triggered (unknown); -inf: ``depart="begin"``."""


@dataclass
class _Flow:
    id: str
    type: str
    route: _RouteSpec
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
class _Demand:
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
    vehicles: dict[str, _Vehicle] = field(default_factory=dict)
    flows: dict[str, _Flow] = field(default_factory=dict)

    def names(self) -> str:
        return ", ".join(p.name for p in self.files) or "no route or additional file"


@dataclass(frozen=True)
class _Platoon:
    """A vehicle to take over: its id, its desired departure and its source."""

    id: str
    depart: float | None
    source: _Vehicle | _Flow
    random: bool = False


# ---------------------------------------------------------------------------------- entry point


def check_sumo_scenario(
    sumo: SumoScenario,
    base_dir: Path,
    n_followers: int,
    where: str,
    platoon_length_m: float = 0.0,
    depart_lane: int | None = 0,
) -> SumoFiles:
    """Validate ``sumo`` against its SUMO files without starting SUMO; see the module docstring.

    Parameters
    ----------
    sumo
        The scenario's ``sumo`` block.
    base_dir
        Folder that a relative ``sumo.sumocfg`` is relative to (the YAML file's folder).
    n_followers
        Number of followers I.
    where
        Prefix of every message, for example ``"scenarios.yaml: scenarios.NAME.sumo"``; the
        culprit key is appended (``"...sumo.leader: ..."``).
    platoon_length_m
        Insertion mode: the length of road the platoon needs on the route's first edge [m].
    depart_lane
        Insertion mode: the lane the platoon is inserted on, driving with lane changes off;
        None skips the lane-level check.

    Raises
    ------
    ConfigError
        One line naming the file, key, vehicle, route or edge at fault.
    """
    cfg_path = Path(sumo.sumocfg)
    if not cfg_path.is_absolute():
        cfg_path = Path(base_dir) / cfg_path
    cfg_path = cfg_path.resolve()
    key = f"{where}.sumocfg"
    options = _read_cfg(cfg_path, key)
    folder = cfg_path.parent
    if not options.get("net-file"):
        raise ConfigError(f"{key}: {cfg_path} names no net-file")
    net_path = _existing(folder, options["net-file"], "net-file", cfg_path, key)
    route_files = tuple(
        _existing(folder, name, "route-files", cfg_path, key)
        for name in _split(options.get("route-files", ""))
    )
    additional_files = tuple(
        _existing(folder, name, "additional-files", cfg_path, key)
        for name in _split(options.get("additional-files", ""))
    )
    begin = _time(options["begin"], f"{key}: {cfg_path}: begin") if "begin" in options else None
    end = _time(options["end"], f"{key}: {cfg_path}: end") if "end" in options else None
    if end is not None and end < 0:
        end = None  # SUMO's default end=-1: no end
    t0 = 0.0 if begin is None else begin

    if sumo.depart_s < t0 or (end is not None and sumo.depart_s >= end):
        span = f"[{_s(t0)}, {_s(end)})" if end is not None else f"[{_s(t0)}, inf)"
        raise ConfigError(
            f"{where}.depart_s: {_s(sumo.depart_s)} s is outside the time range "
            f"{span} s of {cfg_path}"
        )

    demand = _Demand()
    for path in additional_files + route_files:  # SUMO loads additional files first
        _read_demand(path, demand, key)

    files = SumoFiles(cfg_path, net_path, route_files, additional_files, begin, end)
    if not sumo.leader:
        return _check_insertion(sumo, demand, files, where, platoon_length_m, depart_lane)
    return _check_takeover(sumo, demand, files, n_followers, where)


# ---------------------------------------------------------------------------------- files


def _read_cfg(path: Path, key: str) -> dict[str, str]:
    if not path.exists():
        raise ConfigError(f"{key}: file not found: {path}")
    root = _parse_root(path, key)
    options: dict[str, str] = {}
    for elem in root.iter():
        name = _OPTION_NAMES.get(_tag(elem))
        if name is not None and elem.get("value") is not None:
            options[name] = elem.get("value", "").strip()
    return options


def _parse_root(path: Path, key: str) -> ET.Element:
    try:
        with _open(path) as fh:
            return ET.parse(fh).getroot()
    except ET.ParseError as exc:
        raise ConfigError(f"{key}: {path} is not valid XML ({_one_line(exc)})") from None
    except OSError as exc:
        raise ConfigError(f"{key}: cannot read {path} ({exc.strerror or exc})") from None


def _open(path: Path):
    with open(path, "rb") as fh:
        gzipped = fh.read(2) == b"\x1f\x8b"
    return gzip.open(path, "rb") if gzipped else open(path, "rb")


def _existing(folder: Path, name: str, option: str, cfg: Path, key: str) -> Path:
    path = Path(name)
    path = (path if path.is_absolute() else folder / path).resolve()
    if not path.is_file():
        raise ConfigError(f"{key}: {option} not found: {path} (named in {cfg})")
    return path


def _split(value: str) -> list[str]:
    return [v for v in re.split(r"[,\s]+", value) if v]


def _iter_top(path: Path, key: str) -> Iterator[ET.Element]:
    """Stream the children of the root element (each with its subtree), then drop them."""
    try:
        with _open(path) as fh:
            depth, root = 0, None
            for event, elem in ET.iterparse(fh, events=("start", "end")):
                if event == "start":
                    depth += 1
                    if depth == 1:
                        root = elem
                    continue
                depth -= 1
                if depth == 1:
                    yield elem
                    assert root is not None
                    root.clear()
    except ET.ParseError as exc:
        raise ConfigError(f"{key}: {path} is not valid XML ({_one_line(exc)})") from None
    except OSError as exc:
        raise ConfigError(f"{key}: cannot read {path} ({exc.strerror or exc})") from None


def _read_demand(path: Path, demand: _Demand, key: str) -> None:
    demand.files.append(path)
    for elem in _iter_top(path, key):
        tag = _tag(elem)
        what = f"{key}: {path}: <{tag} id='{elem.get('id', '')}'>"
        if tag == "vType":
            _add_vtype(elem, demand)
        elif tag == "vTypeDistribution":
            members = [_add_vtype(v, demand) for v in elem if _tag(v) == "vType"]
            classes = [c for m in members for c in m]
            for ref in _split(elem.get("vTypes", "")):
                classes.extend(demand.vtypes.get(ref, ()))
            demand.vtypes[elem.get("id", "")] = tuple(dict.fromkeys(classes))
            demand.user_vtypes.add(elem.get("id", ""))
            demand.distributions.add(elem.get("id", ""))
        elif tag == "route":
            demand.routes[elem.get("id", "")] = (tuple(_split(elem.get("edges", ""))),)
        elif tag == "routeDistribution":
            demand.routes[elem.get("id", "")] = _route_distribution(elem, demand)
        elif tag in ("vehicle", "trip"):
            depart = elem.get("depart", "0")
            demand.vehicles[elem.get("id", "")] = _Vehicle(
                elem.get("id", ""),
                tag,
                elem.get("type", "DEFAULT_VEHTYPE"),
                _route_spec(elem, demand),
                path,
                _depart(depart, what),
            )
        elif tag == "flow":
            demand.flows[elem.get("id", "")] = _flow(elem, demand, path, what)


def _add_vtype(elem: ET.Element, demand: _Demand) -> tuple[str, ...]:
    classes = (elem.get("vClass", DEFAULT_VCLASS),)
    demand.vtypes[elem.get("id", "")] = classes
    demand.user_vtypes.add(elem.get("id", ""))
    return classes


def _route_distribution(elem: ET.Element, demand: _Demand) -> tuple[tuple[str, ...], ...]:
    members: list[tuple[str, ...]] = []
    for r in elem:
        if _tag(r) != "route":
            continue
        if r.get("refId"):
            members.extend(demand.routes.get(r.get("refId", ""), ()))
        else:
            edges = tuple(_split(r.get("edges", "")))
            if r.get("id"):
                demand.routes[r.get("id", "")] = (edges,)
            members.append(edges)
    for ref in _split(elem.get("routes", "")):
        members.extend(demand.routes.get(ref, ()))
    return tuple(members)


def _route_spec(elem: ET.Element, demand: _Demand) -> _RouteSpec:
    if elem.get("route"):
        return _RouteSpec(ref=elem.get("route"))
    for child in elem:
        if _tag(child) == "route":
            return _RouteSpec(edges=(tuple(_split(child.get("edges", ""))),))
        if _tag(child) == "routeDistribution":
            return _RouteSpec(edges=_route_distribution(child, demand))
    if elem.get("from") or elem.get("to"):
        stops = [elem.get("from", ""), *_split(elem.get("via", "")), elem.get("to", "")]
        return _RouteSpec(stops=tuple(s for s in stops if s))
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
    return _RouteSpec(unchecked=", ".join(other) or "no route")


def _depart(value: str, what: str) -> float | None:
    value = value.strip()
    if value in ("triggered", "containerTriggered", "split", "now"):
        return None
    if value == "begin":
        return -math.inf  # placeholder: the configuration's begin (see _platoon_vehicle)
    return _time(value, f"{what} depart")


def _flow(elem: ET.Element, demand: _Demand, path: Path, what: str) -> _Flow:
    flow = _Flow(
        elem.get("id", ""), elem.get("type", "DEFAULT_VEHTYPE"), _route_spec(elem, demand), path
    )
    if elem.get("begin") is not None:
        begin = _depart(elem.get("begin", "0"), what + " begin")
        flow.begin = 0.0 if begin is None or begin == -math.inf else begin
    if elem.get("end") is not None:
        flow.end = _time(elem.get("end", ""), f"{what} end")
    if elem.get("number") is not None:
        flow.number = int(_number(elem.get("number", ""), f"{what} number"))
    period = elem.get("period")
    if elem.get("probability") is not None:
        flow.rate = _number(elem.get("probability", ""), f"{what} probability")
    elif period is not None and period.strip().startswith("exp("):
        flow.rate = _number(period.strip()[4:].rstrip(")"), f"{what} period")
    elif period is not None:
        flow.period = _time(period, f"{what} period")
    elif elem.get("vehsPerHour") is not None:
        vph = _number(elem.get("vehsPerHour", ""), f"{what} vehsPerHour")
        flow.period = 3600.0 / vph if vph > 0 else math.inf
    return flow


# ---------------------------------------------------------------------------------- insertion


def _check_insertion(
    sumo: SumoScenario,
    demand: _Demand,
    files: SumoFiles,
    where: str,
    platoon_length_m: float,
    depart_lane: int | None,
) -> SumoFiles:
    if sumo.route not in demand.routes:
        raise ConfigError(
            f"{where}.route: route '{sumo.route}' is not defined in "
            f"{demand.names()}{_hint(sumo.route, demand.routes)}"
        )
    if sumo.vtype not in demand.vtypes:
        raise ConfigError(
            f"{where}.vtype: vType '{sumo.vtype}' is not defined in "
            f"{demand.names()}{_hint(sumo.vtype, demand.user_vtypes)}"
        )
    classes = demand.vtypes[sumo.vtype]
    net = _read_net(files.net, f"{where}.sumocfg")
    what = f"route '{sumo.route}'"
    for edges in demand.routes[sumo.route]:
        _check_edges(
            net, files.net, edges, classes, what, f"{where}.route", f" (vType '{sumo.vtype}')"
        )
        first = net.getEdge(edges[0])
        if first.getLength() < platoon_length_m:
            raise ConfigError(
                f"{where}.route: first edge '{edges[0]}' of {what} is "
                f"{first.getLength():.1f} m long, shorter than the platoon "
                f"({platoon_length_m:.1f} m)"
            )
        if sumo.depart_pos_m > first.getLength():
            raise ConfigError(
                f"{where}.depart_pos_m: {_s(sumo.depart_pos_m)} m is beyond the end "
                f"of edge '{edges[0]}' ({first.getLength():.1f} m), the first edge "
                f"of {what}"
            )
        if depart_lane is not None:
            for vclass in classes:
                _check_lanes(edges, net, depart_lane, vclass, what, f"{where}.route")
    return files


def _check_lanes(
    edges: tuple[str, ...], net, depart_lane: int, vclass: str, what: str, key: str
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


# ---------------------------------------------------------------------------------- take-over


def _check_takeover(
    sumo: SumoScenario, demand: _Demand, files: SumoFiles, n_followers: int, where: str
) -> SumoFiles:
    t0 = 0.0 if files.begin_s is None else files.begin_s
    leader = _platoon_vehicle(sumo.leader, demand, files, f"{where}.leader")
    platoon, keys = [leader], ["leader"]
    if sumo.follower_prefix or sumo.follower_vtype:
        key = "follower_vtype" if sumo.follower_vtype else "follower_prefix"
        followers = _matching_followers(sumo, demand, files, n_followers, leader, where)
        platoon += followers
        keys += [key] * len(followers)
    else:
        for i, vid in enumerate(sumo.followers):
            platoon.append(_platoon_vehicle(vid, demand, files, f"{where}.followers[{i}]"))
            keys.append(f"followers[{i}]")
    seen: dict[str, str] = {}
    for veh, key in zip(platoon, keys, strict=True):
        if veh.id in seen:
            raise ConfigError(
                f"{where}.{key}: vehicle '{veh.id}' is already in the platoon ({seen[veh.id]})"
            )
        seen[veh.id] = key
        _check_departure(veh, files, t0, sumo.depart_s, f"{where}.{key}")
    net = _read_net(files.net, f"{where}.sumocfg")
    for veh, key in zip(platoon, keys, strict=True):
        _check_vehicle_route(veh, demand, net, files.net, f"{where}.{key}")
    return SumoFiles(
        files.sumocfg,
        files.net,
        files.route_files,
        files.additional_files,
        files.begin_s,
        files.end_s,
        leader.id,
        tuple(v.id for v in platoon[1:]),
    )


def _platoon_vehicle(vid: str, demand: _Demand, files: SumoFiles, key: str) -> _Platoon:
    """The vehicle ``vid`` of the files (or of a flow); ConfigError if it does not exist."""
    t0 = 0.0 if files.begin_s is None else files.begin_s
    if vid in demand.vehicles:
        veh = demand.vehicles[vid]
        return _Platoon(vid, t0 if veh.depart == -math.inf else veh.depart, veh)
    flow_id, _, index = vid.rpartition(".")
    if flow_id in demand.flows and index.isdigit() and str(int(index)) == index:
        flow = demand.flows[flow_id]
        depart, count = _flow_vehicle(flow, int(index), t0, files.end_s)
        if depart is None:
            first = f"{flow_id}.0 to {flow_id}.{count - 1}" if count else "none"
            raise ConfigError(
                f"{key}: vehicle '{vid}' is never made: flow '{flow_id}' makes "
                f"{count} vehicle{'s' if count != 1 else ''} ({first}) in "
                f"{flow.file.name}"
            )
        return _Platoon(vid, depart, flow, flow.random)
    raise ConfigError(
        f"{key}: vehicle '{vid}' is not defined in {demand.names()} (no "
        f"<vehicle>, <trip> or <flow> makes it){_vehicle_hint(vid, demand)}"
    )


def _flow_vehicle(
    flow: _Flow, index: int, t0: float, end: float | None
) -> tuple[float | None, int]:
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
        count = _due_before(f_end - flow.begin, period)
        if flow.number is not None:
            count = flow.number if flow.end is None else min(flow.number, count)
    elif flow.number is not None:
        period, count = (f_end - flow.begin) / max(flow.number, 1), flow.number
    else:
        return None, 0  # no rate at all: SUMO refuses such a flow
    skipped = _due_before(t0 - flow.begin, period) if t0 > flow.begin else 0
    count = max(count - skipped, 0)
    if index >= count:
        return None, count
    return flow.begin + (skipped + index) * period, count


def _due_before(span: float, period: float) -> int:
    """Number of k >= 0 with k * period < span."""
    if span <= 0:
        return 0
    if not period > 0 or math.isinf(period):
        return 1
    return math.ceil(span / period - _EPS)


def _matching_followers(
    sumo: SumoScenario, demand: _Demand, files: SumoFiles, n: int, leader: _Platoon, where: str
) -> list[_Platoon]:
    """The first ``n`` vehicles, in departure order, whose id starts with ``follower_prefix``
    (whose type is ``follower_vtype``) and that depart behind the leader (at or after its
    departure) and by ``depart_s``.

    A random flow's vehicle ``k`` is assumed to depart at its expected time
    ``begin + (k + 1) / rate`` for this choice.
    """
    prefix, vtype = sumo.follower_prefix, sumo.follower_vtype  # one of them is empty
    key = f"{where}.follower_vtype" if vtype else f"{where}.follower_prefix"
    if vtype:
        if vtype not in demand.vtypes:
            raise ConfigError(
                f"{key}: vType '{vtype}' is not defined in "
                f"{demand.names()}{_hint(vtype, demand.user_vtypes)}"
            )
        if vtype in demand.distributions:
            raise ConfigError(
                f"{key}: '{vtype}' is a vTypeDistribution: SUMO gives each of its "
                f"vehicles one of its member vTypes; name a vType"
            )

    def typed(src: _Vehicle | _Flow) -> bool:
        return not vtype or src.type == vtype

    t0 = 0.0 if files.begin_s is None else files.begin_s
    lo = t0 if leader.depart is None else max(leader.depart, t0)
    hi = sumo.depart_s
    found: list[tuple[float, int, _Platoon]] = []
    for veh in demand.vehicles.values():
        if veh.id.startswith(prefix) and typed(veh) and veh.id != leader.id:
            depart = t0 if veh.depart == -math.inf else veh.depart
            if depart is not None and lo <= depart <= hi:
                found.append((depart, len(found), _Platoon(veh.id, depart, veh)))
    for flow in filter(typed, demand.flows.values()):
        taken = 0
        for index in _matching_indices(flow.id, prefix):  # prefix "": every index
            depart, _ = _flow_vehicle(flow, index, t0, files.end_s)
            order = depart
            if flow.random and depart is not None:
                assert flow.rate is not None
                order = max(flow.begin, t0) + (index + 1) / flow.rate if flow.rate > 0 else math.inf
            if order is None or order > hi or taken > n:
                break  # departures grow with the index; n + 1 (one may be the leader) suffice
            vid = f"{flow.id}.{index}"
            if order >= lo and vid != leader.id:
                found.append((order, len(found), _Platoon(vid, depart, flow, flow.random)))
                taken += 1
    found.sort(key=lambda x: (x[0], x[1]))
    if len(found) < n:
        one = len(found) == 1
        match = (
            f"{'has' if one else 'have'} vType '{vtype}'"
            if vtype
            else f"start{'s' if one else ''} with '{prefix}'"
        )
        raise ConfigError(
            f"{key}: {len(found)} vehicle{'' if one else 's'} other than the leader "
            f"{match} and depart{'s' if one else ''} between the leader ({_s(lo)} s) "
            f"and depart_s ({_s(hi)} s); need {n} followers"
        )
    return [p for _, _, p in found[:n]]


def _matching_indices(flow_id: str, prefix: str) -> Iterator[int]:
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


def _check_departure(veh: _Platoon, files: SumoFiles, t0: float, depart_s: float, key: str) -> None:
    if veh.depart is None:
        return  # triggered: cannot be known
    what = (
        f"vehicle '{veh.id}' (flow '{veh.source.id}'"
        f"{', random: its earliest possible departure' if veh.random else ''})"
        if isinstance(veh.source, _Flow)
        else f"vehicle '{veh.id}'"
    )
    at = f"departs at {_s(veh.depart)} s"
    if veh.depart < t0:
        raise ConfigError(
            f"{key}: {what} {at}, before the begin {_s(t0)} s of "
            f"{files.sumocfg.name}, so SUMO discards it and it never departs"
        )
    if files.end_s is not None and veh.depart >= files.end_s:
        raise ConfigError(
            f"{key}: {what} never departs: it {at}, not before the end "
            f"{_s(files.end_s)} s of {files.sumocfg.name}"
        )
    if veh.depart > depart_s:
        raise ConfigError(
            f"{key}: {what} {at}, after the take-over time depart_s = {_s(depart_s)} s"
        )


def _check_vehicle_route(veh: _Platoon, demand: _Demand, net, net_path: Path, key: str) -> None:
    src = veh.source
    if src.type not in demand.vtypes:
        raise ConfigError(
            f"{key}: vehicle '{veh.id}' has type '{src.type}', which is not "
            f"defined in {demand.names()}"
        )
    classes = demand.vtypes[src.type]
    note = f" (vehicle '{veh.id}', type '{src.type}')"
    own = f" (type '{src.type}')"
    spec = src.route
    if spec.ref is not None:
        if spec.ref not in demand.routes:
            raise ConfigError(
                f"{key}: vehicle '{veh.id}' has route '{spec.ref}', which is not "
                f"defined in {demand.names()}"
            )
        for edges in demand.routes[spec.ref]:
            _check_edges(net, net_path, edges, classes, f"route '{spec.ref}'", key, note)
    for edges in spec.edges:
        _check_edges(net, net_path, edges, classes, f"the route of vehicle '{veh.id}'", key, own)
    if spec.unchecked == "no route":
        raise ConfigError(f"{key}: vehicle '{veh.id}' has no route (no route, from or to)")
    if spec.stops:
        what = f"the trip of vehicle '{veh.id}'"
        _check_edges(net, net_path, spec.stops, classes, what, key, own, connected=False)
        for a, b in itertools.pairwise(spec.stops):
            for vclass in classes:
                path, _ = net.getShortestPath(net.getEdge(a), net.getEdge(b), vClass=vclass)
                if path is None:
                    raise ConfigError(
                        f"{key}: no path from edge '{a}' to edge '{b}' for vClass "
                        f"'{vclass}' on {what}{own}"
                    )


# ---------------------------------------------------------------------------------- network


def _read_net(path: Path, key: str):
    import sumolib  # late import: only needed once the files are known to exist

    try:
        return sumolib.net.readNet(str(path), withFoes=False)
    except Exception as exc:  # a broken network: sumolib raises whatever its parser raises
        raise ConfigError(f"{key}: cannot read the network {path} ({_one_line(exc)})") from None


def _check_edges(
    net,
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


# ---------------------------------------------------------------------------------- helpers


def _tag(elem: ET.Element) -> str:
    return elem.tag.rsplit("}", 1)[-1] if isinstance(elem.tag, str) else ""


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _number(value: str, what: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise ConfigError(f"{what}: '{value}' is not a number") from None
    if not math.isfinite(x):
        raise ConfigError(f"{what}: '{value}' is not a finite number")
    return x


def _time(value: str, what: str) -> float:
    """SUMO time: seconds, or ``[[D:]H:]M:S``."""
    value = value.strip()
    if ":" not in value:
        return _number(value, what)
    parts = value.split(":")
    if len(parts) > 4:
        raise ConfigError(f"{what}: '{value}' is not a time")
    total = 0.0
    for part, unit in zip(reversed(parts), (1.0, 60.0, 3600.0, 86400.0), strict=False):
        total += _number(part, what) * unit
    return total


def _s(t: float | None) -> str:
    """A time for a message: 3600 -> '3600', 4.615384 -> '4.615'."""
    if t is None:
        return "none"
    return f"{t:.3f}".rstrip("0").rstrip(".")


def _hint(name: str, valid: Iterable[str]) -> str:
    valid = list(valid)
    if not valid:
        return ""
    close = difflib.get_close_matches(name, valid[:5000], n=1)
    if close:
        return f" (did you mean '{close[0]}'?)"
    if len(valid) <= 10:
        return f" (defined: {', '.join(sorted(valid))})"
    return ""


def _vehicle_hint(vid: str, demand: _Demand) -> str:
    flows = [f"{f}.N" for f in demand.flows]
    return _hint(vid, itertools.chain(demand.vehicles, flows))
