"""Validation of a take-over ``sumo`` block: the leader and followers exist, depart in time, can
drive their routes.

Called by :func:`perl_sumo.sim.sumo.check.check_sumo_scenario` (whose module doc lists what is
checked); when flow vehicles depart is :mod:`perl_sumo.sim.sumo.demand`'s model.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.demand import Demand, DemandVehicle, Flow, flow_vehicle, matching_indices
from perl_sumo.sim.sumo.files import SumoConfig, fmt_s, hint
from perl_sumo.sim.sumo.network import check_edges, read_net


@dataclass(frozen=True)
class Platoon:
    """A vehicle to take over: its id, its desired departure and its source."""

    id: str
    depart: float | None
    source: DemandVehicle | Flow
    random: bool = False


def check_takeover(
    sumo: SumoScenario, demand: Demand, files: SumoConfig, n_followers: int, where: str
) -> tuple[str, ...]:
    """Check the take-over of ``sumo`` (module doc); the followers' ids, front to back."""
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
    assert files.net is not None, "check_sumo_scenario refuses a configuration without a net-file"
    net = read_net(files.net, f"{where}.sumocfg")
    for veh, key in zip(platoon, keys, strict=True):
        _check_vehicle_route(veh, demand, net, files.net, f"{where}.{key}")
    return tuple(v.id for v in platoon[1:])


def _platoon_vehicle(vid: str, demand: Demand, files: SumoConfig, key: str) -> Platoon:
    """The vehicle ``vid`` of the files (or of a flow); ConfigError if it does not exist."""
    t0 = 0.0 if files.begin_s is None else files.begin_s
    if vid in demand.vehicles:
        veh = demand.vehicles[vid]
        return Platoon(vid, t0 if veh.depart == -math.inf else veh.depart, veh)
    flow_id, _, index = vid.rpartition(".")
    if flow_id in demand.flows and index.isdigit() and str(int(index)) == index:
        flow = demand.flows[flow_id]
        depart, count = flow_vehicle(flow, int(index), t0, files.end_s)
        if depart is None:
            first = f"{flow_id}.0 to {flow_id}.{count - 1}" if count else "none"
            raise ConfigError(
                f"{key}: vehicle '{vid}' is never made: flow '{flow_id}' makes "
                f"{count} vehicle{'s' if count != 1 else ''} ({first}) in "
                f"{flow.file.name}"
            )
        return Platoon(vid, depart, flow, flow.random)
    raise ConfigError(
        f"{key}: vehicle '{vid}' is not defined in {demand.names()} (no "
        f"<vehicle>, <trip> or <flow> makes it){_vehicle_hint(vid, demand)}"
    )


def _matching_followers(
    sumo: SumoScenario, demand: Demand, files: SumoConfig, n: int, leader: Platoon, where: str
) -> list[Platoon]:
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
                f"{demand.names()}{hint(vtype, demand.user_vtypes)}"
            )
        if vtype in demand.distributions:
            raise ConfigError(
                f"{key}: '{vtype}' is a vTypeDistribution: SUMO gives each of its "
                f"vehicles one of its member vTypes; name a vType"
            )

    def typed(src: DemandVehicle | Flow) -> bool:
        return not vtype or src.type == vtype

    t0 = 0.0 if files.begin_s is None else files.begin_s
    lo = t0 if leader.depart is None else max(leader.depart, t0)
    hi = sumo.depart_s
    found: list[tuple[float, int, Platoon]] = []
    for veh in demand.vehicles.values():
        if veh.id.startswith(prefix) and typed(veh) and veh.id != leader.id:
            depart = t0 if veh.depart == -math.inf else veh.depart
            if depart is not None and lo <= depart <= hi:
                found.append((depart, len(found), Platoon(veh.id, depart, veh)))
    for flow in filter(typed, demand.flows.values()):
        taken = 0
        for index in matching_indices(flow.id, prefix):  # prefix "": every index
            depart, _ = flow_vehicle(flow, index, t0, files.end_s)
            order = depart
            if flow.random and depart is not None:
                assert flow.rate is not None
                order = max(flow.begin, t0) + (index + 1) / flow.rate if flow.rate > 0 else math.inf
            if order is None or order > hi or taken > n:
                break  # departures grow with the index; n + 1 (one may be the leader) suffice
            vid = f"{flow.id}.{index}"
            if order >= lo and vid != leader.id:
                found.append((order, len(found), Platoon(vid, depart, flow, flow.random)))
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
            f"{match} and depart{'s' if one else ''} between the leader ({fmt_s(lo)} s) "
            f"and depart_s ({fmt_s(hi)} s); need {n} followers"
        )
    return [p for _, _, p in found[:n]]


def _check_departure(veh: Platoon, files: SumoConfig, t0: float, depart_s: float, key: str) -> None:
    if veh.depart is None:
        return  # triggered: cannot be known
    what = (
        f"vehicle '{veh.id}' (flow '{veh.source.id}'"
        f"{', random: its earliest possible departure' if veh.random else ''})"
        if isinstance(veh.source, Flow)
        else f"vehicle '{veh.id}'"
    )
    at = f"departs at {fmt_s(veh.depart)} s"
    if veh.depart < t0:
        raise ConfigError(
            f"{key}: {what} {at}, before the begin {fmt_s(t0)} s of "
            f"{files.path.name}, so SUMO discards it and it never departs"
        )
    if files.end_s is not None and veh.depart >= files.end_s:
        raise ConfigError(
            f"{key}: {what} never departs: it {at}, not before the end "
            f"{fmt_s(files.end_s)} s of {files.path.name}"
        )
    if veh.depart > depart_s:
        raise ConfigError(
            f"{key}: {what} {at}, after the take-over time depart_s = {fmt_s(depart_s)} s"
        )


def _check_vehicle_route(veh: Platoon, demand: Demand, net: Any, net_path: Path, key: str) -> None:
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
            check_edges(net, net_path, edges, classes, f"route '{spec.ref}'", key, note)
    for edges in spec.edges:
        check_edges(net, net_path, edges, classes, f"the route of vehicle '{veh.id}'", key, own)
    if spec.unchecked == "no route":
        raise ConfigError(f"{key}: vehicle '{veh.id}' has no route (no route, from or to)")
    if spec.stops:
        what = f"the trip of vehicle '{veh.id}'"
        check_edges(net, net_path, spec.stops, classes, what, key, own, connected=False)
        for a, b in itertools.pairwise(spec.stops):
            for vclass in classes:
                path, _ = net.getShortestPath(net.getEdge(a), net.getEdge(b), vClass=vclass)
                if path is None:
                    raise ConfigError(
                        f"{key}: no path from edge '{a}' to edge '{b}' for vClass "
                        f"'{vclass}' on {what}{own}"
                    )


def _vehicle_hint(vid: str, demand: Demand) -> str:
    flows = [f"{f}.N" for f in demand.flows]
    return hint(vid, itertools.chain(demand.vehicles, flows))
