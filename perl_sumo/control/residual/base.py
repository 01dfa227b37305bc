"""The residual-learner interface: correct the MPC's command, learn from what was measured.

A learner sees only what a real controller can measure: the platoon state before and after each
step (positions, speeds, accelerations) and its own commands. The actuator's effect is measured
as the *realised command* ``v_k + a_{k+1} / g`` through the MPC's own model (see
:meth:`perl_sumo.platoon.model.VehicleModel.realised_command`); a learner that drives it to the
MPC's command makes the vehicles behave as the MPC predicts, which also absorbs a mis-calibrated
tau.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from perl_sumo.platoon.state import PlatoonState


class Residual(Protocol):
    """One residual learner for the whole platoon (shared across the homogeneous followers)."""

    def command(self, u_mpc: np.ndarray, state: PlatoonState) -> np.ndarray:
        """The command to send, given the MPC's command ``u_mpc`` (I,) at ``state`` [m/s]."""
        ...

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
        """Record one measured transition; learners update every ``update_every_steps``.

        Over a real link (see :mod:`perl_sumo.sim.comms`) the runner also passes ``executed``
        (I,), the command each vehicle acted on [m/s] (an older plan's or its local fallback's
        when commands were late or lost), and ``measured`` (I,), False where ``state`` or
        ``next_state`` is the controller's own prediction (a lost uplink message) rather than
        a measurement. Both None: every vehicle acted on ``u_cmd`` and was measured (the ideal
        loop). ``limited`` (I,), True where the vehicle's acceleration over the step was clipped
        by its physical limits (:mod:`perl_sumo.sim.vehicle_limits`), so that the realised
        command shows the limit more than the actuator; None: nothing was clipped.
        """
        ...


class NoResidual:
    """MPC alone: the command is the MPC's."""

    def command(self, u_mpc: np.ndarray, state: PlatoonState) -> np.ndarray:
        return np.asarray(u_mpc, dtype=float).copy()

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
