"""The vehicle's physical limits applied to an acceleration, and the SUMO vType that agrees.

The plant calls :func:`limit_acceleration` on the acceleration its dynamics produce from the
actuated command (after the actuation error): the vehicle cannot give more than ``a_max_mps2``
nor brake harder than ``emergency_decel_mps2``, and with a jerk limit its acceleration changes by
at most ``jerk_max_mps3 dt`` per step. A command that asks for more gets exactly the limit.
In a heterogeneous platoon each follower has limits of its own (a sequence, follower 1 first).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perl_sumo.scenario.loop_settings import VehicleLimits


def limit_acceleration(
    a_next: np.ndarray,
    a_prev: np.ndarray,
    limits: VehicleLimits | Sequence[VehicleLimits],
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``a_next`` [m/s^2] bounded by ``limits`` (one for all, or one per vehicle), and a mask of
    the vehicles where a bound binds.

    The jerk bound (around ``a_prev``) applies first, the capability bounds last, so the result
    is always within [-emergency_decel_mps2, a_max_mps2] of each vehicle.
    """
    a = np.asarray(a_next, dtype=float)
    if not isinstance(limits, VehicleLimits):
        return _limit_each(a, np.asarray(a_prev, dtype=float), limits, dt_s)
    lo: float | np.ndarray = -limits.emergency_decel_mps2
    hi: float | np.ndarray = limits.a_max_mps2
    if limits.jerk_max_mps3 > 0:
        step = limits.jerk_max_mps3 * dt_s
        lo = np.maximum(lo, np.minimum(a_prev - step, hi))
        hi = np.minimum(hi, np.maximum(a_prev + step, -limits.emergency_decel_mps2))
    out = np.clip(a, lo, hi)
    return out, out != a


def _limit_each(
    a: np.ndarray, a_prev: np.ndarray, limits: Sequence[VehicleLimits], dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`limit_acceleration` with each vehicle's own limits."""
    if len(limits) != a.shape[-1]:
        raise ValueError(f"limits: expected {a.shape[-1]} vehicles' limits, got {len(limits)}")
    floor = -np.array([lim.emergency_decel_mps2 for lim in limits])
    hi = np.array([lim.a_max_mps2 for lim in limits])
    jerk = np.array([lim.jerk_max_mps3 for lim in limits])
    step = np.where(jerk > 0, jerk * dt_s, np.inf)
    lo = np.maximum(floor, np.minimum(a_prev - step, hi))
    hi = np.minimum(hi, np.maximum(a_prev + step, floor))
    out = np.clip(a, lo, hi)
    return out, out != a


def one_or_each(
    limits: VehicleLimits | Sequence[VehicleLimits] | None, n_followers: int
) -> VehicleLimits | tuple[VehicleLimits, ...] | None:
    """``limits`` as one for all followers when they are all the same, else a tuple of
    ``n_followers`` (``ValueError`` for another count)."""
    if limits is None or isinstance(limits, VehicleLimits):
        return limits
    if len(limits) != n_followers:
        raise ValueError(f"limits: expected {n_followers} followers', got {len(limits)}")
    return limits[0] if len(set(limits)) == 1 else tuple(limits)


def enabled(limits: VehicleLimits | Sequence[VehicleLimits]) -> bool:
    """Whether the plant applies ``limits`` (one ``enabled`` for the whole platoon)."""
    return (limits if isinstance(limits, VehicleLimits) else limits[0]).enabled


def sumo_vtype_attributes(limits: VehicleLimits, length_m: float) -> dict[str, str]:
    """The vType attributes that give a SUMO vehicle the same limits and length.

    ``accel`` = a_max_mps2, ``decel`` = decel_mps2 (comfortable), ``emergencyDecel`` =
    emergency_decel_mps2 (physical), ``length`` = length_m, as SUMO's XML strings.
    """
    return {
        "accel": repr(float(limits.a_max_mps2)),
        "decel": repr(float(limits.decel_mps2)),
        "emergencyDecel": repr(float(limits.emergency_decel_mps2)),
        "length": repr(float(length_m)),
    }
