"""Typed configuration: the scenario, error, experiment and file dataclasses (frozen).

Every field carries its unit in its name and is documented in ``docs/config.md``; the vehicle,
MPC and learner settings are in :mod:`perl_sumo.scenario.settings`, the SUMO block in
:mod:`perl_sumo.scenario.sumo_block`. The strict loader that
builds them from ``scenarios.yaml`` is :mod:`perl_sumo.scenario.loader`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from perl_sumo.errors import ConfigError, did_you_mean, show
from perl_sumo.scenario.loop_settings import (
    CommsConfig,
    FollowerVehicle,
    SensingConfig,
    VehicleLimits,
)
from perl_sumo.scenario.settings import Dynamics, MPCConfig, ResidualConfig, SpacingPolicy
from perl_sumo.scenario.spacing import SpacingRule
from perl_sumo.scenario.sumo_block import SumoScenario

STEP_GRID_TOL = 1e-9
"""``duration_s / dt_s`` counts as a whole number of steps within this relative tolerance [-]."""

MAX_FOLLOWERS = 500
"""Largest platoon a scenario may hold: the condensed QP of 500 followers over N = 20 has a
10000 x 10000 Hessian (0.8 GB)."""
MAX_STEPS = 10_000_000
"""Longest run in control steps (11.6 days at dt 0.1 s)."""


@dataclass(frozen=True)
class LeaderConfig:
    """The leader's reference profile."""

    profile: str = "constant"
    """``constant``, ``phases`` or ``sinusoid`` (scripted), or ``sumo``: the leader drives freely
    under SUMO's car-following and the references follow its measured trajectory (needs a
    ``sumo`` block)."""
    speed_mps: float = 15.0
    """Initial (and for ``constant`` the only) speed [m/s]; for ``sumo`` (free leader) the
    speed at which the SUMO car-following baselines' parameters are matched to the spacing."""
    phases: tuple[tuple[float, float], ...] = ()
    """For ``phases``: list of [duration_s, acceleration_mps2]; constant speed after the last."""
    amplitude_mps: float = 0.0
    """For ``sinusoid``: speed amplitude [m/s]."""
    period_s: float = 10.0
    """For ``sinusoid``: period [s]."""

    def __post_init__(self) -> None:
        if self.profile not in ("constant", "phases", "sinusoid", "sumo"):
            raise ValueError(
                f"profile must be one of constant, phases, sinusoid, sumo; got {show(self.profile)}"
            )
        if self.speed_mps < 0:
            raise ValueError(f"speed_mps must be >= 0, got {self.speed_mps}")
        if self.phases and self.profile != "phases":
            raise ValueError("phases is only used by profile 'phases'")
        if self.profile == "phases" and not self.phases:
            raise ValueError("profile 'phases' needs a non-empty phases list")
        if any(d <= 0 for d, _ in self.phases):
            raise ValueError("every phase duration must be > 0")
        if self.profile != "sinusoid" and self.amplitude_mps != 0.0:
            raise ValueError("amplitude_mps is only used by profile 'sinusoid'")
        if self.period_s <= 0:
            raise ValueError(f"period_s must be > 0, got {self.period_s}")


