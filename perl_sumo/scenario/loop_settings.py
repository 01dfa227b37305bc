"""Settings of a realistic control loop: vehicle limits, sensing, communication, local fallback.

Frozen dataclasses, units in every name, part of the typed configuration (documented in
``docs/config.md``). Every default keeps the paper's ideal loop: no limits, exact and instant
measurements, every message delivered at once.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class VehicleLimits:
    """What the vehicle can physically do, applied by the plant after the actuation error."""

    enabled: bool = False
    """Bound the plant's acceleration by the limits below (off: the paper's unbounded plant)."""
    a_max_mps2: float = 2.6
    """Strongest acceleration the vehicle can give (SUMO vType ``accel``) [m/s^2]."""
    decel_mps2: float = 4.5
    """Comfortable deceleration, a positive number (SUMO vType ``decel``); the local fallback
    controller brakes at most this hard, and steps beyond it are counted as hard braking
    [m/s^2]."""
    emergency_decel_mps2: float = 9.0
    """Strongest deceleration physically possible, a positive number (SUMO vType
    ``emergencyDecel``); the plant's acceleration never goes below minus this [m/s^2]."""
    jerk_max_mps3: float = 0.0
    """Largest change of acceleration per second, |a_{k+1} - a_k| / dt; 0: no jerk limit
    [m/s^3]."""

    def __post_init__(self) -> None:
        if not (self.a_max_mps2 > 0 and self.decel_mps2 > 0):
            raise ValueError("a_max_mps2 and decel_mps2 must be > 0")
        if self.emergency_decel_mps2 < self.decel_mps2:
            raise ValueError(
                f"emergency_decel_mps2 ({self.emergency_decel_mps2}) must be >= decel_mps2 "
                f"({self.decel_mps2})"
            )
        if self.jerk_max_mps3 < 0:
            raise ValueError(f"jerk_max_mps3 must be >= 0, got {self.jerk_max_mps3}")


