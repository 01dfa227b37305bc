"""The followers' actuators as both plants move them: the lag of eq. (1) under the actuated
command, then the vehicles' physical limits where enabled
(:func:`~perl_sumo.sim.vehicle_limits.limit_acceleration`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perl_sumo.platoon.model import platoon_model
from perl_sumo.scenario.loop_settings import VehicleLimits
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.sim.vehicle_limits import enabled, limit_acceleration, one_or_each


class FollowerActuators:
    """The I followers' lagged actuators and limits.

    Parameters
    ----------
    dt_s
        Step [s].
    dynamics
        The followers' true actuator lag (one for all, or one per follower).
    limits
        The followers' physical limits (one for all or one each); ``None``: off.
    n_followers
        Number of followers I.
    """

    def __init__(
        self,
        dt_s: float,
        dynamics: Dynamics | Sequence[Dynamics],
        limits: VehicleLimits | Sequence[VehicleLimits] | None,
        n_followers: int,
    ):
        self.model = platoon_model(dt_s, dynamics)
        """The followers' true model (a gain per follower when they differ)."""
        self.given = one_or_each(limits, n_followers)
        """The limits as given (one for all, or a tuple per follower), enabled or not."""
        on = self.given is not None and enabled(self.given)
        self.limits = self.given if on else None
        """The limits the actuators apply (one for all, or a tuple per follower), ``None``
        when off."""
        self.a_demanded = np.zeros(n_followers)
        """The acceleration the last step's command asked for, before the limits [m/s^2]."""
        self.limited = np.zeros(n_followers, dtype=bool)
        """Where a limit bound on the last step."""

    def step(
        self, p: np.ndarray, v: np.ndarray, a: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The followers' ``p`` [m], ``v`` [m/s] and ``a`` [m/s^2] one step after ``p, v, a``
        under the actuated speed commands ``u`` [m/s] (shape ``(I,)`` each), the new ``a``
        within the limits."""
        p_next, v_next, a_next = self.model.step(p, v, a, np.asarray(u, dtype=float))
        if self.limits is not None:
            self.a_demanded = a_next
            a_next, self.limited = limit_acceleration(a_next, a, self.limits, self.model.dt_s)
        return p_next, v_next, a_next