@dataclass(frozen=True)
class Scenario:
    """One experiment: platoon, leader profile, plant dynamics, MPC and learners."""

    name: str
    """The scenario's key in the file."""
    description: str = ""
    """Free text."""
    duration_s: float = 15.0
    """Simulated time T [s]."""
    dt_s: float = 0.1
    """Control and simulation step [s]."""
    followers: int = 4
    """Number of followers I, 1..500 (:data:`MAX_FOLLOWERS`) [-]."""
    spacing_m: float = 20.0
    """Initial and reference spacing (front-to-front) [m]."""
    leader: LeaderConfig = field(default_factory=LeaderConfig)
    """The leader's reference profile."""
    vehicle: Dynamics = field(default_factory=Dynamics)
    """The plant's true dynamics (may differ from ``mpc.model``)."""
    mpc: MPCConfig = field(default_factory=MPCConfig)
    """The centralised MPC."""
    residual: ResidualConfig = field(default_factory=ResidualConfig)
    """The online residual learners."""
    sumo: SumoScenario | None = None
    """The SUMO network and traffic; without it the scenario runs on the point-mass plant only."""
    vehicle_length_m: float = 5.0
    """Length of every platoon vehicle; collisions are by gap (spacing minus the predecessor's
    length) [m]."""
    vehicle_limits: VehicleLimits = field(default_factory=VehicleLimits)
    """The vehicles' physical limits, applied by the plant (off by default)."""
    sensing: SensingConfig = field(default_factory=SensingConfig)
    """Measurement noise and delay of what the controller sees (exact by default)."""
    comms: CommsConfig = field(default_factory=CommsConfig)
    """Delay and loss between the vehicles and the central controller (ideal by default)."""
    spacing_policy: SpacingPolicy = field(default_factory=SpacingPolicy)
    """The spacing the platoon keeps: ``constant`` at ``spacing_m`` (default, the paper's) or
    ``time_gap`` (s0 + L + h v; ``spacing_m`` is then only the initial spacing)."""
    vehicles: tuple[FollowerVehicle, ...] = ()
    """Followers that are vehicles of their own (lag, MPC model, length, limits), e.g. a truck
    as follower 2; the others are the scenario's ``vehicle``. Empty: a homogeneous platoon."""

    def __post_init__(self) -> None:
        if not self.dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {self.dt_s}")
        if not self.duration_s >= self.dt_s:
            raise ValueError(f"duration_s ({self.duration_s}) must be >= dt_s ({self.dt_s})")
        steps = self.duration_s / self.dt_s
        if abs(steps - round(steps)) > STEP_GRID_TOL * steps:
            lo, hi = math.floor(steps) * self.dt_s, math.ceil(steps) * self.dt_s
            raise ValueError(
                f"dt_s ({self.dt_s:g}) does not divide duration_s ({self.duration_s:g}): "
                f"the nearest valid durations are {lo:.10g} and {hi:.10g}"
            )
        if not 1 <= self.followers <= MAX_FOLLOWERS:
            raise ValueError(
                f"followers must be 1..{MAX_FOLLOWERS} (the centralised MPC's QP grows with "
                f"the square of I x N), got {self.followers}"
            )
        if self.steps > MAX_STEPS:
            raise ValueError(
                f"duration_s / dt_s is {self.steps} steps, more than {MAX_STEPS} (a step log "
                "of that length would not fit in memory): shorten the run or enlarge dt_s"
            )
        if not self.vehicle_length_m > 0:
            raise ValueError(f"vehicle_length_m must be > 0, got {self.vehicle_length_m}")
        if self.leader.profile == "sumo" and self.sumo is None:
            raise ValueError("leader profile 'sumo' needs a sumo block")
        if self.sumo and self.sumo.followers and len(self.sumo.followers) != self.followers:
            raise ValueError(
                f"sumo.followers lists {len(self.sumo.followers)} vehicles but "
                f"followers is {self.followers}"
            )
        seen = [v.follower for v in self.vehicles]
        if any(i > self.followers for i in seen) or len(set(seen)) != len(seen):
            raise ValueError(
                f"vehicles: follower numbers must be distinct and within 1..{self.followers}, "
                f"got {seen}"
            )
        for v in self.vehicles:  # each vehicle's own limits checked here
            try:
                v.limits(self.vehicle_limits)
            except ValueError as exc:
                raise ValueError(f"vehicles (follower {v.follower}): {exc}") from None
        lim = self.mpc.limits
        if not lim.d_min_m <= self.spacing_m <= lim.d_max_m:
            raise ValueError(
                f"spacing_m ({self.spacing_m}) must lie within "
                f"[mpc.limits.d_min_m, d_max_m] = [{lim.d_min_m}, {lim.d_max_m}]"
            )
        rule = self.spacing_rule
        lengths = rule.predecessor_lengths_m(self.followers)
        if np.any(self.spacing_m <= lengths):  # the initial spacing, whatever the policy
            i = int(np.argmax(self.spacing_m <= lengths)) + 1
            raise ValueError(
                f"spacing_m ({self.spacing_m:g}) must exceed the length of follower {i}'s "
                f"predecessor ({lengths[i - 1]:g} m): there is no gap between them"
            )
        self._check_delays()
        desired = rule.desired_m(self.leader.speed_mps, lengths)
        outside = (desired < lim.d_min_m) | (desired > lim.d_max_m)
        if not rule.constant and outside.any():
            raise ValueError(
                f"spacing_policy: the time-gap spacing at the leader's speed_mps "
                f"({desired[np.argmax(outside)]:g} m) must lie within [mpc.limits.d_min_m, "
                f"d_max_m] = [{lim.d_min_m}, {lim.d_max_m}]"
            )

    def _check_delays(self) -> None:
        """Each delay is at least one step and shorter than the run."""
        steps, dt = self.steps, self.dt_s
        if self.sensing.delay_steps >= steps:
            raise ValueError(
                f"sensing.delay_steps ({self.sensing.delay_steps}) must be shorter than the run "
                f"({steps} steps): no measurement would ever arrive"
            )
        for name, link in (("uplink", self.comms.uplink), ("downlink", self.comms.downlink)):
            key = f"comms.{name}.delay_{'s' if link.delay_s else 'steps'}"
            given = f"{link.delay_s:g} s" if link.delay_s else f"{link.delay_steps} steps"
            if not (link.delay_s / dt if link.delay_s else link.delay_steps) < steps - 0.5:
                raise ValueError(
                    f"{key} ({given}) must be shorter than the run ({steps} steps of "
                    f"{dt:g} s): no message would ever arrive"
                )
            if link.delay_s and link.delay(dt) == 0:
                raise ValueError(
                    f"{key} ({given}) rounds to 0 steps of dt_s {dt:g} s: give 0 for no "
                    f"delay, or at least half a step ({dt / 2:g} s)"
                )

    @property
    def spacing_rule(self) -> SpacingRule:
        """The spacing policy resolved with ``spacing_m`` and every vehicle's length."""
        return self.spacing_policy.rule(self.spacing_m, self.vehicle_length_m, self.lengths_m())

    @property
    def steps(self) -> int:
        """Number of control steps K = round(T / dt)."""
        return round(self.duration_s / self.dt_s)

    def _own(self) -> list[FollowerVehicle | None]:
        own: list[FollowerVehicle | None] = [None] * self.followers
        for v in self.vehicles:
            own[v.follower - 1] = v
        return own

    def lengths_m(self) -> tuple[float, ...]:
        """Vehicle lengths, leader first, I + 1 of them [m]."""
        own = [
            self.vehicle_length_m if v is None or v.length_m is None else v.length_m
            for v in self._own()
        ]
        return (self.vehicle_length_m, *own)

    def follower_dynamics(self) -> tuple[Dynamics, ...]:
        """Each follower's true dynamics (the plant's), I of them."""
        return tuple(
            self.vehicle if v is None or v.tau_s is None else replace(self.vehicle, tau_s=v.tau_s)
            for v in self._own()
        )

    def mpc_dynamics(self) -> tuple[Dynamics, ...]:
        """The MPC's model of each follower, I of them."""
        m = self.mpc.model
        return tuple(
            m if v is None or v.mpc_tau_s is None else replace(m, tau_s=v.mpc_tau_s)
            for v in self._own()
        )

    def follower_limits(self) -> tuple[VehicleLimits, ...]:
        """Each follower's physical limits, I of them (``enabled`` is the scenario's)."""
        base = self.vehicle_limits
        return tuple(base if v is None else v.limits(base) for v in self._own())


