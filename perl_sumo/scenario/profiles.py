"""Leader reference profiles (closed form) and the followers' references derived from them.

Each profile gives the leader's reference position, speed and acceleration at any times; follower
``i`` (1-based) has the leader's reference shifted back by ``i x spacing``. The leader starts at
position 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.schema import LeaderConfig, Scenario

TIME_TOL_S = 1e-9
"""A time on the step grid within this of a phase's start belongs to that phase [s]."""
SPEED_TOL_MPS = 1e-9
"""A profile's speed within this of a limit (scaled by v_max above 1 m/s) meets it [m/s]."""

Kinematics = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Profile:
    """A leader reference: ``state(t)`` returns (p [m], v [m/s], a [m/s^2]) arrays."""

    name: str
    state: Callable[[np.ndarray], Kinematics]

    def followers(self, t: np.ndarray, n_followers: int, spacing_m: float) -> Kinematics:
        """References of followers 1..I at times ``t``: arrays of shape ``(len(t), I)``."""
        p, v, a = self.state(np.atleast_1d(np.asarray(t, dtype=float)))
        shift = spacing_m * np.arange(1, n_followers + 1)
        ones = np.ones(n_followers)
        return p[:, None] - shift, v[:, None] * ones, a[:, None] * ones


def _constant(cfg: LeaderConfig) -> Callable[[np.ndarray], Kinematics]:
    def state(t: np.ndarray) -> Kinematics:
        t = np.asarray(t, dtype=float)
        return cfg.speed_mps * t, np.full_like(t, cfg.speed_mps), np.zeros_like(t)

    return state


def _phases(cfg: LeaderConfig) -> Callable[[np.ndarray], Kinematics]:
    durations = np.array([d for d, _ in cfg.phases])
    accels = np.array([a for _, a in cfg.phases] + [0.0])  # constant speed after the last phase
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    v_start = cfg.speed_mps + np.concatenate([[0.0], np.cumsum(accels[:-1] * durations)])
    p_start = np.concatenate(
        [[0.0], np.cumsum(v_start[:-1] * durations + 0.5 * accels[:-1] * durations**2)]
    )

    def state(t: np.ndarray) -> Kinematics:
        t = np.asarray(t, dtype=float)
        # Phase j covers [starts[j], starts[j+1]); a tiny tolerance keeps grid times on the
        # phase they start rather than the one they end.
        j = np.searchsorted(starts, t + TIME_TOL_S, side="right") - 1
        j = np.clip(j, 0, len(accels) - 1)
        s = t - starts[j]
        return (
            p_start[j] + v_start[j] * s + 0.5 * accels[j] * s * s,
            v_start[j] + accels[j] * s,
            accels[j].copy(),
        )

    return state


def _sinusoid(cfg: LeaderConfig) -> Callable[[np.ndarray], Kinematics]:
    w = 2.0 * np.pi / cfg.period_s
    v0, amp = cfg.speed_mps, cfg.amplitude_mps

    def state(t: np.ndarray) -> Kinematics:
        t = np.asarray(t, dtype=float)
        return (
            v0 * t + amp / w * (1.0 - np.cos(w * t)),
            v0 + amp * np.sin(w * t),
            amp * w * np.cos(w * t),
        )

    return state


PROFILES: dict[str, Callable[[LeaderConfig], Callable[[np.ndarray], Kinematics]]] = {
    "constant": _constant,
    "phases": _phases,
    "sinusoid": _sinusoid,
}


def make_profile(cfg: LeaderConfig, duration_s: float, where: str = "leader") -> Profile:
    """Build the profile of ``cfg`` and check its speed stays >= 0 over ``[0, duration_s]``."""
    if cfg.profile not in PROFILES:
        raise ConfigError(
            f"{where}: unknown profile '{cfg.profile}' (valid: {', '.join(PROFILES)})"
        )
    profile = Profile(cfg.profile, PROFILES[cfg.profile](cfg))
    t = np.linspace(0.0, duration_s, 2001)
    v = profile.state(t)[1]
    if v.min() < -SPEED_TOL_MPS:
        raise ConfigError(
            f"{where}: the '{cfg.profile}' profile reaches a negative speed "
            f"({v.min():.2f} m/s at t = {t[v.argmin()]:.1f} s)"
        )
    return profile


def _check_times(cfg: LeaderConfig, end_s: float) -> np.ndarray:
    """Times in [0, end_s] that include every extreme of the profile's speed."""
    t: list[np.ndarray] = [np.linspace(0.0, end_s, 2001)]
    if cfg.profile == "phases":
        t.append(np.cumsum([d for d, _ in cfg.phases]))
    if cfg.profile == "sinusoid":  # the peaks and troughs of sin(w t)
        t.append(cfg.period_s * (0.25 + 0.5 * np.arange(int(2 * end_s / cfg.period_s) + 2)))
    times = np.concatenate(t)
    return np.unique(times[(times >= 0.0) & (times <= end_s)])


def check_leader_speeds(scenario: Scenario, where: str) -> None:
    """Refuse a scripted leader whose speed leaves [mpc.limits.v_min_mps, v_max_mps] anywhere
    in [0, duration_s + dt_s x horizon] (the times the MPC's references reach): ConfigError
    naming ``where`` and the extreme speed and its time."""
    cfg, lim = scenario.leader, scenario.mpc.limits
    end_s = scenario.duration_s + scenario.dt_s * scenario.mpc.horizon
    profile = make_profile(cfg, end_s, where)
    t = _check_times(cfg, end_s)
    v = profile.state(t)[1]
    tol = SPEED_TOL_MPS * max(1.0, lim.v_max_mps)
    for k, beyond, bound, name in (
        (int(v.argmax()), v.max() > lim.v_max_mps + tol, lim.v_max_mps, "above mpc.limits.v_max"),
        (int(v.argmin()), v.min() < lim.v_min_mps - tol, lim.v_min_mps, "below mpc.limits.v_min"),
    ):
        if beyond:
            raise ConfigError(
                f"{where}: the '{cfg.profile}' profile's speed reaches {v[k]:.6g} m/s at t = "
                f"{t[k]:.6g} s, {name}_mps ({bound:g} m/s); the MPC could not follow it"
            )
