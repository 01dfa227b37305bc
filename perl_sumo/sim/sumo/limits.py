"""The platoon's vehicle limits and lengths in SUMO: the vType attributes that agree with them.

With ``vehicle_limits`` enabled the plant bounds each follower's acceleration with
:func:`~perl_sumo.sim.vehicle_limits.limit_acceleration` (as the point-mass plant does), and
each platoon follower's ``accel``, ``decel`` and ``emergencyDecel`` in SUMO are set to
:func:`~perl_sumo.sim.vehicle_limits.sumo_vtype_attributes` (per vehicle, with
``vehicle.setAccel`` etc., so a taken-over vehicle's own vType is left as it is for others).
Every platoon vehicle's length is its own (``lengths_m``, leader first; the scenario's
``vehicle_length_m`` unless ``vehicles:`` says otherwise): the gap-based collision test
(:func:`~perl_sumo.platoon.state.check_collision`) and SUMO's own collision detection then see the
same vehicles.

A heterogeneous platoon (``own_vtypes``, the scenario's ``vehicles:``): follower ``i`` gets a
vType of its own, ``<its vType>@<its id>``, a copy (``vehicletype.copy``) of the vType it
drives with (the platoon's ``vtype``, or a baseline's ``perl_<model>``) with
``sumo_vtype_attributes(limits[i], lengths_m[i + 1])`` (``length``, ``accel``, ``decel``,
``emergencyDecel``), whether or not the limits are enabled, so SUMO knows a truck as a truck.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from perl_sumo.scenario.loop_settings import VehicleLimits
from perl_sumo.sim.vehicle_limits import sumo_vtype_attributes

OWN_VTYPE_SEPARATOR = "@"
"""A follower's own vType id is ``<vType>@<vehicle id>``."""
LENGTH_TOLERANCE_M = 1e-9
"""A vehicle whose SUMO length is within this of its own keeps it (no ``setLength``) [m]."""


def apply_vehicle_attributes(
    api: Any,
    ids: Sequence[str],
    limits: VehicleLimits | Sequence[VehicleLimits] | None,
    lengths_m: Sequence[float] | np.ndarray,
    own_vtypes: bool = False,
) -> None:
    """Give the platoon vehicles ``ids`` (leader first) their lengths ``lengths_m`` and, with
    ``limits`` (one for all followers or one each), the followers the vType limits that agree
    with them; with ``own_vtypes`` each follower its own vType (module doc)."""
    vehicle = api.vehicle
    if limits is None or isinstance(limits, VehicleLimits):
        each = [limits] * (len(ids) - 1)
    else:
        each = list(limits)
    for j, vid in enumerate(ids):
        length_m = float(lengths_m[j])
        lim = each[j - 1] if j else None
        attrs = sumo_vtype_attributes(lim or VehicleLimits(), length_m)
        if j and own_vtypes:
            base = vehicle.getTypeID(vid)
            own = f"{base}{OWN_VTYPE_SEPARATOR}{vid}"
            api.vehicletype.copy(base, own)
            api.vehicletype.setLength(own, float(attrs["length"]))
            api.vehicletype.setAccel(own, float(attrs["accel"]))
            api.vehicletype.setDecel(own, float(attrs["decel"]))
            api.vehicletype.setEmergencyDecel(own, float(attrs["emergencyDecel"]))
            vehicle.setType(vid, own)
            continue
        if abs(vehicle.getLength(vid) - length_m) > LENGTH_TOLERANCE_M:
            vehicle.setLength(vid, float(attrs["length"]))
        if j and lim is not None:
            vehicle.setAccel(vid, float(attrs["accel"]))
            vehicle.setDecel(vid, float(attrs["decel"]))
            vehicle.setEmergencyDecel(vid, float(attrs["emergencyDecel"]))
