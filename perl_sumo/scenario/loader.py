"""The strict loader: ``scenarios.yaml`` -> the frozen dataclasses of the schema.

It refuses unknown or misspelled keys, wrong types, NaN or infinite numbers, unsafe names and
impossible leader profiles with a one-line :class:`ConfigError` that names the file and the key;
the YAML itself is read by :mod:`perl_sumo.scenario.yaml_reader` (no duplicate keys, no alias
bombs).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import types
import typing
from pathlib import Path

from perl_sumo.errors import SHOW_CHARS, ConfigError, did_you_mean, show
from perl_sumo.scenario.controllers import check_controller
from perl_sumo.scenario.profiles import check_leader_speeds
from perl_sumo.scenario.schema import (
    ERROR_PRESETS,
    Config,
    ErrorModel,
    Experiment,
    PaperExperiment,
    Scenario,
)
from perl_sumo.scenario.yaml_reader import read_yaml

T = typing.TypeVar("T")

NAME_CHARS = "letters, digits and . _ + - (not starting with . or -), at most 64"
"""What a scenario, error or experiment name may hold: names become folder and file names."""

MAX_INT = 10**15
"""Largest integer value of any key (a seed, a count of steps or vehicles) [-]."""

_SAFE_NAME = re.compile(r"[A-Za-z0-9_+][A-Za-z0-9._+-]{0,63}")


def check_name(name: typing.Any, where: str, what: str) -> str:
    """``name`` as a string if it is a safe ``what`` name (see NAME_CHARS), else ConfigError."""
    if isinstance(name, int) and not isinstance(name, bool):
        name = str(name)
    if not isinstance(name, str) or not _SAFE_NAME.fullmatch(name):
        raise ConfigError(f"{where}: {what} name {show(name)} is not allowed: use {NAME_CHARS}")
    return name


def _check_names(
    names: typing.Iterable[str], valid: typing.Mapping[str, typing.Any], where: str, what: str
) -> None:
    for name in names:
        if name not in valid:
            raise ConfigError(f"{where}: unknown {what} {show(name)}{did_you_mean(name, valid)}")


def _check_controllers(names: typing.Iterable[str], where: str) -> None:
    for name in names:
        if len(name) > SHOW_CHARS or not name.isprintable():
            raise ConfigError(f"{where}: unknown controller {show(name)}")
        if name != "simpla":  # CAV traffic's simpla baseline: checked per scenario (batch)
            check_controller(name, where)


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
                f"{where}: {show(key)} is not a scenario parameter"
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
            raise ConfigError(f"{where}: {show(key)} = {show(value)}: {exc}") from None
    return new


def _convert(tp: typing.Any, value: typing.Any, where: str) -> typing.Any:
    """Convert a YAML value to the annotated type ``tp`` or raise ConfigError."""
    origin = typing.get_origin(tp)
    if origin is types.UnionType:  # X | None
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _convert(inner[0], value, where)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return build(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {show(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {show(value)}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise ConfigError(f"{where}: expected a finite number, got {show(value)}")
        return number
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {show(value)}")
        if abs(value) > MAX_INT:
            raise ConfigError(f"{where}: {show(value)} is out of range (at most {MAX_INT:.0e})")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {show(value)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {show(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected a list of {len(args)} values, got {show(value)}")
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
        raise ConfigError(f"{where}: expected a mapping, got {show(data)}")
    hints = typing.get_type_hints(cls)
    # (T is any dataclass: typing cannot bound a TypeVar to "a dataclass type")
    names = [f.name for f in dataclasses.fields(cls) if f.name not in fixed]  # type: ignore[arg-type]
    kwargs = dict(fixed)
    for key, value in data.items():
        if key not in names:
            raise ConfigError(f"{where}: unknown key {show(key)}{did_you_mean(str(key), names)}")
        kwargs[key] = _convert(hints[key], value, f"{where}.{key}")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except TypeError as exc:  # a required field is missing
        raise ConfigError(f"{where}: {exc}") from None


_TOP_KEYS = ("errors", "scenarios", "paper", "experiments")


def _section(raw: dict, key: str, label: str, what: str) -> dict:
    body = raw.get(key) or {}
    if not isinstance(body, dict):
        raise ConfigError(f"{label}: {key}: expected a mapping of name -> {what}")
    return body


def check_scenario(scenario: Scenario, where: str) -> Scenario:
    """``scenario``, its scripted leader checked within the MPC's speed limits."""
    if scenario.leader.profile != "sumo":
        check_leader_speeds(scenario, f"{where}.leader")
    return scenario