@dataclass(frozen=True)
class SensingConfig:
    """What the controller measures of each vehicle: the true state plus noise, maybe late."""

    position_std_m: float = 0.0
    """Standard deviation of the Gaussian noise on measured positions [m]."""
    speed_std_mps: float = 0.0
    """Standard deviation of the Gaussian noise on measured speeds [m/s]."""
    accel_std_mps2: float = 0.0
    """Standard deviation of the Gaussian noise on measured accelerations [m/s^2]."""
    delay_steps: int = 0
    """The measurement the controller gets at step k is the one taken at k - delay_steps (the
    controller does not know it is late) [steps]."""

    def __post_init__(self) -> None:
        for name in ("position_std_m", "speed_std_mps", "accel_std_mps2", "delay_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def active(self) -> bool:
        """Whether the measurement differs from the true state at all."""
        return bool(
            self.position_std_m or self.speed_std_mps or self.accel_std_mps2 or self.delay_steps
        )


@dataclass(frozen=True)
class GilbertElliott:
    """Bursty loss: a two-state Markov chain (good, bad), each state with its own loss rate."""

    p_good_to_bad: float = 0.01
    """Probability per step of going from the good state to the bad one [-]."""
    p_bad_to_good: float = 0.3
    """Probability per step of going from the bad state to the good one [-]."""
    loss_good: float = 0.0
    """Loss probability of a message in the good state [-]."""
    loss_bad: float = 1.0
    """Loss probability of a message in the bad state [-]."""

    def __post_init__(self) -> None:
        for name in ("p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.p_good_to_bad + self.p_bad_to_good == 0:
            raise ValueError("p_good_to_bad and p_bad_to_good must not both be 0")

    @property
    def stationary_bad(self) -> float:
        """Stationary probability of the bad state, p_gb / (p_gb + p_bg) [-]."""
        return self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good)

    @property
    def loss_rate(self) -> float:
        """Stationary loss rate (1 - pi_b) loss_good + pi_b loss_bad [-]."""
        pb = self.stationary_bad
        return (1.0 - pb) * self.loss_good + pb * self.loss_bad


DELAY_ROUNDING = 1e-9
"""``delay_s / dt_s`` within this (relative) tolerance of a half step rounds up [-]."""


@dataclass(frozen=True)
class LinkConfig:
    """One direction of the radio link between the vehicles and the central controller."""

    delay_steps: int = 0
    """Every message arrives this many steps after it was sent [steps]."""
    delay_s: float = 0.0
    """The same delay in seconds, rounded to whole steps (give delay_steps or delay_s) [s]."""
    loss_prob: float = 0.0
    """Bernoulli loss: each message is lost independently with this probability [-]."""
    burst: GilbertElliott | None = None
    """Bursty (Gilbert-Elliott) loss instead of Bernoulli; none: not bursty."""

    def __post_init__(self) -> None:
        if self.delay_steps < 0 or self.delay_s < 0:
            raise ValueError("delay_steps and delay_s must be >= 0")
        if self.delay_steps and self.delay_s:
            raise ValueError("give delay_steps or delay_s, not both")
        if not 0.0 <= self.loss_prob <= 1.0:
            raise ValueError(f"loss_prob must be in [0, 1], got {self.loss_prob}")
        if self.burst is not None and self.loss_prob:
            raise ValueError("give loss_prob (Bernoulli) or burst (Gilbert-Elliott), not both")

    def delay(self, dt_s: float) -> int:
        """The delay in whole steps, ``delay_s / dt_s`` rounded half up (a half step within
        :data:`DELAY_ROUNDING` counts as one: 0.15, 0.25 and 0.35 s at dt 0.1 s are 2, 3 and 4
        steps, whatever the floating-point quotient) [steps]."""
        if self.delay_steps or not self.delay_s:
            return self.delay_steps
        steps = self.delay_s / dt_s
        return math.floor(steps + 0.5 + DELAY_ROUNDING * max(1.0, steps))

    @property
    def lossy(self) -> bool:
        """Whether any message can be lost."""
        return bool(self.loss_prob) or self.burst is not None


@dataclass(frozen=True)
class FallbackConfig:
    """The local controller of a vehicle left without commands: a constant-time-gap ACC law
    ``a = k_gap (gap - standstill_gap_m - time_gap_s v) + k_speed (v_pred - v)`` on its own radar
    measurement of the predecessor's gap (bumper to bumper) and speed."""

    hold_s: float = 1.0
    """How long a vehicle without a fresh command keeps following its last plan (at most the
    MPC's horizon; the plan's last command is held beyond it) [s]."""
    hold_mode: str = "plan"
    """``plan``: play the last received MPC plan forward; ``hold``: repeat the last command."""
    time_gap_s: float = 1.0
    """Time gap of the ACC law [s]."""
    standstill_gap_m: float = 2.0
    """Gap at standstill of the ACC law (bumper to bumper) [m]."""
    k_gap: float = 0.2
    """Gain on the gap error [1/s^2]."""
    k_speed: float = 0.8
    """Gain on the speed difference to the predecessor [1/s]."""
    radar_gap_std_m: float = 0.0
    """Standard deviation of the radar's gap measurement noise [m]."""
    radar_speed_std_mps: float = 0.0
    """Standard deviation of the radar's noise on the predecessor's speed [m/s]."""

    def __post_init__(self) -> None:
        if self.hold_mode not in ("plan", "hold"):
            raise ValueError(f"hold_mode must be plan or hold, got '{self.hold_mode}'")
        for name in ("hold_s", "time_gap_s", "standstill_gap_m", "k_gap", "k_speed"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.radar_gap_std_m < 0 or self.radar_speed_std_mps < 0:
            raise ValueError("radar_gap_std_m and radar_speed_std_mps must be >= 0")


@dataclass(frozen=True)
class CommsConfig:
    """Communication between the vehicles and the central controller, each way on its own."""

    uplink: LinkConfig = field(default_factory=LinkConfig)
    """Vehicles -> controller (states): the controller predicts each vehicle's last received
    state forward to now with its own model and the commands it sent since."""
    downlink: LinkConfig = field(default_factory=LinkConfig)
    """Controller -> vehicles (commands and the MPC's plan)."""
    fallback: FallbackConfig = field(default_factory=FallbackConfig)
    """What a vehicle does without fresh commands."""

    @property
    def active(self) -> bool:
        """Whether any message can be late or lost."""
        return any(
            link.lossy or link.delay_steps or link.delay_s for link in (self.uplink, self.downlink)
        )


@dataclass(frozen=True)
class FollowerVehicle:
    """One follower's own vehicle in a heterogeneous platoon (a truck, say); every field left
    out takes the scenario's value (``vehicle``, ``mpc.model``, ``vehicle_length_m``,
    ``vehicle_limits``)."""

    follower: int
    """Which follower this is, 1..I (1 follows the leader) [-]."""
    tau_s: float | None = None
    """The plant's lag of this vehicle (``vehicle.tau_s`` otherwise) [s]."""
    mpc_tau_s: float | None = None
    """The lag of the MPC's prediction model of this vehicle (``mpc.model.tau_s`` otherwise)
    [s]."""
    length_m: float | None = None
    """This vehicle's length; the gap of the follower behind it is its spacing minus this
    (``vehicle_length_m`` otherwise) [m]."""
    a_max_mps2: float | None = None
    """Its strongest acceleration (``vehicle_limits.a_max_mps2`` otherwise) [m/s^2]."""
    decel_mps2: float | None = None
    """Its comfortable deceleration, positive (``vehicle_limits.decel_mps2`` otherwise)
    [m/s^2]."""
    emergency_decel_mps2: float | None = None
    """Its strongest physical deceleration, positive (``vehicle_limits.emergency_decel_mps2``
    otherwise) [m/s^2]."""
    jerk_max_mps3: float | None = None
    """Its jerk limit, 0: none (``vehicle_limits.jerk_max_mps3`` otherwise) [m/s^3]."""

    def __post_init__(self) -> None:
        if self.follower < 1:
            raise ValueError(f"follower must be >= 1, got {self.follower}")
        for name in ("tau_s", "mpc_tau_s", "length_m"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be > 0, got {value}")

    def limits(self, base: VehicleLimits) -> VehicleLimits:
        """``base`` with this vehicle's own limits in place (checked as ``VehicleLimits``)."""
        names = ("a_max_mps2", "decel_mps2", "emergency_decel_mps2", "jerk_max_mps3")
        own = {k: getattr(self, k) for k in names if getattr(self, k) is not None}
        return dataclasses.replace(base, **own) if own else base