@dataclass(frozen=True)
class ErrorModel:
    """Injected actuation error on the speed command: u_a = c0 + c1 u + c2 u^2 + noise."""

    c0: float = 0.0
    """Offset [m/s]."""
    c1: float = 1.0
    """Linear gain [-]."""
    c2: float = 0.0
    """Quadratic gain [s/m]."""
    noise_std_mps: float = 0.0
    """Standard deviation of the Gaussian noise (the paper's N(0, 0.3) read as std) [m/s]."""
    per_vehicle: tuple[tuple[float, float, float, float], ...] = ()
    """Each follower its own error: one [c0, c1, c2, noise_std_mps] per follower, front to back
    (as many as the scenario's followers); empty: every follower has c0, c1, c2, noise_std_mps."""
    schedule: tuple[tuple[float, float, float, float, float], ...] = ()
    """Errors that change during the run: a list of [t_start_s, c0, c1, c2, noise_std_mps],
    t_start_s increasing; from t_start_s on every follower has that error (before the first
    segment the error above, or ``per_vehicle``)."""
    drift_per_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Linear drift of [c0, c1, c2] from ``drift_start_s`` on, added to the error in force
    [m/s per s, 1/s, s/m per s]."""
    drift_start_s: float = 0.0
    """When the drift starts [s]."""

    def __post_init__(self) -> None:
        if self.noise_std_mps < 0:
            raise ValueError(f"noise_std_mps must be >= 0, got {self.noise_std_mps}")
        if self.c1 <= 0 or self.c2 < 0:
            raise ValueError(
                "c1 must be > 0 and c2 >= 0 (the error must keep the command "
                "monotone in the speed range)"
            )
        for what, rows in (("per_vehicle", self.per_vehicle), ("schedule", self.schedule)):
            for i, row in enumerate(rows):
                _, c1, c2, std = row[-4:]
                if c1 <= 0 or c2 < 0 or std < 0:
                    raise ValueError(f"{what}[{i}]: need c1 > 0, c2 >= 0 and noise_std_mps >= 0")
        starts = [row[0] for row in self.schedule]
        if any(b <= a for a, b in itertools.pairwise(starts)) or any(t < 0 for t in starts):
            raise ValueError("schedule: t_start_s must be >= 0 and increasing")
        if self.drift_start_s < 0:
            raise ValueError(f"drift_start_s must be >= 0, got {self.drift_start_s}")

    @property
    def constant(self) -> bool:
        """Whether the error is the same for every follower over the whole run."""
        return not (self.per_vehicle or self.schedule or any(self.drift_per_s))


@dataclass(frozen=True)
class PaperExperiment:
    """The paper's Table 1 matrix: scenarios x errors x controllers."""

    scenarios: tuple[str, ...] = ("paper-s1", "paper-s2")
    """Scenario names (keys of ``scenarios``)."""
    errors: tuple[str, ...] = ("affine", "quadratic")
    """Error names (presets or keys of ``errors``)."""
    controllers: tuple[str, ...] = ("mpc", "mpc+nn", "mpc+q", "mpc+oracle")
    """Controllers, see ``perl_sumo.scenario.controllers.CONTROLLERS``."""

    def __post_init__(self) -> None:
        for what in ("scenarios", "errors", "controllers"):
            _refuse_repeats(getattr(self, what), what)