def check_experiment(
    exp: Experiment, where: str, scenarios: dict[str, Scenario], errors: dict[str, ErrorModel]
) -> Experiment:
    """``exp`` with its names, controllers and every swept scenario checked."""
    _check_names(exp.scenarios, scenarios, f"{where}.scenarios", "scenario")
    _check_names(exp.errors, errors, f"{where}.errors", "error")
    _check_controllers(exp.controllers, f"{where}.controllers")
    keys = [k for k, _ in exp.sweep]
    for scen in exp.scenarios:
        for key in keys:
            resolve_sweep(scenarios[scen], key, f"{where}.sweep")
        for combo in itertools.product(*[v for _, v in exp.sweep]) if keys else ():
            swept = scenarios[scen]
            for key, value in zip(keys, combo, strict=True):
                swept = resolve_sweep(swept, key, f"{where}.sweep", value)
            what = ", ".join(f"{k} = {v:g}" for k, v in zip(keys, combo, strict=True))
            check_scenario(swept, f"{where}.sweep ({scen} with {what}): scenarios.{scen}")
    return exp


def load_config(path: str | Path) -> Config:
    """Load and validate a ``scenarios.yaml``.

    Raises :class:`ConfigError` (one line, naming file and key) on a missing or unreadable file,
    malformed YAML, a duplicate key, an unknown key, a wrong type, a NaN or infinite number, an
    impossible value, an unsafe name, a duplicate run or a dangling scenario/error name.
    """
    path = Path(path)
    label = str(path)
    raw = read_yaml(path)
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{label}: top level must be a mapping with keys {', '.join(_TOP_KEYS)}")
    for key in raw:
        if key not in _TOP_KEYS:
            raise ConfigError(
                f"{label}: unknown top-level key {show(key)}{did_you_mean(str(key), _TOP_KEYS)}"
            )

    errors = dict(ERROR_PRESETS)
    for name, body in _section(raw, "errors", label, "error model").items():
        name = check_name(name, f"{label}: errors", "error")
        if name in ERROR_PRESETS:
            raise ConfigError(
                f"{label}: errors.{name}: '{name}' is a built-in preset; choose another name"
            )
        errors[name] = build(ErrorModel, body, f"{label}: errors.{name}")

    scenarios = {}
    for name, body in _section(raw, "scenarios", label, "scenario").items():
        name = check_name(name, f"{label}: scenarios", "scenario")
        where = f"{label}: scenarios.{name}"
        scenarios[name] = check_scenario(build(Scenario, body, where, name=name), where)

    experiments = {}
    for name, body in _section(raw, "experiments", label, "experiment").items():
        name = check_name(name, f"{label}: experiments", "experiment")
        where = f"{label}: experiments.{name}"
        experiments[name] = check_experiment(
            build(Experiment, body, where), where, scenarios, errors
        )
    if "paper" not in raw:
        return Config(
            path=label, scenarios=scenarios, errors=errors, paper=None, experiments=experiments
        )
    paper = build(PaperExperiment, raw.get("paper"), f"{label}: paper")
    _check_names(paper.scenarios, scenarios, f"{label}: paper.scenarios", "scenario")
    _check_names(paper.errors, errors, f"{label}: paper.errors", "error")
    _check_controllers(paper.controllers, f"{label}: paper.controllers")
    return Config(
        path=label, scenarios=scenarios, errors=errors, paper=paper, experiments=experiments
    )
