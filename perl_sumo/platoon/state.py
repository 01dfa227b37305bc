"""The platoon's measured state, shared by plants and controllers, and the gap collision test."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from perl_sumo.errors import PlantError

DEFAULT_LENGTH_M = 5.0
"""A passenger car's length (SUMO's default vType) [m]."""


@dataclass(frozen=True)
class PlatoonState:
    """The platoon as measured at one time: leader and followers 1..I."""

    time_s: float
    """Simulation time [s]."""
    leader: np.ndarray
    """Leader [p m, v m/s, a m/s^2], shape ``(3,)``."""
    p: np.ndarray
    """Follower positions (front bumper, along the route) [m], shape ``(I,)``."""
    v: np.ndarray
    """Follower speeds [m/s], shape ``(I,)``."""
    a: np.ndarray
    """Follower accelerations, the value applied over the coming step [m/s^2], shape ``(I,)``."""
    ahead: np.ndarray | None = field(default=None, compare=False)
    """Vehicles that are not the platoon predecessor but directly ahead of a follower in its lane
    (cut-ins): shape ``(I, 3)`` rows [p front m, v m/s, a m/s^2] in the platoon's coordinate, NaN
    rows where the predecessor is the platoon vehicle; ``None`` when the plant has no traffic."""

    @property
    def x(self) -> np.ndarray:
        """The stacked state X_k = [p..., v..., a...] of eq. (4), shape ``(3I,)``."""
        return np.concatenate([self.p, self.v, self.a])

    @property
    def spacing(self) -> np.ndarray:
        """Spacing to the predecessor p_{i-1} - p_i (leader for i = 1) [m], shape ``(I,)``."""
        return np.concatenate([[self.leader[0]], self.p[:-1]]) - self.p


class Collision(PlantError):
    """A follower's front reached its predecessor's rear: the run ends with status ``collision``."""

    def __init__(self, follower: int, gap_m: float, time_s: float, state: PlatoonState | None):
        super().__init__(
            f"collision: follower {follower} reached its predecessor's rear "
            f"(gap {gap_m:.2f} m) at t={time_s:.1f} s"
        )
        self.follower = follower
        """The colliding follower (1..I)."""
        self.gap_m = gap_m
        """Its gap to the predecessor's rear (< 0) [m]."""
        self.time_s = time_s
        """When [s]."""
        self.state = state
        """The platoon's state at the collision (for the step log), if the plant has it."""


def gaps(spacing_m: np.ndarray, lengths_m: np.ndarray) -> np.ndarray:
    """Bumper-to-bumper gaps [m], shape ``(I,)``: each follower's front-to-front spacing minus
    its predecessor's length; ``lengths_m`` has shape ``(I + 1,)``, the leader's first."""
    return spacing_m - lengths_m[:-1]


def check_collision(state: PlatoonState, lengths_m: np.ndarray) -> None:
    """Raise :class:`Collision` for the first follower whose gap to its predecessor is below 0.

    Both plants use this one test: a gap of exactly 0 is touching, not yet a collision.
    """
    g = gaps(state.spacing, lengths_m)
    if np.any(g < 0.0):
        i = int(np.argmax(g < 0.0))
        raise Collision(i + 1, float(g[i]), state.time_s, state)
