"""The road along the platoon leader's route in a SUMO network: where each route edge starts in
road position, and the marks along it (on- and off-ramps, lane drops and gains, traffic lights).

Road position is the step log's ``road_pos_m`` (the plant's ``road_offset_m``): the distance
along the leader's route from the start of its first edge. The plant counts the edges before the
one the leader starts on by the length of their lane 0, then the leader's odometer, which counts
the junction (internal) lanes it drives through. So here the start of route edge ``i + 1`` is
the start of edge ``i`` plus, up to the leader's first edge, the length of lane 0 of edge ``i``,
and after it the length of the lane the leader drove on edge ``i`` plus the internal lanes of its
connection to edge ``i + 1``. A vehicle on lane ``l`` of a route edge, or on an internal lane
between two consecutive route edges, at lane position ``pos`` is at road position
``start(l) + pos`` (:meth:`Road.road_pos`).

Marks (:class:`Mark`, their kinds in :data:`KINDS`), between consecutive route edges ``a -> b``:

* ``on-ramp`` at the start of ``b``: another (non-internal) edge has a connection into ``b``;
* ``off-ramp`` at the end of ``a``: ``a`` has a connection to another edge (not a turnaround);
* ``lane drop`` / ``lane gain`` at the end of ``a``: ``b`` has fewer / more lanes open to the
  vClass than ``a`` has lanes that do not only lead off the route (an exit lane is no drop);
* ``speed limit`` at the end of ``a``: the fastest lane open to the vClass on ``b`` has another
  speed limit than on ``a`` (detail ``'120 -> 100 km/h'``);
* ``traffic light`` at the end of ``a`` (its stop line): a connection ``a -> b`` (on the last
  edge: any connection) is controlled by a traffic light. The side streets of a signalised
  junction are not marked as ramps.

The network is read with ``sumolib.net.readNet`` (with its internal lanes), the ``.sumocfg``
and route files through :mod:`perl_sumo.sim.sumo.files` and :mod:`perl_sumo.sim.sumo.demand`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from perl_sumo.errors import ConfigError
from perl_sumo.sim.sumo.demand import Demand, read_demand
from perl_sumo.sim.sumo.files import SumoConfig, hint, read_sumocfg
from perl_sumo.sim.sumo.network import read_net

KINDS = ("on-ramp", "off-ramp", "lane drop", "lane gain", "speed limit", "traffic light")
"""The kinds of :class:`Mark`."""
SPEED_TOL_MPS = 0.01
"""Speed limits closer than this are the same limit [m/s] (SUMO writes them with two decimals)."""


@dataclass(frozen=True)
class Mark:
    """A feature of the road at a road position."""

    kind: str
    """One of :data:`KINDS`."""
    road_pos_m: float
    """Where [m]: the start of the edge entered (on-ramp) or the end of the edge left (others)."""
    edge: str
    """The route edge it is on."""
    detail: str
    """What: the ramp's edges, ``'4 -> 3 lanes'``, the traffic light's id."""


@dataclass(frozen=True)
class Road:
    """The leader's route in road position (module docstring)."""

    edges: tuple[str, ...]
    """The route's edges, in order."""
    starts_m: tuple[float, ...]
    """Road position of the start of each edge [m]."""
    lane_starts_m: dict[str, float]
    """Lane id (every lane of a route edge, every internal lane between two consecutive route
    edges) -> road position of its start [m]."""
    marks: tuple[Mark, ...]
    """The marks along the route, by road position."""
    end_m: float
    """Road position of the end of the last edge [m]."""
    on_plant_count: bool = True
    """Whether the edge starts are known to count as the plant counts (the platoon inserted on a
    route of the files); if not (a leader taken over: the edges it drove before are unknown),
    the first edge starts at ``first_start_m`` and the road wants :meth:`shifted` onto the step
    log's ``road_pos_m``."""

    def road_pos(self, lane: str, pos_m: float) -> float:
        """Road position of lane position ``pos_m`` on ``lane``; NaN off the route."""
        start = self.lane_starts_m.get(lane)
        return float("nan") if start is None else start + float(pos_m)

    def shifted(self, by_m: float) -> Road:
        """The same road with every road position ``by_m`` further (then on the plant's count)."""
        return Road(
            self.edges,
            tuple(s + by_m for s in self.starts_m),
            {lane: s + by_m for lane, s in self.lane_starts_m.items()},
            tuple(Mark(m.kind, m.road_pos_m + by_m, m.edge, m.detail) for m in self.marks),
            self.end_m + by_m,
        )


