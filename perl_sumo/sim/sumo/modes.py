"""TraCI speed and lane-change modes of the platoon's vehicles in SUMO.

* Speed mode :data:`SPEED_MODE` = 96 for the followers and a scripted leader: every "regard" bit
  off (safe speed, max acceleration, max deceleration, right of way, red lights) and both
  "disregard" bits on (right of way inside junctions, speed limit), so SUMO applies the commanded
  speed as it is: it is not capped by the lane's speed limit, the vType's ``maxSpeed``, ``accel``,
  ``decel`` or ``emergencyDecel``, nor by the traffic ahead (a scripted leader runs into a slower
  vehicle ahead of it: use a free leader in traffic). A free leader and native followers keep
  SUMO's speed mode.
* Lane-change mode :data:`LANE_CHANGE_MODE` = 0 for every platoon vehicle, the free leader too:
  no lane changes of SUMO's own, so the platoon keeps one lane (the route's best continuation of
  the departure lane) and the followers can follow. Before a take-over the members have
  :data:`FORMATION_LANE_CHANGE_MODE`.
"""

from __future__ import annotations

from typing import Any

SPEED_MODE = 96
"""TraCI speed mode of the commanded vehicles: bits 0-4 off, bit 5 and bit 6 on (module doc)."""
LANE_CHANGE_MODE = 0
"""TraCI lane-change mode of the platoon vehicles: no lane changes."""
FORMATION_LANE_CHANGE_MODE = 1
"""TraCI lane-change mode of a platoon vehicle from its departure to the take-over: strategic
changes only (those its route needs, e.g. leaving an on-ramp), no cooperative, speed-gain or
keep-right changes; at the take-over it becomes :data:`LANE_CHANGE_MODE` (none)."""


def set_platoon_modes(
    api: Any, j: int, vid: str, free_leader: bool, native_followers: bool
) -> None:
    """Give platoon vehicle ``vid`` (``j``: 0 the leader, else a follower) its modes: speed mode
    :data:`SPEED_MODE` if commanded (a scripted leader; a follower unless SUMO drives it) and
    lane-change mode :data:`LANE_CHANGE_MODE`."""
    if (j or not free_leader) and not (j and native_followers):
        api.vehicle.setSpeedMode(vid, SPEED_MODE)
    api.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE)
