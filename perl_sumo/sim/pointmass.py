"""Point-mass plant: the followers obey eq. (1) with the plant's own tau; the leader its profile.

Point masses can pass through one another, so a follower whose front reaches its predecessor's
(spacing <= 0) ends the run with a :class:`PlantError` ("collision"), as does a non-finite state.
"""

from __future__ import annotations

import numpy as np

from perl_sumo.control.model import VehicleModel
from perl_sumo.errors import PlantError
from perl_sumo.scenario.profiles import Profile
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.sim.plant import PlatoonState


class PointMassPlant:
    """Followers start on their references (spacing ``spacing_m`` behind one another)."""

    def __init__(
        self, profile: Profile, n_followers: int, spacing_m: float, dt_s: float, dynamics: Dynamics
    ):
        self.profile = profile
        self.n = n_followers
        self.spacing_m = spacing_m
        self.model = VehicleModel(dt_s, dynamics)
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
        self._k += 1
        t = self._k * self.model.dt_s
        state = PlatoonState(t, self._leader(t), p, v, a)
        if not np.all(np.isfinite(state.x)):
            raise PlantError(f"the platoon's state diverged (non-finite) at t={t:.1f} s")
        spacing = state.spacing
        if np.any(spacing <= 0.0):
            i = int(np.argmin(spacing))
            raise PlantError(
                f"collision: follower {i + 1} reached its predecessor "
                f"(spacing {spacing[i]:.2f} m) at t={t:.1f} s"
            )
        self._state = state
        return state

    def close(self) -> None:
        self._state = None