def read_network(path: Path | str, key: str = "net-file") -> Any:
    """The SUMO network ``path`` with its internal lanes and traffic-light programs
    (``sumolib.net.Net``); ConfigError ``"<key>: ..."`` if it cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{key}: network not found: {path}")
    return read_net(path, key, withInternal=True, withPrograms=True)


def _internal(edge: Any) -> bool:
    return edge.getFunction() == "internal" or edge.getID().startswith(":")


def _via_chain(net: Any, conn: Any) -> list[Any]:
    """The internal lanes of connection ``conn``, in driving order."""
    chain: list[Any] = []
    lane_id = conn.getViaLaneID()
    while lane_id and len(chain) < 16:
        lane = net.getLane(lane_id)
        chain.append(lane)
        out = lane.getOutgoing()
        if not out:
            break
        to = out[0].getToLane()
        lane_id = out[0].getViaLaneID() or (to.getID() if _internal(to.getEdge()) else "")
    return chain


def _connections(a: Any, b: Any) -> list[Any]:
    return sorted(
        a.getConnections(b), key=lambda c: (c.getFromLane().getIndex(), c.getToLane().getIndex())
    )


def road_along(
    net: Any,
    edges: Sequence[str],
    start_index: int = 0,
    lanes_used: dict[str, int] | None = None,
    first_start_m: float = 0.0,
    vclass: str = "passenger",
    key: str = "route",
) -> Road:
    """The :class:`Road` of route ``edges`` in ``net`` (:func:`read_network`).

    ``start_index``: the route edge the leader started on (the edges before it count by their
    lane 0, as the plant counts them); ``lanes_used``: edge -> index of the lane the leader left
    it on (default: the rightmost lane connected to the next edge); ``first_start_m``: road
    position of the first edge's start; ``vclass``: the lanes counted for drops and gains.
    ConfigError ``"<key>: ..."`` names an edge missing from the network or not connected.
    """
    edges = tuple(edges)
    if not edges:
        raise ConfigError(f"{key}: no edges")
    ids = [e.getID() for e in net.getEdges()]
    for e in edges:
        if not net.hasEdge(e):
            raise ConfigError(f"{key}: edge '{e}' is not in the network{hint(e, ids)}")
    lanes_used = lanes_used or {}
    starts, lane_starts = [float(first_start_m)], {}
    for i, e in enumerate(edges):
        edge = net.getEdge(e)
        for lane in edge.getLanes():
            lane_starts[lane.getID()] = starts[i]
        if i + 1 == len(edges):
            break
        nxt = net.getEdge(edges[i + 1])
        conns = _connections(edge, nxt)
        if not conns:
            raise ConfigError(
                f"{key}: edge '{e}' has no connection to the next edge '{nxt.getID()}'"
            )
        for conn in conns:
            at = starts[i] + conn.getFromLane().getLength()
            for internal in _via_chain(net, conn):
                lane_starts.setdefault(internal.getID(), at)
                at += internal.getLength()
        if i < start_index:
            starts.append(starts[i] + edge.getLane(0).getLength())
            continue
        used = [c for c in conns if c.getFromLane().getIndex() == lanes_used.get(e)]
        conn = (used or conns)[0]
        via = sum(lane.getLength() for lane in _via_chain(net, conn))
        starts.append(starts[i] + conn.getFromLane().getLength() + via)
    last = net.getEdge(edges[-1])
    end = starts[-1] + last.getLane(0).getLength()
    marks = _marks(net, edges, starts, lanes_used, vclass)
    return Road(edges, tuple(starts), lane_starts, marks, end)


def _speed_limit_mps(edge: Any, vclass: str) -> float:
    """The speed limit of the fastest lane of ``edge`` open to ``vclass`` [m/s]."""
    return max((lane.getSpeed() for lane in _open_lanes(edge, vclass)), default=edge.getSpeed())


def _open_lanes(edge: Any, vclass: str) -> list[Any]:
    return [lane for lane in edge.getLanes() if lane.allows(vclass)]


def _marks(
    net: Any, edges: tuple[str, ...], starts: list[float], used: dict[str, int], vclass: str
) -> tuple[Mark, ...]:
    marks = []
    for i, e in enumerate(edges):
        a = net.getEdge(e)
        lane = a.getLane(min(used.get(e, 0), a.getLaneNumber() - 1))
        end = starts[i] + lane.getLength()
        b = net.getEdge(edges[i + 1]) if i + 1 < len(edges) else None
        to_b = (
            _connections(a, b)
            if b is not None
            else [c for o in a.getOutgoing() for c in a.getConnections(o)]
        )
        lights = sorted({c.getTLSID() for c in to_b if c.getTLSID()})
        for tls in lights:
            marks.append(Mark("traffic light", end, e, f"tls {tls}"))
        if b is None:
            continue
        if not lights:
            feeding = sorted(
                x.getID() for x in b.getIncoming() if not _internal(x) and x.getID() != e
            )
            if feeding:
                marks.append(
                    Mark("on-ramp", starts[i + 1], b.getID(), "from " + ", ".join(feeding))
                )
            leaving = sorted(
                o.getID()
                for o in a.getOutgoing()
                if not _internal(o)
                and o.getID() != b.getID()
                and any(c.getDirection() != "t" for c in a.getConnections(o))
            )
            if leaving:
                marks.append(Mark("off-ramp", end, e, "to " + ", ".join(leaving)))
        exits = 0
        for ln in _open_lanes(a, vclass):
            targets = {c.getToLane().getEdge().getID() for c in ln.getOutgoing()}
            exits += bool(targets) and b.getID() not in targets
        through, after = len(_open_lanes(a, vclass)) - exits, len(_open_lanes(b, vclass))
        if after != through:
            kind = "lane drop" if after < through else "lane gain"
            marks.append(Mark(kind, end, e, f"{through} -> {after} lanes"))
        limits = [_speed_limit_mps(x, vclass) for x in (a, b)]
        if abs(limits[0] - limits[1]) > SPEED_TOL_MPS:
            kmh = [round(v * 3.6) for v in limits]
            marks.append(Mark("speed limit", end, e, f"{kmh[0]} -> {kmh[1]} km/h"))
    return tuple(sorted(marks, key=lambda m: (m.road_pos_m, KINDS.index(m.kind))))


def leader_edges(steps: pd.DataFrame) -> tuple[tuple[str, ...], dict[str, int]]:
    """The leader's (vehicle 0's) non-internal edges in the step log, in order of first
    appearance, and the index of the lane it was last on in each. ConfigError if the step log
    has no ``edge`` or ``lane`` column (not a SUMO run's)."""
    missing = [c for c in ("vehicle", "edge", "lane") if c not in steps.columns]
    if missing:
        raise ConfigError(f"step log: no {', '.join(missing)} column (not a SUMO run's)")
    lead = steps[steps["vehicle"] == 0]
    last_lane: dict[str, int] = {}
    for edge, lane in zip(lead["edge"], lead["lane"], strict=True):
        if edge and not str(edge).startswith(":"):
            index = str(lane).rpartition("_")[2]
            last_lane[str(edge)] = int(index) if index.isdigit() else 0
    return tuple(last_lane), last_lane


def route_edges(sumocfg: Path, route_id: str, key: str = "sumocfg") -> tuple[str, ...] | None:
    """The edges of route ``route_id`` (a distribution: its first member) in the route and
    additional files of ``sumocfg``; ``None`` if none defines it."""
    demand = Demand()
    for path in read_sumocfg(sumocfg, key).inputs:
        read_demand(path, demand, key)
    members = demand.routes.get(route_id)
    return members[0] if members else None


def find_input(name: str, bases: Sequence[Path]) -> Path | None:
    """``name`` if absolute and present, else the first ``base / name`` that exists."""
    path = Path(name)
    if path.is_absolute():
        return path if path.is_file() else None
    return next((Path(b) / path for b in bases if (Path(b) / path).is_file()), None)


@dataclass(frozen=True)
class RunFiles:
    """The SUMO inputs of a saved run."""

    sumocfg: Path
    """Its configuration, as found."""
    config: SumoConfig
    """What the configuration names."""
    net: Any
    """Its network (:func:`read_network`)."""


def run_files(record: dict, bases: Sequence[Path]) -> RunFiles:
    """The inputs of a saved SUMO run: its record's ``sumo.sumocfg``, absolute or relative to
    the folder of the record's ``config_file`` (the experiment file it came from) or else the
    first of ``bases`` that has it, and its network. ConfigError ``"run <id>: ..."`` when
    the configuration or the network cannot be found or read."""
    sumo = record.get("config", {}).get("scenario", {}).get("sumo") or {}
    name = str(sumo.get("sumocfg") or "")
    where = f"run {record.get('run_id')}: sumo.sumocfg"
    if record.get("config_file"):  # the experiment file's folder first (records since 12-17)
        bases = (Path(record["config_file"]).parent, *bases)
    cfg = find_input(name, bases) if name else None
    if cfg is None:
        looked = ", ".join(str(b) for b in bases)
        raise ConfigError(f"{where}: '{name}' not found (looked under {looked})")
    config = read_sumocfg(cfg, where)
    if config.net is None:
        raise ConfigError(f"{where}: {cfg} names no net-file")
    return RunFiles(cfg, config, read_network(config.net, where))


def run_road(
    record: dict, steps: pd.DataFrame, bases: Sequence[Path], files: RunFiles | None = None
) -> Road:
    """The road of a saved SUMO run (its inputs: ``files``, or :func:`run_files` under
    ``bases``): the leader's edges from the step log ``steps``, extended to the whole
    ``sumo.route`` when the platoon was inserted on it (no ``sumo.leader``) and the step log's
    edges are a stretch of it (otherwise the road starts at the leader's first edge,
    :attr:`Road.on_plant_count` false). ConfigError as :func:`run_files`."""
    files = files or run_files(record, bases)
    sumo = record.get("config", {}).get("scenario", {}).get("sumo") or {}
    where = f"run {record.get('run_id')}: sumo.sumocfg"
    edges, lanes = leader_edges(steps)
    route = None
    if not sumo.get("leader"):
        route = route_edges(files.sumocfg, str(sumo.get("route") or ""), where)
    start, known = 0, False
    if route and edges and edges[0] in route:
        k = route.index(edges[0])
        if tuple(route[k : k + len(edges)]) == edges:
            edges, start, known = tuple(route), k, True
    key = f"run {record.get('run_id')}: leader route"
    road = road_along(files.net, edges, start, lanes, key=key)
    return road if known else dataclasses.replace(road, on_plant_count=False)
