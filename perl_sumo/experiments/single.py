"""One run as the ``run`` command does it (resolved, into its output folder), and from Python.

The folder looks like one batch run folder (:mod:`perl_sumo.experiments.execute`):
``record.json``, ``steps.parquet`` and, on the SUMO plant, SUMO's own ``fcd.xml[.gz]`` and
``collisions.xml``. A scenario's SUMO files are validated before SUMO starts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
from pathlib import Path

from perl_sumo.errors import ConfigError, did_you_mean, show
from perl_sumo.experiments import lock
from perl_sumo.experiments.cav_run import check_cav_spec, is_cav
from perl_sumo.experiments.execute import RunSpec, choose_plant, run_into, run_into_result
from perl_sumo.experiments.runner import RunResult
from perl_sumo.experiments.runner import run as runner_run
from perl_sumo.platoon.plant import Plant
from perl_sumo.scenario.controllers import check_controller
from perl_sumo.scenario.schema import ERROR_PRESETS, Config, ErrorModel, Scenario
from perl_sumo.sim.sumo.simpla import SIMPLA


def run_spec(
    cfg: Config,
    scenario_name: str,
    controller: str,
    error_name: str,
    seed: int,
    plant: str | None = None,
    gui: bool = False,
) -> RunSpec:
    """The resolved run of ``perl-sumo run`` (experiment ``run``, no sweep). With ``gui``, a
    display must be there (``DISPLAY`` or ``WAYLAND_DISPLAY``): checked before SUMO starts."""
    scenario = cfg.scenario(scenario_name)
    if not (is_cav(scenario) and controller == SIMPLA):  # simpla: CAV traffic's baseline only
        check_controller(controller, "--controller")
    if gui:
        check_display()
    error, chosen = cfg.error(error_name), choose_plant(scenario, plant)
    if is_cav(scenario):  # what CAV traffic cannot run: refused before anything is written
        check_cav_spec(scenario, controller, error, chosen, Path(cfg.path), gui)
    return RunSpec(
        "run", scenario, controller, error_name, error, seed, chosen, (), cfg.path, gui=gui
    )


def check_display() -> None:
    """A :class:`ConfigError` unless a graphical display is set for sumo-gui."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ConfigError(
            "--gui: no display (neither DISPLAY nor WAYLAND_DISPLAY is set); run without "
            "--gui, or where a display is available"
        )


def run_one(
    cfg: Config,
    scenario_name: str,
    controller: str,
    error_name: str,
    seed: int,
    out: Path,
    plant: str | None = None,
    gui: bool = False,
) -> dict:
    """Run one configuration into the folder ``out``; return its record.

    Bad input (an unknown scenario, error, controller or plant, a SUMO file that does not
    validate) raises :class:`ConfigError` and writes no record; any other failure is in the
    record. ``out`` is locked while the run writes it
    (:mod:`perl_sumo.experiments.lock`): a second run into it is refused with a
    :class:`ConfigError` naming the holder.
    """
    spec = run_spec(cfg, scenario_name, controller, error_name, seed, plant, gui)
    out = Path(out)
    created = not out.exists()
    try:
        with lock.holding(out, remove=True):  # a second run into it is refused, not lost
            return run_into(spec, out, strict=True)
    except (ConfigError, OSError):
        if created:  # bad input (or no room to write) leaves no folder behind
            with contextlib.suppress(OSError):
                out.rmdir()
        raise


