"""References for the MPC: from a scripted leader profile, or from the measured free leader.

Scripted leader: the references are the profile's (known ahead), follower ``i`` shifted back by
its offset under the spacing policy. Free leader (``profile: sumo``): the leader's future is
predicted from its measured state at constant acceleration (stopping at zero speed rather than
reversing), and the followers' references are that prediction shifted back; the reference
logged at t_k is the measured leader state, shifted. Vehicles that cut in are predicted the same
way.

Spacing policies (:meth:`perl_sumo.scenario.spacing.SpacingRule.offsets_m`). ``constant`` (the
paper's): the shift is ``i x spacing_m``. ``time_gap``: the desired spacing to the predecessor
is ``s0 + L + h v`` with ``L`` the predecessor's length and ``v`` the *predecessor's reference
speed*, not its measured speed. Every follower's reference speed and acceleration are the
leader's (reference or prediction), as under the constant policy, so follower ``i``'s reference
position at time t is ``p0(t) - sum_{j <= i} (s0 + L_{j-1}) - i h v0(t)``.
The consequences: the references stay exogenous (functions of the leader alone, never of the
followers' states), so the QP keeps its structure (same Hessian and rows, only the reference
vector changes) and a scripted leader's references are still precomputed once; at a constant
leader speed they are exactly the time-gap policy; while the leader changes speed every gap
stretches or shrinks at once (the platoon's policy is not propagated vehicle by vehicle) and
the position reference moves at ``v0 - i h a0`` while the speed reference is ``v0``: the MPC
weighs the two (``q``), and the policy metrics on the measured speeds
(:mod:`perl_sumo.analysis.spacing`) show what that costs (the paper's scenario 2 with h = 0.8 s:
``i h a0`` reaches 6.4 m/s for the fourth follower, and the MPC's spacing touches ``d_min_m``).
The MPC's spacing bounds ``d_min_m``/``d_max_m`` are left as configured (a time-gap scenario
sets them to hold ``s0 + L`` at standstill and the spacing at its top speed: the scenario checks
the latter at the leader's ``speed_mps``).
"""

from __future__ import annotations

import numpy as np

from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.profiles import Profile, make_profile
from perl_sumo.scenario.schema import Scenario
from perl_sumo.scenario.spacing import SpacingRule


