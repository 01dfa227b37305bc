"""The ``oracle`` ceiling: NOT a real controller. It knows the injected error polynomial and
inverts it exactly (the noise excluded), which bounds what any residual learner could gain."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from perl_sumo.platoon.state import PlatoonState


class KnownError(Protocol):
    """What the oracle is given of the injected actuation error (the plant's
    :class:`~perl_sumo.sim.actuation.ActuationError`): its exact inverse."""

    def inverse(self, target: np.ndarray, time_s: float = 0.0) -> np.ndarray:
        """The command whose polynomial part at ``time_s`` equals ``target`` [m/s]."""
        ...


class OracleResidual:
    """Sends ``error.inverse(u_mpc)`` so that the polynomial part of the actuator yields u_mpc
    (the error in force at the state's time, each follower's own)."""

    def __init__(self, error: KnownError):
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
