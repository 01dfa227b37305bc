"""A vehicle's local controller when central commands stop: a constant-time-gap ACC law.

``a = k_gap (gap - standstill_gap_m - time_gap_s v) + k_speed (v_pred - v)`` on the vehicle's
own radar measurement of the bumper-to-bumper gap and the predecessor's speed, bounded by
[-decel_mps2, a_max_mps2] (comfortable braking), turned into a speed command through the
controller's lag model ``u = v + a / g``.
"""

from __future__ import annotations

import numpy as np

from perl_sumo.scenario.loop_settings import FallbackConfig, VehicleLimits


def acc_command(
    gap_m: np.ndarray,
    v_pred_mps: np.ndarray,
    v_mps: np.ndarray,
    cfg: FallbackConfig,
    limits: VehicleLimits,
    gain: float | np.ndarray,
) -> np.ndarray:
    """The ACC law's speed command [m/s] for each vehicle (``gain`` is g of a+ = g (u - v))."""
    a = cfg.k_gap * (gap_m - cfg.standstill_gap_m - cfg.time_gap_s * v_mps) + cfg.k_speed * (
        v_pred_mps - v_mps
    )
    a = np.clip(a, -limits.decel_mps2, limits.a_max_mps2)
    return np.maximum(v_mps + a / gain, 0.0)
