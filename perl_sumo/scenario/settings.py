"""Vehicle, MPC, learner and spacing-policy settings: frozen dataclasses, units in every name.

Part of the typed configuration (:mod:`perl_sumo.scenario.schema` holds the scenario itself);
every field is documented in ``docs/config.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from perl_sumo.errors import show
from perl_sumo.scenario.spacing import SpacingRule, check_policy


@dataclass(frozen=True)
class Dynamics:
    """First-order longitudinal dynamics of eq. (1), shared by the MPC model and the plant."""

    tau_s: float = 0.5
    """Inertial delay of the speed-tracking lag [s]."""
    accel_model: str = "lag"
    """Acceleration row: ``lag`` is a_{k+1} = (u_k - v_k)/tau; ``paper`` is the paper's literal
    a_{k+1} = (dt/tau)(u_k - v_k) (dimensionally inconsistent, kept for comparison)."""

    def __post_init__(self) -> None:
        if not self.tau_s > 0:
            raise ValueError(f"tau_s must be > 0, got {self.tau_s}")
        if self.accel_model not in ("lag", "paper"):
            raise ValueError(f"accel_model must be 'lag' or 'paper', got {show(self.accel_model)}")


@dataclass(frozen=True)
class Limits:
    """Constraints (20)-(22) of the MPC, applied over the whole horizon."""

    d_min_m: float = 15.0
    """Minimum spacing (front-to-front) to the predecessor [m]."""
    d_max_m: float = 30.0
    """Maximum spacing to the predecessor [m]."""
    v_min_mps: float = 0.0
    """Minimum speed [m/s]."""
    v_max_mps: float = 40.0
    """Maximum speed [m/s]."""
    a_min_mps2: float = -5.0
    """Minimum acceleration (strongest braking) [m/s^2]. With ``vehicle_limits`` on and this
    left at its default: each follower's -``decel_mps2`` (``perl_sumo.scenario.mpc_bounds``)."""
    a_max_mps2: float = 3.0
    """Maximum acceleration [m/s^2]. With ``vehicle_limits`` on and this left at its default:
    each follower's ``a_max_mps2``; never above it."""
    a_emergency_mps2: float = -9.0
    """Strongest braking the fallback (soft) QP may use when the hard QP is infeasible, i.e.
    when a spacing or speed limit is at stake (SUMO's passenger emergencyDecel) [m/s^2]. With
    ``vehicle_limits`` on and this left at its default: each follower's
    -``emergency_decel_mps2``; never below it."""
    braking_margin: bool = True
    """With ``vehicle_limits`` on: each follower's lower spacing bound is ``d_min_m`` plus the
    braking margin v t_r + v^2/2 max(0, 1/b_i - 1/b_{i-1}) at its reference speed v (t_r: one
    step plus the sensing and link delays; b: the vehicles' emergency decelerations), at most
    its reference spacing (``perl_sumo.scenario.mpc_bounds``). No effect with the limits off
    (the paper's (20)-(22))."""

    def __post_init__(self) -> None:
        for lo, hi in (
            ("d_min_m", "d_max_m"),
            ("v_min_mps", "v_max_mps"),
            ("a_min_mps2", "a_max_mps2"),
        ):
            if not getattr(self, lo) < getattr(self, hi):
                raise ValueError(f"{lo} ({getattr(self, lo)}) must be < {hi} ({getattr(self, hi)})")
        if self.a_min_mps2 >= 0 or self.a_max_mps2 <= 0:
            raise ValueError("a_min_mps2 must be < 0 < a_max_mps2")
        if self.a_emergency_mps2 > self.a_min_mps2:
            raise ValueError(
                f"a_emergency_mps2 ({self.a_emergency_mps2}) must be <= a_min_mps2 "
                f"({self.a_min_mps2})"
            )
        if self.d_min_m <= 0 or self.v_min_mps < 0:
            raise ValueError("d_min_m must be > 0 and v_min_mps >= 0")


SOLVER_NAMES = ("daqp", "osqp")
"""The QP solvers ``mpc.solver`` may name (besides ``auto``): the keys of the registry
``perl_sumo.control.solvers.SOLVERS`` (``scenario`` lies below ``control``; a test pins the two
equal)."""


