"""Point-mass plant: the followers obey eq. (1) with the plant's own tau; the leader its profile.

Each follower may be a vehicle of its own (``dynamics`` and ``limits`` given per follower,
``lengths_m`` per vehicle): a truck in a platoon of cars.

With ``limits`` enabled the acceleration the lag model produces from the actuated command is
bounded by the vehicle's capability (:func:`~perl_sumo.sim.vehicle_limits.limit_acceleration`);
:attr:`PointMassPlant.a_demanded` and :attr:`PointMassPlant.limited` tell what was asked and
where a bound bound. Point masses can pass through one another, so a follower whose front
reaches its predecessor's rear (gap below 0, :func:`~perl_sumo.platoon.state.check_collision`) ends
the run with a :class:`~perl_sumo.platoon.state.Collision` (its report's ``collisions`` is then
1); a non-finite state with a :class:`PlantError`. It has no traffic, lanes, car-following
models or clock of its own (:class:`~perl_sumo.platoon.plant.PlantCapabilities`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perl_sumo.errors import ConfigError, PlantError
from perl_sumo.platoon.plant import PlantCapabilities, PlantReport
from perl_sumo.platoon.state import DEFAULT_LENGTH_M, Collision, PlatoonState, check_collision
from perl_sumo.scenario.loop_settings import VehicleLimits
from perl_sumo.scenario.profiles import Profile, make_profile
from perl_sumo.scenario.schema import Scenario
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.sim.followers import FollowerActuators


class PointMassPlant:
    """Followers start on their references (spacing ``spacing_m`` behind one another); the
    :class:`~perl_sumo.platoon.plant.Plant` interface with its honest defaults."""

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
        self.actuators = FollowerActuators(dt_s, dynamics, limits, n_followers)
        """The followers' lagged actuators and limits."""
        self.model = self.actuators.model
        """The followers' true model (a gain per follower when they differ)."""
        self.limits = self.actuators.limits
        """The vehicles' limits (one for all, or a tuple per follower), ``None`` when off."""
        self.lengths_m = (
            np.full(n_followers + 1, DEFAULT_LENGTH_M)
            if lengths_m is None
            else np.asarray(lengths_m, dtype=float)
        )
        """Vehicle lengths, leader first, shape ``(I + 1,)`` [m]."""
        if self.lengths_m.shape != (n_followers + 1,) or np.any(self.lengths_m <= 0):
            raise ValueError(f"lengths_m must be {n_followers + 1} positive lengths")
        self.ids = ["leader", *(f"f{i}" for i in range(1, n_followers + 1))]
        """The vehicles' names in the step log, leader first: ``leader``, ``f1`` .. ``fI``."""
        self.t0_sumo_s = 0.0
        """The plant's clock is the loop's: ``t_0`` is at 0 s."""
        self.road_offset_m = 0.0
        """``p`` is the position along the road (no offset)."""
        self.lanes: list[str] = []
        """No lanes."""
        self.timing: dict[str, float] = {}
        """No part timings of its own."""
        self.capabilities = PlantCapabilities(vehicle_limits=self.limits is not None)
        """Vehicle limits where enabled; no traffic, car-following models or native drive."""
        self.collisions = 0
        """Contacts of two vehicles: 0, or 1 once a step ended the run with a collision."""
        self._k = 0
        self._state: PlatoonState | None = None

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> PointMassPlant:
        """The point-mass plant of ``scenario``: its leader profile (with the MPC's horizon
        beyond the end), followers, spacing, true dynamics, limits and lengths.

        Raises
        ------
        ConfigError
            The scenario's leader is free (profile ``sumo``): only the SUMO plant drives it.
        """
        where = f"scenarios.{scenario.name}.leader"
        if scenario.leader.profile == "sumo":
            raise ConfigError(f"{where}: profile 'sumo' (a free leader) needs the SUMO plant")
        profile = make_profile(
            scenario.leader, scenario.duration_s + scenario.dt_s * scenario.mpc.horizon, where
        )
        return cls(
            profile,
            scenario.followers,
            scenario.spacing_m,
            scenario.dt_s,
            scenario.follower_dynamics(),
            scenario.follower_limits(),
            np.array(scenario.lengths_m()),
        )

    @property
    def a_demanded(self) -> np.ndarray:
        """The acceleration the last step's command asked for, before the limits [m/s^2]."""
        return self.actuators.a_demanded

    @property
    def limited(self) -> np.ndarray:
        """Where a limit bound on the last step."""
        return self.actuators.limited

    def _leader(self, t: float) -> np.ndarray:
        p, v, a = self.profile.state(np.array([t]))
        return np.array([p[0], v[0], a[0]])

    def reset(self) -> PlatoonState:
        """Place the platoon on its references at ``t_0 = 0`` and return that state."""
        self._k = 0
        self.collisions = 0
        p, v, a = self.profile.followers(np.array([0.0]), self.n, self.spacing_m)
        self._state = PlatoonState(0.0, self._leader(0.0), p[0], v[0], a[0])
        return self._state

    def step(self, u_actuated: np.ndarray) -> PlatoonState:
        """Advance the followers by eq. (1) under ``u_actuated`` [m/s] (shape ``(I,)``), within
        their limits where enabled; the leader along its profile.

        Raises
        ------
        Collision
            A follower's front reached its predecessor's rear.
        PlantError
            The state is not finite.
        """
        s = self._state
        if s is None:
            raise RuntimeError("PointMassPlant.step called before reset")
        p, v, a = self.actuators.step(s.p, s.v, s.a, u_actuated)
        self._k += 1
        t = self._k * self.model.dt_s
        state = PlatoonState(t, self._leader(t), p, v, a)
        if not np.all(np.isfinite(state.x)):
            raise PlantError(f"the platoon's state diverged (non-finite) at t={t:.1f} s")
        try:
            check_collision(state, self.lengths_m)
        except Collision:
            self.collisions += 1
            raise
        self._state = state
        return state

    def follow_speeds(self, state: PlatoonState) -> np.ndarray | None:
        """Not available: a point mass has no car-following model (``capabilities``)."""
        raise RuntimeError("the point-mass plant has no car-following models")

    def report(self) -> PlantReport:
        """``collisions`` (0 or 1) and ``cutins`` (0: no traffic); no placement, no metrics."""
        return PlantReport(counts={"collisions": self.collisions, "cutins": 0})

    def close(self) -> None:
        """Nothing to release; the plant can be reset again."""
        self._state = None