def run(
    what: Config | Scenario,
    *args: str | ErrorModel | int,
    seed: int = 0,
    plant: str | Plant | None = None,
    out: Path | str | None = None,
    config_path: Path | None = None,
    error_name: str | None = None,
) -> RunResult:
    """One run from Python, as ``perl-sumo run`` does it; returns its :class:`RunResult`.

    ``run(cfg, "corridor", "mpc+q", "affine", seed=0)`` (a loaded config and names) or
    ``run(scenario, "mpc+q", error, seed=0)`` (objects; ``error`` an :class:`ErrorModel` or a
    preset name of :data:`~perl_sumo.scenario.schema.ERROR_PRESETS`). ``plant``: ``sumo`` when
    the scenario has a ``sumo`` block, else ``pointmass`` (as ``perl-sumo run --plant``).

    With ``out``, the run's folder is written exactly as ``perl-sumo run --out`` writes it
    (``record.json``, ``steps.parquet`` and, in SUMO, SUMO's outputs under the same names:
    :mod:`perl_sumo.experiments.execute`); without, the same run goes to a temporary folder,
    removed when the run has ended. Either way the result carries the record's status, metrics
    and, in SUMO, corridor KPIs (:attr:`RunResult.traffic`). The scenario's SUMO paths are
    relative to ``config_path``'s folder (with a ``Config``: its file; else the current
    folder). Bad input raises :class:`ConfigError`; an exception inside the run is raised
    again once the record is written. The older form ``run(scenario, controller, error, seed,
    error_name, plant=<a Plant object>)`` still works: a plant object is used as it is (no
    folder, no record).
    """
    if isinstance(what, Config):
        if len(args) != 3:
            raise ConfigError("run(cfg, scenario, controller, error, seed=...): three names")
        scenario_name, controller, error = args
        scenario = what.scenario(str(scenario_name))
        config_path = Path(what.path)
    else:
        if not 2 <= len(args) <= 4:
            raise ConfigError("run(scenario, controller, error, seed=...): two arguments")
        scenario, (controller, error) = what, args[:2]
        if len(args) > 2:
            given = args[2]
            if isinstance(given, ErrorModel):
                raise ConfigError("run(scenario, controller, error, seed): a seed, not an error")
            seed = int(given)
        if len(args) > 3:
            error_name = str(args[3])
    controller = str(controller)
    check_controller(controller, "controller")
    if isinstance(error, ErrorModel):
        if error_name is None:
            known = what.errors if isinstance(what, Config) else ERROR_PRESETS
            error_name = next((n for n, m in known.items() if m == error), "custom")
    else:
        error_name = str(error)
        presets = what.errors if isinstance(what, Config) else ERROR_PRESETS
        if error_name not in presets:
            raise ConfigError(
                f"unknown error {show(error_name)}{did_you_mean(error_name, presets)}"
            )
        error = presets[error_name]
    if is_cav(scenario):
        raise ConfigError(
            f"scenarios.{scenario.name}.sumo.cavs: CAV traffic gives no RunResult: run it with "
            "perl-sumo run or run_batch (a run folder), or run_cav_traffic"
        )
    if plant is not None and not isinstance(plant, str):  # a plant object, as runner.run takes
        return runner_run(scenario, controller, error, seed, error_name, plant=plant)
    base = Path(config_path) if config_path is not None else Path.cwd() / "scenarios.yaml"
    spec = RunSpec(
        "run",
        scenario,
        controller,
        error_name,
        error,
        seed,
        choose_plant(scenario, plant),
        (),
        str(base),
    )
    if out is not None:
        with lock.holding(Path(out), remove=True):  # as perl-sumo run: a second run is refused
            return _run_folder(spec, Path(out))
    with tempfile.TemporaryDirectory(prefix="perl-sumo-") as tmp:  # removed with the outputs
        return _run_folder(spec, Path(tmp))


def _run_folder(spec: RunSpec, folder: Path) -> RunResult:
    """Run ``spec`` into ``folder`` (:func:`run_into_result`); the result with its record's
    status, metrics and traffic KPIs."""
    record, result, problem = run_into_result(spec, folder, strict=True)
    if problem is not None:
        raise problem
    assert result is not None  # no exception: the loop ended
    return dataclasses.replace(
        result,
        status=record["status"],
        metrics=dict(record["metrics"]),
        traffic=dict(record.get("traffic") or {}),
    )
