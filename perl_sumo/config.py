"""Typed configuration: frozen dataclasses built from ``scenarios.yaml`` by a strict loader.

Every field carries its unit in its name and is documented in ``docs/config.md``. The loader
refuses unknown or misspelled keys and wrong types with a one-line :class:`ConfigError` that
names the file and the key.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from perl_sumo.errors import ConfigError

T = typing.TypeVar("T")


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
            raise ValueError(f"accel_model must be 'lag' or 'paper', got '{self.accel_model}'")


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
    """Minimum acceleration (strongest braking) [m/s^2]."""
    a_max_mps2: float = 3.0
    """Maximum acceleration [m/s^2]."""
    a_emergency_mps2: float = -9.0
    """Strongest braking the fallback (soft) QP may use when the hard QP is infeasible, i.e.
    when a spacing or speed limit is at stake (SUMO's passenger emergencyDecel) [m/s^2]."""

    def __post_init__(self) -> None:
        for lo, hi in (("d_min_m", "d_max_m"), ("v_min_mps", "v_max_mps"),
                       ("a_min_mps2", "a_max_mps2")):
            if not getattr(self, lo) < getattr(self, hi):
                raise ValueError(f"{lo} ({getattr(self, lo)}) must be < {hi} ({getattr(self, hi)})")
        if self.a_min_mps2 >= 0 or self.a_max_mps2 <= 0:
            raise ValueError("a_min_mps2 must be < 0 < a_max_mps2")
        if self.a_emergency_mps2 > self.a_min_mps2:
            raise ValueError(f"a_emergency_mps2 ({self.a_emergency_mps2}) must be <= a_min_mps2 "
                             f"({self.a_min_mps2})")
        if self.d_min_m <= 0 or self.v_min_mps < 0:
            raise ValueError("d_min_m must be > 0 and v_min_mps >= 0")


@dataclass(frozen=True)
class MPCConfig:
    """The centralised MPC of eqs. (12)-(28)."""

    horizon: int = 20
    """Prediction horizon N [steps]."""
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
    """Try the unconstrained minimiser first: if it meets every constraint it is the QP's exact
    solution and OSQP is not called (most steps in free flow); else OSQP solves the QP."""
    formulation: str = "auto"
    """QP formulation: ``condensed`` (eqs. 12-28, states eliminated), ``sparse`` (states kept,
    dynamics as equality rows) or ``auto`` (chosen by problem size, see ``perl_sumo.mpc``). Both
    give the same commands."""

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        for name in ("q_position", "q_velocity", "q_acceleration"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.q_control_change > 0:
            raise ValueError(f"q_control_change must be > 0 (keeps the QP strictly convex), "
                             f"got {self.q_control_change}")
        if not (self.slack_weight > 0 and self.eps_abs > 0 and self.eps_rel >= 0
                and self.max_iter > 0):
            raise ValueError("slack_weight, eps_abs, max_iter must be > 0 and eps_rel >= 0")
        if self.check_termination < 1:
            raise ValueError(f"check_termination must be >= 1, got {self.check_termination}")
        if self.formulation not in ("auto", "condensed", "sparse"):
            raise ValueError(f"formulation must be auto, condensed or sparse, "
                             f"got '{self.formulation}'")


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
            raise ValueError(f"need 0 < gain_step <= max_gain <= 2 (larger gains make the "
                             f"adaptation unstable), got {self.gain_step}, {self.max_gain}")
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

    def __post_init__(self) -> None:
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden must list positive widths, got {self.hidden}")
        if not (self.learning_rate > 0 and self.epochs_per_update > 0
                and self.pretrain_epochs > 0):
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
            raise ValueError(f"profile must be one of constant, phases, sinusoid, sumo; "
                             f"got '{self.profile}'")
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
class SumoScenario:
    """Where and how the platoon runs in SUMO. Paths are relative to the YAML file's folder."""

    sumocfg: str = ""
    """The SUMO configuration (network, routes, background traffic) [path]."""
    route: str = "platoon_route"
    """Route the inserted platoon drives (defined in the configuration's route files)."""
    vtype: str = "cav"
    """Vehicle type of the inserted platoon vehicles."""
    leader: str = ""
    """Id of a vehicle of the route files to take over as leader; empty: insert ``leader``."""
    followers: tuple[str, ...] = ()
    """Ids of vehicles of the route files to take over as followers, front to back; empty:
    insert ``f1``..``fI`` (or use ``follower_prefix``)."""
    follower_prefix: str = ""
    """Take over as followers the vehicles whose id starts with this, in departure order."""
    follower_vtype: str = ""
    """Take over as followers the vehicles of this vType, in departure order."""
    depart_s: float = 0.0
    """Simulation time at which the platoon is inserted or taken over [s]."""
    depart_pos_m: float = -1.0
    """Leader's insertion position on the route's first edge [m]; -1: I x spacing + 10."""
    depart_lane: int = 0
    """Lane index of the route's first edge the platoon is inserted on (0 = rightmost)."""
    fcd_gzip: bool = False
    """Write the FCD output gzipped."""

    def __post_init__(self) -> None:
        if not self.sumocfg:
            raise ValueError("sumocfg is required in a sumo block")
        if self.depart_s < 0:
            raise ValueError(f"depart_s must be >= 0, got {self.depart_s}")
        if self.depart_lane < 0:
            raise ValueError(f"depart_lane must be >= 0, got {self.depart_lane}")
        if sum(map(bool, (self.followers, self.follower_prefix, self.follower_vtype))) > 1:
            raise ValueError("give one of followers, follower_prefix, follower_vtype")
        if (self.followers or self.follower_prefix or self.follower_vtype) and not self.leader:
            raise ValueError("taking over followers needs a leader id as well")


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
    """Number of followers I [-]."""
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

    def __post_init__(self) -> None:
        if not self.dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {self.dt_s}")
        if not self.duration_s >= self.dt_s:
            raise ValueError(f"duration_s ({self.duration_s}) must be >= dt_s ({self.dt_s})")
        if self.followers < 1:
            raise ValueError(f"followers must be >= 1, got {self.followers}")
        if self.leader.profile == "sumo" and self.sumo is None:
            raise ValueError("leader profile 'sumo' needs a sumo block")
        if self.sumo and self.sumo.followers and len(self.sumo.followers) != self.followers:
            raise ValueError(f"sumo.followers lists {len(self.sumo.followers)} vehicles but "
                             f"followers is {self.followers}")
        lim = self.mpc.limits
        if not lim.d_min_m <= self.spacing_m <= lim.d_max_m:
            raise ValueError(f"spacing_m ({self.spacing_m}) must lie within "
                             f"[mpc.limits.d_min_m, d_max_m] = [{lim.d_min_m}, {lim.d_max_m}]")

    @property
    def steps(self) -> int:
        """Number of control steps K = round(T / dt)."""
        return round(self.duration_s / self.dt_s)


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

    def __post_init__(self) -> None:
        if self.noise_std_mps < 0:
            raise ValueError(f"noise_std_mps must be >= 0, got {self.noise_std_mps}")
        if self.c1 <= 0 or self.c2 < 0:
            raise ValueError("c1 must be > 0 and c2 >= 0 (the error must keep the command "
                             "monotone in the speed range)")


@dataclass(frozen=True)
class PaperExperiment:
    """The paper's Table 1 matrix: scenarios x errors x controllers."""

    scenarios: tuple[str, ...] = ("paper-s1", "paper-s2")
    """Scenario names (keys of ``scenarios``)."""
    errors: tuple[str, ...] = ("affine", "quadratic")
    """Error names (presets or keys of ``errors``)."""
    controllers: tuple[str, ...] = ("mpc", "mpc+nn", "mpc+q", "mpc+oracle")
    """Controllers, see ``perl_sumo.controllers.CONTROLLERS``."""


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

    def __post_init__(self) -> None:
        if not self.scenarios:
            raise ValueError("an experiment needs at least one scenario")
        if not (self.controllers and self.errors and self.seeds):
            raise ValueError("controllers, errors and seeds must not be empty")
        if self.plant not in ("", "sumo", "pointmass"):
            raise ValueError(f"plant must be sumo or pointmass, got '{self.plant}'")
        for key, values in self.sweep:
            if not values:
                raise ValueError(f"sweep of '{key}' has no values")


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
            raise ConfigError(f"{self.path}: unknown scenario '{name}'"
                              f"{_hint(name, self.scenarios)}")
        return self.scenarios[name]

    def error(self, name: str) -> ErrorModel:
        """The error model called ``name`` (preset or defined in the file)."""
        if name not in self.errors:
            raise ConfigError(f"{self.path}: unknown error '{name}'{_hint(name, self.errors)}")
        return self.errors[name]


def _hint(name: str, valid: typing.Iterable[str]) -> str:
    valid = list(valid)
    close = difflib.get_close_matches(name, valid, n=1)
    if close:
        return f" (did you mean '{close[0]}'?)"
    return f" (valid: {', '.join(valid)})"


def _check_names(names: typing.Iterable[str], valid: typing.Mapping[str, typing.Any], where: str,
                 what: str) -> None:
    for name in names:
        if name not in valid:
            raise ConfigError(f"{where}: unknown {what} '{name}'{_hint(name, valid)}")


def resolve_sweep(scenario: Scenario, key: str, where: str,
                  value: typing.Any = None) -> Scenario:
    """``scenario`` with the dotted ``key`` (e.g. ``mpc.horizon``) set to ``value``.

    With ``value=None`` only checks that the key exists; raises ConfigError naming it.
    """
    parts = key.split(".")
    objs: list[typing.Any] = [scenario]
    for part in parts:
        obj = objs[-1]
        if not dataclasses.is_dataclass(obj) or part not in {f.name for f in
                                                             dataclasses.fields(obj)}:
            names = [f.name for f in dataclasses.fields(obj)] if dataclasses.is_dataclass(obj) \
                else []
            raise ConfigError(f"{where}: '{key}' is not a scenario parameter"
                              f"{_hint(part, names) if names else ''}")
        objs.append(getattr(obj, part))
    if value is None:
        return scenario
    hint = typing.get_type_hints(type(objs[-2]))[parts[-1]]
    if hint is int and isinstance(value, float) and value.is_integer():
        value = int(value)  # sweep values are read as numbers
    new = _convert(hint, value, f"{where}.{key}")
    for obj, part in zip(reversed(objs[:-1]), reversed(parts), strict=True):
        try:
            new = dataclasses.replace(obj, **{part: new})
        except ValueError as exc:
            raise ConfigError(f"{where}: {key} = {value}: {exc}") from None
    return new


def _convert(tp: typing.Any, value: typing.Any, where: str) -> typing.Any:
    """Convert a YAML value to the annotated type ``tp`` or raise ConfigError."""
    origin = typing.get_origin(tp)
    if origin is types.UnionType:  # X | None
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _convert(inner[0], value, where)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected a list of {len(args)} values, got {value!r}")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in pairs)
    raise TypeError(f"unsupported config type {tp!r} at {where}")  # pragma: no cover


def build(cls: type[T], data: typing.Any, where: str, **fixed: typing.Any) -> T:
    """Build dataclass ``cls`` from a mapping, refusing unknown keys and wrong types.

    ``where`` prefixes every message (``"scenarios.yaml: scenarios.paper-s1.mpc"``);
    ``fixed`` are values set by the loader rather than the file (for example ``name``).
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.name not in fixed]  # type: ignore[arg-type]
    kwargs = dict(fixed)
    for key, value in data.items():
        if key not in names:
            raise ConfigError(f"{where}: unknown key '{key}'{_hint(str(key), names)}")
        kwargs[key] = _convert(hints[key], value, f"{where}.{key}")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except TypeError as exc:  # a required field is missing
        raise ConfigError(f"{where}: {exc}") from None


_TOP_KEYS = ("errors", "scenarios", "paper", "experiments")


def load_config(path: str | Path) -> Config:
    """Load and validate a ``scenarios.yaml``.

    Raises :class:`ConfigError` (one line, naming file and key) on a missing file, malformed
    YAML, an unknown key, a wrong type, an impossible value or a dangling scenario/error name.
    """
    path = Path(path)
    label = str(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{label}: file not found") from None
    except OSError as exc:
        raise ConfigError(f"{label}: cannot read ({exc.strerror})") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{label}: malformed YAML{at}: {problem}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{label}: top level must be a mapping with keys {', '.join(_TOP_KEYS)}")
    for key in raw:
        if key not in _TOP_KEYS:
            raise ConfigError(f"{label}: unknown top-level key '{key}'{_hint(str(key), _TOP_KEYS)}")

    errors = dict(ERROR_PRESETS)
    raw_errors = raw.get("errors") or {}
    if not isinstance(raw_errors, dict):
        raise ConfigError(f"{label}: errors: expected a mapping of name -> error model")
    for name, body in raw_errors.items():
        if name in ERROR_PRESETS:
            raise ConfigError(f"{label}: errors.{name}: '{name}' is a built-in preset; "
                              f"choose another name")
        errors[str(name)] = build(ErrorModel, body, f"{label}: errors.{name}")

    raw_scen = raw.get("scenarios") or {}
    if not isinstance(raw_scen, dict):
        raise ConfigError(f"{label}: scenarios: expected a mapping of name -> scenario")
    scenarios = {str(name): build(Scenario, body, f"{label}: scenarios.{name}", name=str(name))
                 for name, body in raw_scen.items()}

    from perl_sumo.controllers import check_controller  # late import: controllers needs config

    raw_exp = raw.get("experiments") or {}
    if not isinstance(raw_exp, dict):
        raise ConfigError(f"{label}: experiments: expected a mapping of name -> experiment")
    experiments = {}
    for name, body in raw_exp.items():
        where = f"{label}: experiments.{name}"
        exp = build(Experiment, body, where)
        _check_names(exp.scenarios, scenarios, f"{where}.scenarios", "scenario")
        _check_names(exp.errors, errors, f"{where}.errors", "error")
        for ctrl in exp.controllers:
            check_controller(ctrl, f"{where}.controllers")
        for key, _ in exp.sweep:
            for scen in exp.scenarios:
                resolve_sweep(scenarios[scen], key, f"{where}.sweep")
        experiments[str(name)] = exp
    if "paper" not in raw:
        return Config(path=label, scenarios=scenarios, errors=errors, paper=None,
                      experiments=experiments)
    paper = build(PaperExperiment, raw.get("paper"), f"{label}: paper")
    cfg = Config(path=label, scenarios=scenarios, errors=errors, paper=paper,
                 experiments=experiments)
    for name in paper.scenarios:
        if name not in scenarios:
            raise ConfigError(f"{label}: paper.scenarios: unknown scenario '{name}'"
                              f"{_hint(name, scenarios)}")
    for name in paper.errors:
        if name not in errors:
            raise ConfigError(f"{label}: paper.errors: unknown error '{name}'{_hint(name, errors)}")
    for name in paper.controllers:
        check_controller(name, f"{label}: paper.controllers")
    return cfg
