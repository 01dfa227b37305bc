"""The ``oracle`` ceiling: NOT a real controller. It knows the injected error polynomial and
inverts it exactly (the noise excluded), which bounds what any residual learner could gain."""

from __future__ import annotations

import numpy as np

from perl_sumo.sim.actuation import ActuationError
from perl_sumo.sim.plant import PlatoonState


class OracleResidual:
    """Sends ``error.inverse(u_mpc)`` so that the polynomial part of the actuator yields u_mpc
    (the error in force at the state's time, each follower's own)."""

    def __init__(self, error: ActuationError):
        self.error = error

    def command(self, u_mpc: np.ndarray, state: PlatoonState) -> np.ndarray:
        return np.maximum(self.error.inverse(u_mpc, state.time_s), 0.0)

    def observe(
        self,
        state: PlatoonState,
        u_mpc: np.ndarray,
        u_cmd: np.ndarray,
        next_state: PlatoonState,
        executed: np.ndarray | None = None,
        measured: np.ndarray | None = None,
        limited: np.ndarray | None = None,
    ) -> None:
        return None
