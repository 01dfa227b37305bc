"""One run as the ``run`` command does it: choose the plant, run, and write its outputs.

Outputs in the run's folder, named ``<scenario>__<error>__<controller>__seed<S>``:
``.steps.csv`` (the step log), ``.summary.csv`` (one row: the Table 1 metrics, safety counts,
solver failures, status) and, on the SUMO plant, SUMO's own ``.fcd.xml[.gz]`` and
``.collisions.xml``. A scenario's SUMO files are validated before SUMO starts.
"""

from __future__ import annotations

import time
from pathlib import Path

import pandas as pd

from perl_sumo import io
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.paper import run_name
from perl_sumo.experiments.runner import RunResult, run
from perl_sumo.scenario.schema import Config, Scenario
from perl_sumo.sim.plant import Plant
from perl_sumo.sim.sumo.setup import sumo_plant

PLANTS = ("sumo", "pointmass")


PLANT_COUNTS = ("collisions", "emergency_brakes", "cutins")


def plant_counts(plant: Plant | None) -> dict[str, int]:
    """The SUMO plant's safety counts of the run (none for the point-mass plant)."""
    return {k: getattr(plant, k) for k in PLANT_COUNTS if hasattr(plant, k)}


def choose_plant(scenario: Scenario, plant: str | None) -> str:
    """``sumo`` by default when the scenario has a network, else ``pointmass``."""
    if plant is None:
        return "sumo" if scenario.sumo is not None else "pointmass"
    if plant not in PLANTS:
        raise ConfigError(f"unknown plant '{plant}' (valid: {', '.join(PLANTS)})")
    if plant == "sumo" and scenario.sumo is None:
        raise ConfigError(
            f"scenarios.{scenario.name}: --plant sumo needs a sumo block "
            f"(a .sumocfg) in the scenario"
        )
    return plant


def run_one(
    cfg: Config,
    scenario_name: str,
    controller: str,
    error_name: str,
    seed: int,
    out: Path,
    plant: str | None = None,
    gui: bool = False,
) -> tuple[RunResult, Path]:
    """Run one configuration and write its outputs to ``out``; returns the result and the
    summary's path."""
    scenario = cfg.scenario(scenario_name)
    error = cfg.error(error_name)
    kind = choose_plant(scenario, plant)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / run_name(scenario_name, error_name, controller, seed)
    t0 = time.perf_counter()
    the_plant = (
        sumo_plant(scenario, Path(cfg.path), stem, seed, gui, controller)
        if kind == "sumo"
        else None
    )
    result = run(scenario, controller, error, seed, error_name, plant=the_plant)
    wall = time.perf_counter() - t0
    io.write_csv(stem.with_name(stem.name + ".steps.csv"), result.steps)
    row = dict(
        scenario=scenario_name,
        controller=controller,
        error=error_name,
        seed=seed,
        plant=kind,
        status=result.status,
        **result.metrics,
        **plant_counts(the_plant),
        wall_time_s=wall,
    )
    summary = stem.with_name(stem.name + ".summary.csv")
    io.write_csv(summary, pd.DataFrame([row]))
    return result, summary
