"""The strict loader: ``scenarios.yaml`` -> the frozen dataclasses of the schema.

It refuses unknown or misspelled keys and wrong types with a one-line :class:`ConfigError` that
names the file and the key.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path

import yaml

from perl_sumo.errors import ConfigError, did_you_mean
from perl_sumo.scenario.controllers import check_controller
from perl_sumo.scenario.schema import (
    ERROR_PRESETS,
    Config,
    ErrorModel,
    Experiment,
    PaperExperiment,
    Scenario,
)

T = typing.TypeVar("T")


def _check_names(
    names: typing.Iterable[str], valid: typing.Mapping[str, typing.Any], where: str, what: str
) -> None:
    for name in names:
        if name not in valid:
            raise ConfigError(f"{where}: unknown {what} '{name}'{did_you_mean(name, valid)}")


def resolve_sweep(scenario: Scenario, key: str, where: str, value: typing.Any = None) -> Scenario:
    """``scenario`` with the dotted ``key`` (e.g. ``mpc.horizon``) set to ``value``.

    With ``value=None`` only checks that the key exists; raises ConfigError naming it.
    """
    parts = key.split(".")
    objs: list[typing.Any] = [scenario]
    for part in parts:
        obj = objs[-1]
        if not dataclasses.is_dataclass(obj) or part not in {
            f.name for f in dataclasses.fields(obj)
        }:
            names = (
                [f.name for f in dataclasses.fields(obj)] if dataclasses.is_dataclass(obj) else []
            )
            raise ConfigError(
                f"{where}: '{key}' is not a scenario parameter"
                f"{did_you_mean(part, names) if names else ''}"
            )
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
            raise ConfigError(f"{where}: unknown key '{key}'{did_you_mean(str(key), names)}")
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
            raise ConfigError(
                f"{label}: unknown top-level key '{key}'{did_you_mean(str(key), _TOP_KEYS)}"
            )

    errors = dict(ERROR_PRESETS)
    raw_errors = raw.get("errors") or {}
    if not isinstance(raw_errors, dict):
        raise ConfigError(f"{label}: errors: expected a mapping of name -> error model")
    for name, body in raw_errors.items():
        if name in ERROR_PRESETS:
            raise ConfigError(
                f"{label}: errors.{name}: '{name}' is a built-in preset; choose another name"
            )
        errors[str(name)] = build(ErrorModel, body, f"{label}: errors.{name}")

    raw_scen = raw.get("scenarios") or {}
    if not isinstance(raw_scen, dict):
        raise ConfigError(f"{label}: scenarios: expected a mapping of name -> scenario")
    scenarios = {
        str(name): build(Scenario, body, f"{label}: scenarios.{name}", name=str(name))
        for name, body in raw_scen.items()
    }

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
        return Config(
            path=label, scenarios=scenarios, errors=errors, paper=None, experiments=experiments
        )
    paper = build(PaperExperiment, raw.get("paper"), f"{label}: paper")
    cfg = Config(
        path=label, scenarios=scenarios, errors=errors, paper=paper, experiments=experiments
    )
    for name in paper.scenarios:
        if name not in scenarios:
            raise ConfigError(
                f"{label}: paper.scenarios: unknown scenario '{name}'"
                f"{did_you_mean(name, scenarios)}"
            )
    for name in paper.errors:
        if name not in errors:
            raise ConfigError(
                f"{label}: paper.errors: unknown error '{name}'{did_you_mean(name, errors)}"
            )
    for name in paper.controllers:
        check_controller(name, f"{label}: paper.controllers")
    return cfg