def constant_acceleration(
    p: np.ndarray | float, v: np.ndarray | float, a: np.ndarray | float, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, speeds and accelerations at horizons ``t`` (N,) of vehicles (..., ) moving at
    constant acceleration from (p, v, a), halted at zero speed; outputs have shape (N, ...)."""
    p, v, a = (np.asarray(x, dtype=float) for x in (p, v, a))
    t = np.asarray(t, dtype=float).reshape((-1,) + (1,) * p.ndim)
    pos, vel, acc = p + v * t + 0.5 * a * t * t, v + a * t, a + 0.0 * t
    braking = a < 0
    if braking.any():  # (a vehicle that does not brake never stops)
        stops = braking & (vel < 0)
        if stops.any():
            p_stop = p - v * v / (2.0 * np.where(braking, a, -1.0))
            pos = np.where(stops, p_stop, pos)
            vel, acc = np.where(stops, 0.0, vel), np.where(stops, 0.0, acc)
    return pos, vel, acc


def followers_behind(
    policy: SpacingRule, n: int, p: np.ndarray, v: np.ndarray, a: np.ndarray
) -> np.ndarray:
    """[p (..., I), v, a] of followers 1..I behind a leader at (p, v, a) (shape (...)) under
    ``policy``: follower i at ``p - policy.offsets_m(I, v)[i]``, at the leader's speed and
    acceleration; shape (..., 3I)."""
    p, v, a = (np.asarray(x, dtype=float) for x in (p, v, a))
    out = np.empty((*p.shape, 3 * n))
    np.subtract(p[..., None], policy.offsets_m(n, v), out=out[..., :n])
    out[..., n : 2 * n] = v[..., None]
    out[..., 2 * n :] = a[..., None]
    return out


class ProfileReference:
    """References of a scripted leader, precomputed for t_0 .. t_{K+N}."""

    def __init__(
        self,
        profile: Profile,
        n: int,
        policy: SpacingRule,
        dt_s: float,
        horizon: int,
        steps: int,
    ):
        t = np.arange(steps + horizon + 1) * dt_s
        self._lead = np.column_stack(profile.state(t))  # (K+N+1, 3)
        self._x = followers_behind(policy, n, *self._lead.T)  # (K+N+1, 3I)
        self.N, self.n = horizon, n

    def horizon(self, k: int, state: PlatoonState) -> tuple[np.ndarray, np.ndarray]:
        """X*_{k+1..k+N} (N, 3I) and the leader's positions at t_{k+1..k+N} (N,)."""
        return self._x[k + 1 : k + self.N + 1], self._lead[k + 1 : k + self.N + 1, 0]

    def now(self, k: int, state: PlatoonState) -> tuple[np.ndarray, np.ndarray]:
        """The leader's [p, v, a] and X*_k (3I,) at t_k, for the log."""
        return self._lead[k], self._x[k]

    def logged(self, leader: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`now` at t_0 .. t_{m-1} for the m logged leader states ``leader`` (m, 3):
        (m, 3) and (m, 3I)."""
        m = leader.shape[0]
        return self._lead[:m], self._x[:m]


class MeasuredLeaderReference:
    """References of a free leader: its measured state, predicted at constant acceleration."""

    def __init__(self, n: int, policy: SpacingRule, dt_s: float, horizon: int):
        self._t = dt_s * np.arange(1, horizon + 1)
        self._policy = policy
        self.n = n

    def horizon(self, k: int, state: PlatoonState) -> tuple[np.ndarray, np.ndarray]:
        """X*_{k+1..k+N} (N, 3I) from the leader's state predicted at constant acceleration,
        and its predicted positions (N,)."""
        p0, v0, a0 = state.leader.tolist()
        p, v, a = constant_acceleration(p0, v0, a0, self._t)
        return followers_behind(self._policy, self.n, p, v, a), p

    def now(self, k: int, state: PlatoonState) -> tuple[np.ndarray, np.ndarray]:
        lead = np.asarray(state.leader, dtype=float)
        return lead, followers_behind(self._policy, self.n, *lead)

    def logged(self, leader: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`now` for the m logged leader states ``leader`` (m, 3) at once: (m, 3) and
        (m, 3I)."""
        return leader, followers_behind(self._policy, self.n, *leader.T)


def make_reference(
    scenario: Scenario, profile: Profile | None = None
) -> ProfileReference | MeasuredLeaderReference:
    """The references of ``scenario`` under its spacing policy: a free leader's
    (``profile: sumo``) or those of ``profile`` (built from ``scenario.leader`` when ``None``)."""
    n, dt, N = scenario.followers, scenario.dt_s, scenario.mpc.horizon
    rule = scenario.spacing_rule
    if scenario.leader.profile == "sumo":
        return MeasuredLeaderReference(n, rule, dt, N)
    if profile is None:
        where = f"scenarios.{scenario.name}.leader"
        profile = make_profile(scenario.leader, scenario.duration_s + dt * N, where)
    return ProfileReference(profile, n, rule, dt, N, scenario.steps)


def predict_ahead(state: PlatoonState, dt_s: float, horizon: int) -> np.ndarray | None:
    """Predicted front positions (N, I) of vehicles cut in ahead of each follower (NaN: none)."""
    if state.ahead is None:
        return None
    ahead = np.asarray(state.ahead, dtype=float)
    if np.isnan(ahead).all():  # no cut-in (the usual step): every prediction NaN
        return np.full((horizon, ahead.shape[0]), np.nan)
    return constant_acceleration(
        ahead[:, 0], ahead[:, 1], ahead[:, 2], dt_s * np.arange(1, horizon + 1)
    )[0]
