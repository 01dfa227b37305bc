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
the configuration's ``[begin, end)``. ``extra_args`` and the ``.sumocfg``'s outputs pass
:mod:`perl_sumo.sim.sumo.user_options` (no option perl-sumo sets, nothing written outside the
run folder).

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
``from``/``via``/``to`` edges must be joined by a path for that vClass). When the vehicles of a
``<flow>`` depart is modelled in :mod:`perl_sumo.sim.sumo.demand` (its module doc).

Against the network (read once): every ``kpi_edges`` entry is an edge; every ``<tlLogic>`` of
the additional files programmes a light of the network; every detector (``inductionLoop``,
``e2Detector``, ...) of the additional files sits on a lane of it.

Not checked: ``<include>`` elements, TAZ-, junction- and position-based trips (``fromTaz``,
``fromJunction``, ``fromXY``...), the order of vehicles on the road, and whether the route files
are sorted by departure (SUMO ignores out-of-order entries that are loaded too late), and, for
``follower_vtype``, vehicles typed by a ``<vTypeDistribution>`` (their vType is drawn at random).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.demand import Demand, read_demand
from perl_sumo.sim.sumo.files import (
    SumoConfig,
    fmt_s,
    hint,
    iter_top,
    read_sumocfg,
    split_list,
    tag_name,
)
from perl_sumo.sim.sumo.network import check_edges, check_lanes, read_net
from perl_sumo.sim.sumo.takeover import check_takeover
from perl_sumo.sim.sumo.user_options import check_extra_args, sumocfg_outputs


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
    config = read_sumocfg(cfg_path, key)
    if config.net is None:
        raise ConfigError(f"{key}: {cfg_path} names no net-file")
    for option, paths in (
        ("net-file", (config.net,)),
        ("route-files", config.route_files),
        ("additional-files", config.additional_files),
    ):
        for path in paths:
            if not path.is_file():
                raise ConfigError(f"{key}: {option} not found: {path} (named in {cfg_path})")
    t0 = 0.0 if config.begin_s is None else config.begin_s
    end = config.end_s
    if sumo.depart_s < t0 or (end is not None and sumo.depart_s >= end):
        span = f"[{fmt_s(t0)}, {fmt_s(end)})" if end is not None else f"[{fmt_s(t0)}, inf)"
        raise ConfigError(
            f"{where}.depart_s: {fmt_s(sumo.depart_s)} s is outside the time range "
            f"{span} s of {cfg_path}"
        )
    sumocfg_outputs(cfg_path, key)  # refuses output-prefix, save-state.*
    check_extra_args(sumo.extra_args, f"{where}.extra_args")

    demand = Demand()
    for path in config.inputs:  # SUMO loads additional files first
        read_demand(path, demand, key)

    files = SumoFiles(
        config.path,
        config.net,
        config.route_files,
        config.additional_files,
        config.begin_s,
        config.end_s,
    )
    net = read_net(files.net, key) if _needs_net(sumo, config) else None
    if net is not None:
        check_against_net(sumo, config, net, where)
    if not sumo.leader:
        return _check_insertion(sumo, demand, files, where, platoon_length_m, depart_lane, net)
    followers = check_takeover(sumo, demand, config, n_followers, where)
    return SumoFiles(
        config.path,
        config.net,
        config.route_files,
        config.additional_files,
        config.begin_s,
        config.end_s,
        sumo.leader,
        followers,
    )


DETECTOR_TAGS = frozenset(
    {"inductionLoop", "e1Detector", "instantInductionLoop", "e2Detector", "laneAreaDetector"}
)
"""Elements of an additional file that sit on a lane (``lane``, or ``lanes`` for an e2)."""


def _needs_net(sumo: SumoScenario, config: SumoConfig) -> bool:
    return not sumo.leader or bool(sumo.kpi_edges) or bool(_on_the_net(config, ""))


def _on_the_net(config: SumoConfig, key: str) -> list[tuple[Path, ET.Element]]:
    """The additional files' traffic-light programmes and detectors, with their file."""
    return [
        (path, elem)
        for path in config.additional_files
        for elem in iter_top(path, key)
        if tag_name(elem) == "tlLogic" or tag_name(elem) in DETECTOR_TAGS
    ]


def check_against_net(sumo: SumoScenario, config: SumoConfig, net: Any, where: str) -> None:
    """What SUMO would refuse at its start, found first: a ``kpi_edges`` entry that is no edge of
    the network, a traffic-light programme (``<tlLogic>``) of an additional file for a light the
    network does not have, a detector on a lane the network does not have."""
    for edge in sumo.kpi_edges:
        if not net.hasEdge(edge):
            names = [e.getID() for e in net.getEdges()]
            raise ConfigError(
                f"{where}.kpi_edges: edge '{edge}' is not in the network {config.net}"
                f"{hint(edge, names)}"
            )
    lights = {t.getID() for t in net.getTrafficLights()}
    for path, elem in _on_the_net(config, f"{where}.sumocfg"):
        ident = elem.get("id", "")
        if tag_name(elem) == "tlLogic":
            if ident not in lights:
                raise ConfigError(
                    f"{where}.sumocfg: {path}: <tlLogic id='{ident}'> programmes a traffic "
                    f"light that is not in the network {config.net}{hint(ident, lights)}"
                )
            continue
        for lane in split_list(elem.get("lane", "") or elem.get("lanes", "")):
            if not net.hasEdge(lane.rpartition("_")[0]) or not _has_lane(net, lane):
                raise ConfigError(
                    f"{where}.sumocfg: {path}: <{tag_name(elem)} id='{ident}'> is on lane "
                    f"'{lane}', which is not in the network {config.net}"
                )


def _has_lane(net: Any, lane: str) -> bool:
    edge, _, index = lane.rpartition("_")
    return index.isdigit() and int(index) < net.getEdge(edge).getLaneNumber()


def _check_insertion(
    sumo: SumoScenario,
    demand: Demand,
    files: SumoFiles,
    where: str,
    platoon_length_m: float,
    depart_lane: int | None,
    net: Any = None,
) -> SumoFiles:
    if sumo.route not in demand.routes:
        raise ConfigError(
            f"{where}.route: route '{sumo.route}' is not defined in "
            f"{demand.names()}{hint(sumo.route, demand.routes)}"
        )
    if sumo.vtype not in demand.vtypes:
        raise ConfigError(
            f"{where}.vtype: vType '{sumo.vtype}' is not defined in "
            f"{demand.names()}{hint(sumo.vtype, demand.user_vtypes)}"
        )
    classes = demand.vtypes[sumo.vtype]
    if net is None:
        net = read_net(files.net, f"{where}.sumocfg")
    what = f"route '{sumo.route}'"
    for edges in demand.routes[sumo.route]:
        check_edges(
            net, files.net, edges, classes, what, f"{where}.route", f" (vType '{sumo.vtype}')"
        )
        first = net.getEdge(edges[0])
        if first.getLength() < platoon_length_m:
            raise ConfigError(
                f"{where}.route: first edge '{edges[0]}' of {what} is "
                f"{first.getLength():.1f} m long, shorter than the platoon "
                f"({platoon_length_m:.1f} m)"
            )
        if sumo.depart_pos_m is not None and sumo.depart_pos_m > first.getLength():
            raise ConfigError(
                f"{where}.depart_pos_m: {fmt_s(sumo.depart_pos_m)} m is beyond the end "
                f"of edge '{edges[0]}' ({first.getLength():.1f} m), the first edge "
                f"of {what}"
            )
        if depart_lane is not None:
            for vclass in classes:
                check_lanes(edges, net, depart_lane, vclass, what, f"{where}.route")
    return files
