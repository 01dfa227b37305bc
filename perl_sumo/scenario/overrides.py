"""Overrides from the command line: ``--set KEY=VALUE`` into the chosen scenarios, ``--seeds``.

``KEY`` is a dotted key of a scenario as in the YAML file (``duration_s``, ``mpc.horizon``,
``sumo.fcd``, ``leader.speed_mps``); ``VALUE`` is read as YAML (``60``, ``all``, ``true``,
``[0.1, 1.1]``, ``{profile: constant, speed_mps: 15}``). Each is set with the loader's own
sweep resolution (:func:`perl_sumo.scenario.loader.resolve_sweep`: the same conversion of types
and the same checks as the file's) and the scenario is checked again as the loader checks it,
so a bad key or value gives the one-line error a bad YAML file gives, naming ``--set``. A changed
scenario hashes into a new run id: a batch does not mistake an overridden run for a saved one.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterable, Sequence

import yaml

from perl_sumo.errors import ConfigError, did_you_mean, show
from perl_sumo.scenario.loader import check_experiment, check_scenario, resolve_sweep
from perl_sumo.scenario.schema import Config, Experiment, Scenario
from perl_sumo.scenario.yaml_reader import StrictLoader

Override = tuple[str, typing.Any]
"""A dotted scenario key and its value (as read from YAML)."""


def parse_set(text: str) -> Override:
    """``KEY=VALUE`` of one ``--set`` as a key and its YAML value; a one-line ConfigError
    otherwise."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {show(text)}: expected KEY=VALUE, e.g. --set duration_s=60")
    label = f"--set {key}"
    if value.strip() == "":
        raise ConfigError(f"{label}: no value (expected KEY=VALUE)")
    try:
        loader = StrictLoader(value, label)
        try:
            parsed = loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        why = str(exc).splitlines()[0]
        raise ConfigError(f"{label}: the value {show(value)} is not YAML ({why})") from None
    return key, parsed


def parse_sets(texts: Iterable[str] | None) -> list[Override]:
    """Every ``--set`` of a command, in order (a key given twice: the last wins)."""
    return [parse_set(t) for t in texts or ()]


def override_scenario(scenario: Scenario, overrides: Sequence[Override]) -> Scenario:
    """``scenario`` with every override set, in order, checked as the loader checks a file's."""
    where = f"--set scenarios.{scenario.name}"
    for key, value in overrides:
        if value is None:
            raise ConfigError(f"{where}: {show(key)}: no value (null) is not allowed here")
        scenario = resolve_sweep(scenario, key, where, value)
    return check_scenario(scenario, where)


def apply(cfg: Config, scenarios: Iterable[str], overrides: Sequence[Override]) -> Config:
    """``cfg`` with the named ``scenarios`` overridden and its experiments checked again
    (a sweep over an overridden scenario); ``cfg`` itself when there is nothing to set."""
    if not overrides:
        return cfg
    changed = dict(cfg.scenarios)
    for name in dict.fromkeys(scenarios):
        changed[name] = override_scenario(cfg.scenario(name), overrides)
    for name, exp in cfg.experiments.items():
        check_experiment(exp, f"--set: experiments.{name}", changed, cfg.errors)
    return dataclasses.replace(cfg, scenarios=changed)


def experiment(cfg: Config, name: str) -> Experiment:
    """The experiment called ``name``; a one-line error suggests the closest."""
    if name not in cfg.experiments:
        raise ConfigError(
            f"{cfg.path}: unknown experiment {show(name)}{did_you_mean(name, cfg.experiments)}"
        )
    return cfg.experiments[name]


def with_seeds(cfg: Config, name: str, seeds: Sequence[int] | None) -> Config:
    """``cfg`` with experiment ``name`` run for ``seeds`` instead of its own (``--seeds``)."""
    if seeds is None:
        return cfg
    exp = experiment(cfg, name)
    try:
        new = dataclasses.replace(exp, seeds=tuple(seeds))
    except ValueError as exc:
        raise ConfigError(f"--seeds {' '.join(map(str, seeds))}: {exc}") from None
    return dataclasses.replace(cfg, experiments={**cfg.experiments, name: new})


def override(
    cfg: Config, scenarios: str | Iterable[str], settings: typing.Mapping[str, typing.Any]
) -> Config:
    """``ps.override``: ``cfg`` with the dotted ``settings`` set in the named scenario(s), as
    ``--set`` does: ``ps.override(cfg, "corridor", {"duration_s": 60, "sumo.fcd": "all"})``."""
    names = [scenarios] if isinstance(scenarios, str) else list(scenarios)
    return apply(cfg, names, list(settings.items()))
