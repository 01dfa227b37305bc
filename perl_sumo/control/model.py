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


@dataclass(frozen=True)
class VehicleModel:
    """Discrete single-vehicle model x+ = A x + B u with x = [p, v, a]."""

    dt_s: float
    """Step [s]."""
    dynamics: Dynamics
    """tau and the acceleration-row reading."""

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
        dt = self.dt_s
        return p + v * dt + 0.5 * a * dt * dt, v + a * dt, self.gain * (u - v)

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
    def gain(self) -> np.ndarray:
        """Each follower's g, shape ``(I,)``."""
        return np.array([m.gain for m in self.models])

    def step(
        self, p: np.ndarray, v: np.ndarray, a: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the followers one step under speed commands ``u``, each by its own model."""
        dt = self.dt_s
        return p + v * dt + 0.5 * a * dt * dt, v + a * dt, self.gain * (u - v)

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


def platoon_matrices(model: VehicleModel, n_followers: int) -> tuple[np.ndarray, np.ndarray]:
    """A_I = A (x) E_I and B_I = B (x) E_I of eq. (6), state ordered [p..., v..., a...] (eq. 4).

    Returns ``(A_I, B_I)`` with shapes ``(3I, 3I)`` and ``(3I, I)``.
    """
    eye = np.eye(n_followers)
    return np.kron(model.A, eye), np.kron(model.B[:, None], eye)


def condensed_prediction(
    model: VehicleModel, n_followers: int, horizon: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi, lambda, Gamma of eqs. (12)-(14) for the stacked prediction X_{k+1..k+N}.

    ``X = Phi X_k + lam U_{k-1} + Gamma dU`` with dU = [dU_{k|k}, ..., dU_{k+N-1|k}].
    Shapes: Phi ``(3IN, 3I)``, lam ``(3IN, I)``, Gamma ``(3IN, IN)``.
    """
    A_I, B_I = platoon_matrices(model, n_followers)
    nx, nu = A_I.shape[0], B_I.shape[1]
    powers = [np.eye(nx)]
    for _ in range(horizon):
        powers.append(A_I @ powers[-1])
    # S[n] = sum_{j<n} A^j B: the effect on X_{k+n} of a unit step in U held from k on.
    S = [np.zeros((nx, nu))]
    for n in range(1, horizon + 1):
        S.append(S[-1] + powers[n - 1] @ B_I)
    Phi = np.vstack(powers[1:])
    lam = np.vstack(S[1:])
    Gamma = np.zeros((nx * horizon, nu * horizon))
    for n in range(1, horizon + 1):
        for m in range(n):
            Gamma[(n - 1) * nx : n * nx, m * nu : (m + 1) * nu] = S[n - m]
    return Phi, lam, Gamma
