"""Platoon model of eqs. (1)-(6): per-vehicle state [p, v, a], speed command u, per-vehicle lag.

Kinematics follow eq. (1) (``p+ = p + v dt + a dt^2/2``, ``v+ = v + a dt``; NOTES item 1). The
acceleration row is ``a+ = g (u - v)`` with gain ``g = 1/tau`` (``lag``, a first-order speed
tracking lag, the default) or ``g = dt/tau`` (``paper``, eq. (1) read literally; NOTES item 2).
The same :class:`VehicleModel` is used by the MPC's prediction and by the point-mass plant (and
the SUMO bridge's actuator), each with its own ``tau``; :class:`PlatoonModel` gives each
follower of a heterogeneous platoon its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from perl_sumo.scenario.settings import Dynamics


def lag_step(
    dt_s: float,
    gain: float | np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (1) with the lag's acceleration row: ``p + v dt + a dt^2 / 2``, ``v + a dt`` and
    ``g (u - v)`` (``gain`` one for all or one per vehicle)."""
    return p + v * dt_s + 0.5 * a * dt_s * dt_s, v + a * dt_s, gain * (u - v)


@dataclass(frozen=True)
class VehicleModel:
    """Discrete single-vehicle model x+ = A x + B u with x = [p, v, a]."""

    dt_s: float
    """Step [s]."""
    dynamics: Dynamics
    """tau and the acceleration-row reading."""

    @property
    def tau_s(self) -> float:
        """The actuator's time constant tau [s], for either reading of the acceleration row
        (``1 / gain`` only for ``lag``)."""
        return self.dynamics.tau_s

    @property
    def gain(self) -> float:
        """g in a_{k+1} = g (u_k - v_k) [1/s for ``lag``; dimensionless for ``paper``]."""
        if self.dynamics.accel_model == "lag":
            return 1.0 / self.dynamics.tau_s
        return self.dt_s / self.dynamics.tau_s

    @property
    def A(self) -> np.ndarray:
        """3x3 state matrix."""
        dt, g = self.dt_s, self.gain
        return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, -g, 0.0]])

    @property
    def B(self) -> np.ndarray:
        """3-vector input matrix."""
        return np.array([0.0, 0.0, self.gain])

    def step(
        self, p: np.ndarray, v: np.ndarray, a: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance vectors of vehicles one step under speed commands ``u``."""
        return lag_step(self.dt_s, self.gain, p, v, a, u)

    def realised_command(self, v_prev: np.ndarray, a_next: np.ndarray) -> np.ndarray:
        """The speed command that, through this model, explains the measured a_{k+1} from v_k.

        This is what a controller can measure of the actuator: ``v_k + a_{k+1} / g``.
        """
        return v_prev + a_next / self.gain


@dataclass(frozen=True)
class PlatoonModel:
    """Each follower its own :class:`VehicleModel` (one step for all): the same interface, with
    a gain per vehicle."""

    models: tuple[VehicleModel, ...]
    """Follower 1 first."""

    def __post_init__(self) -> None:
        if len({m.dt_s for m in self.models}) != 1:
            raise ValueError("the vehicles' models must share one step dt_s")

    @property
    def dt_s(self) -> float:
        """Step [s]."""
        return self.models[0].dt_s

    @property
    def tau_s(self) -> np.ndarray:
        """Each follower's time constant tau [s], shape ``(I,)``."""
        return np.array([m.tau_s for m in self.models])

    @property
    def gain(self) -> np.ndarray:
        """Each follower's g, shape ``(I,)``."""
        return np.array([m.gain for m in self.models])

    def step(
        self, p: np.ndarray, v: np.ndarray, a: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the followers one step under speed commands ``u``, each by its own model."""
        return lag_step(self.dt_s, self.gain, p, v, a, u)

    def realised_command(self, v_prev: np.ndarray, a_next: np.ndarray) -> np.ndarray:
        """``v_k + a_{k+1} / g`` per follower (:meth:`VehicleModel.realised_command`)."""
        return v_prev + a_next / self.gain


def platoon_model(
    dt_s: float, dynamics: Dynamics | Sequence[Dynamics]
) -> VehicleModel | PlatoonModel:
    """One :class:`VehicleModel` when every follower has the same ``dynamics`` (the homogeneous
    platoon, exactly as before), else a :class:`PlatoonModel`."""
    if isinstance(dynamics, Dynamics):
        return VehicleModel(dt_s, dynamics)
    if len(set(dynamics)) == 1:
        return VehicleModel(dt_s, dynamics[0])
    return PlatoonModel(tuple(VehicleModel(dt_s, d) for d in dynamics))
