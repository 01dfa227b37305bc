"""One run as the ``run`` command does it: resolve it, and run it into its output folder.

The folder looks like one batch run folder (:mod:`perl_sumo.experiments.execute`):
``record.json``, ``steps.parquet`` and, on the SUMO plant, SUMO's own ``fcd.xml[.gz]`` and
``collisions.xml``. A scenario's SUMO files are validated before SUMO starts.
"""

from __future__ import annotations

import os
from pathlib import Path

from perl_sumo.errors import ConfigError
from perl_sumo.experiments.execute import RunSpec, choose_plant, run_into
from perl_sumo.scenario.controllers import check_controller
from perl_sumo.scenario.schema import Config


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
    check_controller(controller, "--controller")
    scenario = cfg.scenario(scenario_name)
    if gui:
        check_display()
    return RunSpec(
        "run",
        scenario,
        controller,
        error_name,
        cfg.error(error_name),
        seed,
        choose_plant(scenario, plant),
        (),
        cfg.path,
        gui=gui,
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
    validate) raises :class:`ConfigError`; any other failure is in the record.
    """
    spec = run_spec(cfg, scenario_name, controller, error_name, seed, plant, gui)
    return run_into(spec, Path(out), strict=True)