@dataclass(frozen=True)
class MPCConfig:
    """The centralised MPC of eqs. (12)-(28)."""

    horizon: int = 20
    """Prediction horizon N, 1..1000 [steps]."""
    q_position: float = 1.0
    """q1: weight on position error [1/m^2]."""
    q_velocity: float = 1.0
    """q2: weight on velocity error [s^2/m^2]."""
    q_acceleration: float = 0.1
    """q3: weight on acceleration error [s^4/m^2]."""
    q_control_change: float = 0.1
    """q4: weight on the change of the speed command [s^2/m^2]."""
    model: Dynamics = field(default_factory=Dynamics)
    """The MPC's own (possibly mis-calibrated) model of the vehicles."""
    limits: Limits = field(default_factory=Limits)
    """Constraints (20)-(22)."""
    slack_weight: float = 1.0e3
    """Weight of the slack in the soft-constrained fallback QP (linear and quadratic) [-]."""
    eps_abs: float = 1.0e-6
    """OSQP absolute tolerance."""
    eps_rel: float = 1.0e-6
    """OSQP relative tolerance."""
    max_iter: int = 10000
    """OSQP iteration limit per solve."""
    check_termination: int = 5
    """OSQP checks convergence every this many iterations (its default 25 wastes iterations on
    a warm-started QP; every iteration costs one more residual evaluation) [-]."""
    shortcut: bool = True
    """Try the exact shortcut first: the last step's active set, moved one step, solved as a
    linear (KKT) system and used only if the KKT conditions prove it optimal (most steps; with
    no active row it is the unconstrained minimiser); else the solver (``solver``) solves the
    QP."""
    solver: str = "auto"
    """QP solver after the shortcut: ``daqp`` (dual active-set, dense, on the condensed QP),
    ``osqp`` (ADMM, on the ``formulation``'s QP) or ``auto`` (DAQP for small platoons, OSQP for
    large ones, as measured; see ``perl_sumo.control.mpc``)."""
    formulation: str = "auto"
    """QP formulation for OSQP: ``condensed`` (eqs. 12-28, states eliminated), ``sparse`` (states
    kept, dynamics as equality rows) or ``auto`` (chosen by problem size, see
    ``perl_sumo.control.qp``). Both give the same commands; DAQP always uses the condensed QP."""

    def __post_init__(self) -> None:
        if not 1 <= self.horizon <= 1000:
            raise ValueError(f"horizon must be 1..1000 steps, got {self.horizon}")
        for name in ("q_position", "q_velocity", "q_acceleration"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.q_control_change > 0:
            raise ValueError(
                f"q_control_change must be > 0 (keeps the QP strictly convex), "
                f"got {self.q_control_change}"
            )
        if not (
            self.slack_weight > 0 and self.eps_abs > 0 and self.eps_rel >= 0 and self.max_iter > 0
        ):
            raise ValueError("slack_weight, eps_abs, max_iter must be > 0 and eps_rel >= 0")
        if self.check_termination < 1:
            raise ValueError(f"check_termination must be >= 1, got {self.check_termination}")
        if self.solver not in ("auto", *SOLVER_NAMES):
            raise ValueError(
                f"solver must be auto or one of {', '.join(SOLVER_NAMES)}, got {show(self.solver)}"
            )
        if self.formulation not in ("auto", "condensed", "sparse"):
            raise ValueError(
                f"formulation must be auto, condensed or sparse, got {show(self.formulation)}"
            )


@dataclass(frozen=True)
class FuzzyQConfig:
    """Fuzzy Q-learning residual (Glorennec and Jouffe's fuzzy Q over a squashed speed error)."""

    labels: int = 7
    """Number of complementary triangular fuzzy labels over the squashed error [-]."""
    error_scale_mps: float = 1.0
    """Scale of the sigmoid (tanh) that squashes the speed error into [-1, 1] [m/s]."""
    gain_step: float = 0.1
    """Discretisation interval of the action set (adaptation gains) [-]."""
    max_gain: float = 1.0
    """Largest adaptation gain (residual increment per step per m/s of error) [-]."""
    learning_rate: float = 0.5
    """Learning rate eta of the fuzzy-Q update [-]."""
    discount: float = 0.9
    """Discount factor gamma [-]."""
    greedy_prob: float = 0.9
    """Probability of the greedy action per rule (else a uniformly random one) [-]."""
    max_residual_mps: float = 5.0
    """Bound on the accumulated residual |u_cmd - u_mpc| [m/s]."""

    def __post_init__(self) -> None:
        if self.labels < 2:
            raise ValueError(f"labels must be >= 2, got {self.labels}")
        if not (self.error_scale_mps > 0 and self.max_residual_mps > 0):
            raise ValueError("error_scale_mps and max_residual_mps must be > 0")
        if not 0 < self.gain_step <= self.max_gain <= 2:
            raise ValueError(
                f"need 0 < gain_step <= max_gain <= 2 (larger gains make the "
                f"adaptation unstable), got {self.gain_step}, {self.max_gain}"
            )
        for name in ("learning_rate", "discount", "greedy_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")


@dataclass(frozen=True)
class MLPConfig:
    """The MLP residual baseline (ReLU, plain numpy, Adam)."""

    hidden: tuple[int, ...] = (16, 16)
    """Hidden layer widths [-]."""
    learning_rate: float = 0.01
    """Adam step size [-]."""
    epochs_per_update: int = 100
    """Full-batch Adam iterations at each online update [-]."""
    pretrain_epochs: int = 3000
    """Full-batch Adam iterations of the identity pre-training [-]."""
    max_pairs: int | None = 1000
    """Largest training set: every measured pair until there are ``max_pairs``, then a uniform
    random sample of ``max_pairs`` of all the run's pairs (reservoir sampling, drawn from the
    learner's own generator), so that an update's cost stays bounded on long runs while the
    sample still covers the whole run; null: every pair. The paper's 15 s tests (at most 560
    pairs at an update) never reach the default [-]."""

    def __post_init__(self) -> None:
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden must list positive widths, got {show(self.hidden)}")
        if self.max_pairs is not None and self.max_pairs < 1:
            raise ValueError(f"max_pairs must be >= 1 or null, got {show(self.max_pairs)}")
        if not (self.learning_rate > 0 and self.epochs_per_update > 0 and self.pretrain_epochs > 0):
            raise ValueError("learning_rate, epochs_per_update and pretrain_epochs must be > 0")


@dataclass(frozen=True)
class ResidualConfig:
    """Online residual learning shared settings."""

    update_every_steps: int = 20
    """Learners are updated every this many control steps from the data of the run [steps]."""
    q: FuzzyQConfig = field(default_factory=FuzzyQConfig)
    """Settings of the ``q`` learner."""
    nn: MLPConfig = field(default_factory=MLPConfig)
    """Settings of the ``nn`` learner."""

    def __post_init__(self) -> None:
        if self.update_every_steps < 1:
            raise ValueError(f"update_every_steps must be >= 1, got {self.update_every_steps}")


@dataclass(frozen=True)
class SpacingPolicy:
    """The spacing the platoon is to keep (the MPC's references, the SUMO baselines' vType
    parameters and the policy metrics all follow it)."""

    kind: str = "constant"
    """``constant``: ``spacing_m`` front to front (the paper's); ``time_gap``: s0 + L + h v."""
    s0_m: float = 2.5
    """``time_gap``: standstill gap, bumper to bumper (the SUMO baselines' ``minGap``) [m]."""
    time_gap_s: float = 1.0
    """``time_gap``: time gap h (the SUMO baselines' time headway) [s]."""

    def __post_init__(self) -> None:
        check_policy(self.kind, self.s0_m, self.time_gap_s)

    def rule(
        self, spacing_m: float, vehicle_length_m: float, lengths_m: tuple[float, ...] = ()
    ) -> SpacingRule:
        """This policy resolved with the scenario's ``spacing_m`` and vehicle lengths (every
        vehicle's ``vehicle_length_m``, or each its own, leader first)."""
        return SpacingRule(
            self.kind, spacing_m, self.s0_m, self.time_gap_s, vehicle_length_m, lengths_m
        )
