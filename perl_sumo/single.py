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
from perl_sumo.config import Config, Scenario
from perl_sumo.errors import ConfigError
from perl_sumo.paper import run_name
from perl_sumo.plants.base import Plant
from perl_sumo.runner import RunResult, run

PLANTS = ("sumo", "pointmass")


def choose_plant(scenario: Scenario, plant: str | None) -> str:
    """``sumo`` by default when the scenario has a network, else ``pointmass``."""
    if plant is None:
        return "sumo" if scenario.sumo is not None else "pointmass"
    if plant not in PLANTS:
        raise ConfigError(f"unknown plant '{plant}' (valid: {', '.join(PLANTS)})")
    if plant == "sumo" and scenario.sumo is None:
        raise ConfigError(f"scenarios.{scenario.name}: --plant sumo needs a sumo block "
                          f"(a .sumocfg) in the scenario")
    return plant


def sumo_plant(scenario: Scenario, config_path: Path, out_stem: Path, seed: int,
               gui: bool = False) -> Plant:
    """The SUMO plant of ``scenario`` (paths relative to ``config_path``'s folder), its files
    validated first, writing FCD and collisions next to ``out_stem``."""
    from perl_sumo.plants.sumo import SumoPlant
    from perl_sumo.sumo_check import check_sumo_scenario

    assert scenario.sumo is not None
    out_stem.parent.mkdir(parents=True, exist_ok=True)
    base_dir = Path(config_path).parent
    room = scenario.followers * scenario.spacing_m + 10.0  # the plant's default insertion point
    length = room if scenario.sumo.depart_pos_m < 0 else scenario.sumo.depart_pos_m
    check_sumo_scenario(scenario.sumo, base_dir, scenario.followers,
                        f"{config_path}: scenarios.{scenario.name}.sumo", platoon_length_m=length,
                        depart_lane=scenario.sumo.depart_lane)
    fcd = out_stem.with_name(out_stem.name + ".fcd.xml" + (".gz" if scenario.sumo.fcd_gzip
                                                            else ""))
    return SumoPlant.from_scenario(scenario, base_dir, fcd_output=fcd,
                                   collision_output=out_stem.with_name(out_stem.name +
                                                                       ".collisions.xml"),
                                   seed=seed, gui=gui)


def run_one(cfg: Config, scenario_name: str, controller: str, error_name: str, seed: int,
            out: Path, plant: str | None = None, gui: bool = False) -> tuple[RunResult, Path]:
    """Run one configuration and write its outputs to ``out``; returns the result and the
    summary's path."""
    scenario = cfg.scenario(scenario_name)
    error = cfg.error(error_name)
    kind = choose_plant(scenario, plant)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / run_name(scenario_name, error_name, controller, seed)
    t0 = time.perf_counter()
    the_plant = (sumo_plant(scenario, Path(cfg.path), stem, seed, gui)
                 if kind == "sumo" else None)
    result = run(scenario, controller, error, seed, error_name, plant=the_plant)
    wall = time.perf_counter() - t0
    io.write_csv(stem.with_name(stem.name + ".steps.csv"), result.steps)
    row = dict(scenario=scenario_name, controller=controller, error=error_name, seed=seed,
               plant=kind, status=result.status, **result.metrics,
               **{k: getattr(the_plant, k) for k in ("collisions", "emergency_brakes", "cutins")
                  if hasattr(the_plant, k)}, wall_time_s=wall)
    summary = stem.with_name(stem.name + ".summary.csv")
    io.write_csv(summary, pd.DataFrame([row]))
    return result, summary
