"""Whether vehicles taken over in SUMO form a platoon: one lane, in order, gaps, no intruder.

:func:`formation_problem` is what the take-over waits on (bounded by ``formation_timeout_s``):
the platoon is formed when every member is driving off junctions, each follower's predecessor
is on its lane or its best continuation (no lane change needed), each follower is behind its
predecessor along its route, each front-to-front spacing is within ``gap_tolerance_m`` of the
reference spacing, and the vehicle directly ahead of each follower (``vehicle.getLeader``) is
its predecessor: no foreign vehicle inside.
"""

from __future__ import annotations

from collections.abc import Sequence

FORMATION_LANE_CHANGE_MODE = 1
"""TraCI lane-change mode of a platoon vehicle from its departure to the take-over: strategic
changes only (those its route needs, e.g. leaving an on-ramp), no cooperative, speed-gain or
keep-right changes; at the take-over it becomes 0 (none)."""


def follows_lane_of(vehicle_api, vid: str, pred: str) -> bool:
    """Whether ``pred`` is on ``vid``'s lane or on its best continuation (no lane change)."""
    lane, target = vehicle_api.getLaneID(vid), vehicle_api.getLaneID(pred)
    for entry in vehicle_api.getBestLanes(vid):
        if entry[0] == lane:
            return target == lane or target in entry[5]
    return False


def formation_problem(
    vehicle_api, ids: Sequence[str], spacing_m: float, tolerance_m: float
) -> tuple[str | None, list[float]]:
    """What keeps ``ids`` (leader first, all present) from being a formed platoon (``None``:
    formed), and each vehicle's front-to-front distance to the leader along its route [m]."""
    if any(vehicle_api.getRoadID(vid).startswith(":") for vid in ids):
        return "a vehicle is on a junction", []
    road, pos = vehicle_api.getRoadID(ids[0]), vehicle_api.getLanePosition(ids[0])
    lane_index = vehicle_api.getLaneIndex(ids[0])
    dist = [0.0]
    for j in range(1, len(ids)):
        vid, pred = ids[j], ids[j - 1]
        if not follows_lane_of(vehicle_api, vid, pred):
            return (
                f"follower '{vid}' (lane '{vehicle_api.getLaneID(vid)}') is not on the lane of "
                f"its predecessor '{pred}' ('{vehicle_api.getLaneID(pred)}')"
            ), []
        d = vehicle_api.getDrivingDistance(vid, road, pos, lane_index)
        if not dist[-1] < d < 1e6:
            return (
                f"follower '{vid}' is not behind '{pred}' along its route "
                f"(distance to the leader {d:.1f} m)"
            ), []
        dist.append(d)
    for j in range(1, len(ids)):
        vid, pred = ids[j], ids[j - 1]
        spacing = dist[j] - dist[j - 1]
        ahead = vehicle_api.getLeader(vid, spacing + 1.0)
        if ahead and ahead[0] and ahead[0] != pred:
            return f"vehicle '{ahead[0]}' is between '{pred}' and '{vid}'", []
        if abs(spacing - spacing_m) > tolerance_m:
            return (
                f"spacing {spacing:.1f} m of '{vid}' behind '{pred}' is not within "
                f"{tolerance_m:g} m of {spacing_m:g} m"
            ), []
    return None, dist
