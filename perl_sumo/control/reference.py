"""References for the MPC: from a scripted leader profile, or from the measured free leader.

Scripted leader: the references are the profile's (known ahead), follower ``i`` shifted back by
``i x spacing``. Free leader (``profile: sumo``): the leader's future is predicted from its
measured state at constant acceleration (stopping at zero speed rather than reversing), and the
followers' references are that prediction shifted back; the reference logged at t_k is the
measured leader state, shifted. Vehicles that cut in are predicted the same way.
"""

from __future__ import annotations

import numpy as np

from perl_sumo.scenario.profiles import Profile
from perl_sumo.sim.plant import PlatoonState


def constant_acceleration(
    p: np.ndarray, v: np.ndarray, a: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, speeds and accelerations at horizons ``t`` (N,) of vehicles (..., ) moving at
    constant acceleration from (p, v, a), halted at zero speed; outputs have shape (N, ...)."""
    p, v, a = (np.asarray(x, dtype=float)[None, ...] for x in (p, v, a))
    t = np.asarray(t, dtype=float).reshape((-1,) + (1,) * (p.ndim - 1))
    pos, vel, acc = p + v * t + 0.5 * a * t * t, v + a * t, a + 0.0 * t
    stops = (a < 0) & (vel < 0)
    if stops.any():
        p_stop = p - v * v / (2.0 * np.where(a < 0, a, -1.0))
        pos = np.where(stops, p_stop, pos)
        vel, acc = np.where(stops, 0.0, vel), np.where(stops, 0.0, acc)
    return pos, vel, acc


class ProfileReference:
    """References of a scripted leader, precomputed for t_0 .. t_{K+N}."""

    def __init__(
        self, profile: Profile, n: int, spacing_m: float, dt_s: float, horizon: int, steps: int
    ):
        t = np.arange(steps + horizon + 1) * dt_s
        p, v, a = profile.followers(t, n, spacing_m)
        self._x = np.hstack([p, v, a])  # (K+N+1, 3I)
        self._lead = np.column_stack(profile.state(t))  # (K+N+1, 3)
        self.N, self.n = horizon, n

    def horizon(self, k: int, state: PlatoonState) -> tuple[np.ndarray, np.ndarray]:
        """X*_{k+1..k+N} (N, 3I) and the leader's positions at t_{k+1..k+N} (N,)."""
        return self._x[k + 1 : k + self.N + 1], self._lead[k + 1 : k + self.N + 1, 0]

    def now(self, k: int, state: PlatoonState) -> tuple[np.ndarray, np.ndarray]:
        """The leader's [p, v, a] and X*_k (3I,) at t_k, for the log."""
        return self._lead[k], self._x[k]


class MeasuredLeaderReference:
    """References of a free leader: its measured state, predicted at constant acceleration."""

    def __init__(self, n: int, spacing_m: float, dt_s: float, horizon: int):
        self._t = dt_s * np.arange(1, horizon + 1)
        self._shift = spacing_m * np.arange(1, n + 1)
        self.n = n

    def _followers(self, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        ones = np.ones(self.n)
        return np.concatenate(
            [p[..., None] - self._shift, v[..., None] * ones, a[..., None] * ones], axis=-1
        )

    def horizon(self, k: int, state: PlatoonState) -> tuple[np.ndarray, np.ndarray]:
        p, v, a = constant_acceleration(*state.leader, self._t)
        return self._followers(p, v, a), p

    def now(self, k: int, state: PlatoonState) -> tuple[np.ndarray, np.ndarray]:
        lead = np.asarray(state.leader, dtype=float)
        return lead, self._followers(*lead)


def predict_ahead(state: PlatoonState, dt_s: float, horizon: int) -> np.ndarray | None:
    """Predicted front positions (N, I) of vehicles cut in ahead of each follower (NaN: none)."""
    if state.ahead is None:
        return None
    ahead = np.asarray(state.ahead, dtype=float)
    return constant_acceleration(
        ahead[:, 0], ahead[:, 1], ahead[:, 2], dt_s * np.arange(1, horizon + 1)
    )[0]
