"""Point-mass plant: the followers obey eq. (1) with the plant's own tau; the leader its profile.

Each follower may be a vehicle of its own (``dynamics`` and ``limits`` given per follower,
``lengths_m`` per vehicle): a truck in a platoon of cars.

With ``limits`` enabled the acceleration the lag model produces from the actuated command is
bounded by the vehicle's capability (:func:`~perl_sumo.sim.vehicle_limits.limit_acceleration`);
:attr:`PointMassPlant.a_demanded` and :attr:`PointMassPlant.limited` tell what was asked and
where a bound bound. Point masses can pass through one another, so a follower whose front
reaches its predecessor's rear (gap below 0, :func:`~perl_sumo.platoon.state.check_collision`) ends
the run with a :class:`~perl_sumo.platoon.state.Collision`; a non-finite state with a
:class:`PlantError`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perl_sumo.errors import PlantError
from perl_sumo.platoon.model import platoon_model
from perl_sumo.platoon.state import DEFAULT_LENGTH_M, PlatoonState, check_collision
from perl_sumo.scenario.loop_settings import VehicleLimits
from perl_sumo.scenario.profiles import Profile
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.sim.vehicle_limits import limit_acceleration


class PointMassPlant:
    """Followers start on their references (spacing ``spacing_m`` behind one another)."""

    def __init__(
        self,
        profile: Profile,
        n_followers: int,
        spacing_m: float,
        dt_s: float,
        dynamics: Dynamics | Sequence[Dynamics],
        limits: VehicleLimits | Sequence[VehicleLimits] | None = None,
        lengths_m: np.ndarray | Sequence[float] | None = None,
    ):
        self.profile = profile
        self.n = n_followers
        self.spacing_m = spacing_m
        if not isinstance(dynamics, Dynamics) and len(dynamics) != n_followers:
            raise ValueError(f"dynamics: expected {n_followers} followers', got {len(dynamics)}")
        self.model = platoon_model(dt_s, dynamics)
        """The followers' true model (a gain per follower when they differ)."""
        if limits is not None and not isinstance(limits, VehicleLimits):
            if len(limits) != n_followers:
                raise ValueError(f"limits: expected {n_followers} followers', got {len(limits)}")
            limits = limits[0] if len(set(limits)) == 1 else tuple(limits)
        on = limits is not None and (
            limits.enabled if isinstance(limits, VehicleLimits) else limits[0].enabled
        )
        self.limits = limits if on else None
        """The vehicles' limits (one for all, or a tuple per follower), ``None`` when off."""
        self.lengths_m = (
            np.full(n_followers + 1, DEFAULT_LENGTH_M)
            if lengths_m is None
            else np.asarray(lengths_m, dtype=float)
        )
        """Vehicle lengths, leader first, shape ``(I + 1,)`` [m]."""
        if self.lengths_m.shape != (n_followers + 1,) or np.any(self.lengths_m <= 0):
            raise ValueError(f"lengths_m must be {n_followers + 1} positive lengths")
        self.a_demanded = np.zeros(n_followers)
        """The acceleration the last step's command asked for, before the limits [m/s^2]."""
        self.limited = np.zeros(n_followers, dtype=bool)
        """Where a limit bound on the last step."""
        self._k = 0
        self._state: PlatoonState | None = None

    def _leader(self, t: float) -> np.ndarray:
        p, v, a = self.profile.state(np.array([t]))
        return np.array([p[0], v[0], a[0]])

    def reset(self) -> PlatoonState:
        self._k = 0
        p, v, a = self.profile.followers(np.array([0.0]), self.n, self.spacing_m)
        self._state = PlatoonState(0.0, self._leader(0.0), p[0], v[0], a[0])
        return self._state

    def step(self, u_actuated: np.ndarray) -> PlatoonState:
        s = self._state
        if s is None:
            raise RuntimeError("PointMassPlant.step called before reset")
        p, v, a = self.model.step(s.p, s.v, s.a, np.asarray(u_actuated, dtype=float))
        if self.limits is not None:
            self.a_demanded = a
            a, self.limited = limit_acceleration(a, s.a, self.limits, self.model.dt_s)
        self._k += 1
        t = self._k * self.model.dt_s
        state = PlatoonState(t, self._leader(t), p, v, a)
        if not np.all(np.isfinite(state.x)):
            raise PlantError(f"the platoon's state diverged (non-finite) at t={t:.1f} s")
        check_collision(state, self.lengths_m)
        self._state = state
        return state

    def close(self) -> None:
        self._state = None
