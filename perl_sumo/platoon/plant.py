"""The plant interface: what moves the platoon (the point-mass plant, the SUMO plant)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from perl_sumo.platoon.state import PlatoonState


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
