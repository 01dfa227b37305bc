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


BASELINE_SPEED_FACTOR = 1.2
"""Desired speed of SUMO baseline followers relative to the reference speed, so that they can
close a gap behind a leader that drives at its own desired speed."""


def baseline_options(
    scenario: Scenario, controller: str, overrides: tuple[tuple[str, str, float], ...] = ()
) -> dict:
    """SumoPlant options for controller ``sumo:<model>``: its vType parameters are set so its
    equilibrium spacing at the leader's ``speed_mps`` is ``spacing_m``; ``overrides`` are
    ``(model, vType attribute, value)`` triples (model names as in ``sumo:<model>``). A
    ``:native`` suffix lets SUMO drive the followers (no injected error, no lag)."""
    from perl_sumo.sim.sumo.baselines import default_params, is_native, sumo_model

    model = sumo_model(controller)
    speed = scenario.leader.speed_mps
    given: dict[str, str | float] = {"speedFactor": BASELINE_SPEED_FACTOR}
    given |= {key: value for name, key, value in overrides if sumo_model(name) == model}
    params = default_params(
        model,
        scenario.spacing_m,
        speed,
        desired_speed_mps=BASELINE_SPEED_FACTOR * speed,
        overrides=given,
    )
    return {
        "follower_model": model,
        "follower_model_params": tuple(sorted(params.items())),
        "follower_native": True if is_native(controller) else None,
    }


def sumo_plant(
    scenario: Scenario,
    config_path: Path,
    out_stem: Path,
    seed: int,
    gui: bool = False,
    controller: str = "mpc",
    baseline_params: tuple[tuple[str, str, float], ...] = (),
) -> Plant:
    """The SUMO plant of ``scenario`` (paths relative to ``config_path``'s folder), its files
    validated first, writing FCD and collisions next to ``out_stem``; for a ``sumo:<model>``
    controller, its followers get that car-following model (:func:`baseline_options`)."""
    from perl_sumo.sim.sumo.baselines import is_baseline
    from perl_sumo.sim.sumo.check import check_sumo_scenario
    from perl_sumo.sim.sumo.plant import SumoPlant

    assert scenario.sumo is not None
    out_stem.parent.mkdir(parents=True, exist_ok=True)
    base_dir = Path(config_path).parent
    room = scenario.followers * scenario.spacing_m + 10.0  # the plant's default insertion point
    length = room if scenario.sumo.depart_pos_m < 0 else scenario.sumo.depart_pos_m
    check_sumo_scenario(
        scenario.sumo,
        base_dir,
        scenario.followers,
        f"{config_path}: scenarios.{scenario.name}.sumo",
        platoon_length_m=length,
        depart_lane=scenario.sumo.depart_lane,
    )
    fcd = out_stem.with_name(out_stem.name + ".fcd.xml" + (".gz" if scenario.sumo.fcd_gzip else ""))
    extra = (
        baseline_options(scenario, controller, baseline_params) if is_baseline(controller) else {}
    )
    return SumoPlant.from_scenario(
        scenario,
        base_dir,
        fcd_output=fcd,
        collision_output=out_stem.with_name(out_stem.name + ".collisions.xml"),
        seed=seed,
        gui=gui,
        **extra,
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
