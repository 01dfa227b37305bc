"""The residual-learner interface: correct the MPC's command, learn from what was measured.

A learner sees only what a real controller can measure: the platoon state before and after each
step (positions, speeds, accelerations) and its own commands. The actuator's effect is measured
as the *realised command* ``v_k + a_{k+1} / g`` through the MPC's own model (see
:meth:`perl_sumo.control.model.VehicleModel.realised_command`); a learner that drives it to the
MPC's command makes the vehicles behave as the MPC predicts, which also absorbs a mis-calibrated
tau.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from perl_sumo.sim.plant import PlatoonState


class Residual(Protocol):
    """One residual learner for the whole platoon (shared across the homogeneous followers)."""

    def command(self, u_mpc: np.ndarray, state: PlatoonState) -> np.ndarray:
        """The command to send, given the MPC's command ``u_mpc`` (I,) at ``state`` [m/s]."""
        ...

    def observe(
        self, state: PlatoonState, u_mpc: np.ndarray, u_cmd: np.ndarray, next_state: PlatoonState
    ) -> None:
        """Record one measured transition; learners update every ``update_every_steps``."""
        ...


class NoResidual:
    """MPC alone: the command is the MPC's."""

    def command(self, u_mpc: np.ndarray, state: PlatoonState) -> np.ndarray:
        return np.asarray(u_mpc, dtype=float).copy()

    def observe(
        self, state: PlatoonState, u_mpc: np.ndarray, u_cmd: np.ndarray, next_state: PlatoonState
    ) -> None:
        return None