@dataclass(frozen=True)
class Experiment:
    """A batch: scenarios x controllers x errors x seeds, optionally x a parameter sweep."""

    scenarios: tuple[str, ...] = ()
    """Scenario names."""
    controllers: tuple[str, ...] = ("mpc", "mpc+q")
    """Controller names."""
    errors: tuple[str, ...] = ("affine",)
    """Error names."""
    seeds: tuple[int, ...] = (0,)
    """Seeds."""
    sweep: tuple[tuple[str, tuple[float, ...]], ...] = ()
    """Parameter sweep: list of [dotted key of the scenario, [values...]], e.g.
    [["vehicle.tau_s", [0.5, 0.7]], ["mpc.horizon", [10, 20]]]; every combination is run."""
    plant: str = ""
    """``sumo`` or ``pointmass``; empty: SUMO where the scenario has a sumo block."""
    baseline_params: tuple[tuple[str, str, float], ...] = ()
    """vType parameters of the SUMO car-following baselines: [model, attribute, value] triples,
    e.g. [["idm", "delta", 4], ["krauss", "tau", 1.0]]; replace the defaults matched to the
    reference spacing."""
    reference_run: bool = False
    """Also run, per scenario, sweep value and seed, the no-platoon reference (controller
    ``reference``, error ``none``; SUMO plant only): the platoon's vehicles driven by SUMO's
    default model (Krauss, the scenario's vType otherwise unchanged, no control, no injected
    error), so ``perl-sumo report`` gives each controller's traffic KPIs as differences."""

    def __post_init__(self) -> None:
        if not self.scenarios:
            raise ValueError("an experiment needs at least one scenario")
        if not (self.controllers and self.errors and self.seeds):
            raise ValueError("controllers, errors and seeds must not be empty")
        if self.plant not in ("", "sumo", "pointmass"):
            raise ValueError(f"plant must be sumo or pointmass, got {show(self.plant)}")
        if min(self.seeds) < 0:
            raise ValueError(f"seeds must be >= 0, got {min(self.seeds)}")
        for what in ("scenarios", "controllers", "errors", "seeds"):
            _refuse_repeats(getattr(self, what), what)
        _refuse_repeats((key for key, _ in self.sweep), "sweep")
        for key, values in self.sweep:
            if not values:
                raise ValueError(f"sweep of {show(key)} has no values")
            _refuse_repeats(values, f"the sweep of {show(key)}")


def _refuse_repeats(values: Iterable[object], what: str) -> None:
    """ValueError naming the first value listed twice in ``values`` (a run would repeat)."""
    seen: list[object] = []
    for value in values:
        if value in seen:
            raise ValueError(f"{what} lists {show(value)} twice (each run must be listed once)")
        seen.append(value)


ERROR_PRESETS: dict[str, ErrorModel] = {
    "none": ErrorModel(),
    "affine": ErrorModel(c0=0.1, c1=1.1, c2=0.0, noise_std_mps=0.3),
    "quadratic": ErrorModel(c0=0.1, c1=1.0, c2=0.01, noise_std_mps=0.3),
}


@dataclass(frozen=True)
class Config:
    """A whole ``scenarios.yaml``."""

    path: str
    scenarios: dict[str, Scenario]
    errors: dict[str, ErrorModel]
    paper: PaperExperiment | None
    """The Table 1 matrix; ``None`` when the file has no ``paper`` section."""
    experiments: dict[str, Experiment] = field(default_factory=dict)
    """Batches for ``perl-sumo batch``."""

    def scenario(self, name: str) -> Scenario:
        """The scenario called ``name``; a one-line error lists the valid names."""
        if name not in self.scenarios:
            raise ConfigError(
                f"{self.path}: unknown scenario {show(name)}{did_you_mean(name, self.scenarios)}"
            )
        return self.scenarios[name]

    def error(self, name: str) -> ErrorModel:
        """The error model called ``name`` (preset or defined in the file)."""
        if name not in self.errors:
            raise ConfigError(
                f"{self.path}: unknown error {show(name)}{did_you_mean(name, self.errors)}"
            )
        return self.errors[name]
