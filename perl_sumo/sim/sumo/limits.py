"""The platoon's vehicle limits and length in SUMO: the vType attributes that agree with them.

With ``vehicle_limits`` enabled the plant bounds each follower's acceleration with
:func:`~perl_sumo.sim.vehicle_limits.limit_acceleration` (as the point-mass plant does), and
each platoon follower's ``accel``, ``decel`` and ``emergencyDecel`` in SUMO are set to
:func:`~perl_sumo.sim.vehicle_limits.sumo_vtype_attributes` (per vehicle, with
``vehicle.setAccel`` etc., so a taken-over vehicle's own vType is left as it is for others).
Every platoon vehicle's length is the scenario's ``vehicle_length_m``: the gap-based collision
test (:func:`~perl_sumo.sim.plant.check_collision`) and SUMO's own collision detection then see
the same vehicles.
"""

from __future__ import annotations

from collections.abc import Sequence

from perl_sumo.scenario.loop_settings import VehicleLimits
from perl_sumo.sim.vehicle_limits import sumo_vtype_attributes


def apply_vehicle_attributes(
    vehicle_api, ids: Sequence[str], limits: VehicleLimits | None, length_m: float
) -> None:
    """Give the platoon vehicles ``ids`` (leader first) the length ``length_m`` and, with
    ``limits``, the followers the vType limits that agree with them."""
    attrs = sumo_vtype_attributes(limits or VehicleLimits(), length_m)
    for j, vid in enumerate(ids):
        if abs(vehicle_api.getLength(vid) - length_m) > 1e-9:
            vehicle_api.setLength(vid, float(attrs["length"]))
        if j and limits is not None:
            vehicle_api.setAccel(vid, float(attrs["accel"]))
            vehicle_api.setDecel(vid, float(attrs["decel"]))
            vehicle_api.setEmergencyDecel(vid, float(attrs["emergencyDecel"]))
