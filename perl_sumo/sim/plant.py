"""The plant interface shared by the point-mass plant and the SUMO bridge, and its state."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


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


class Plant(Protocol):
    """Something that moves the platoon: ``reset`` once, then ``step`` every dt."""

    def reset(self) -> PlatoonState:
        """Place the platoon at its initial state and return it."""
        ...

    def step(self, u_actuated: np.ndarray) -> PlatoonState:
        """Apply the followers' actuated speed commands [m/s] for one step; return the new state."""
        ...

    def close(self) -> None:
        """Release resources (a SUMO process, files)."""
        ...
