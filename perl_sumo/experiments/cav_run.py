"""A CAV-traffic run (a scenario with ``sumo.cavs``) into a run folder, as every command writes one.

``perl-sumo run`` and ``perl-sumo batch`` (through
:func:`perl_sumo.experiments.execute.run_into`) hand such a scenario here instead of the
one-platoon SUMO plant: :func:`run_cav_into` runs
:func:`~perl_sumo.experiments.cav_traffic.run_cav_traffic` with SUMO's outputs next to the
folder and fills the record the caller writes:

- ``status``: ``collision`` when SUMO reports any collision (a CAV's or between two background
  vehicles: its collision output), else the run's own (``ok``, ``aborted: ...``);
- ``metrics``: the run's (:class:`~perl_sumo.experiments.cav_log.CavTrafficResult`) plus
  ``collisions`` and ``background_collisions`` (SUMO's collision output), ``cav_collisions``
  (its collisions with a CAV in them: collisions, not vehicles) and ``cav_collided_vehicles``
  (the CAVs in them); ``collided_vehicles``: every vehicle in a collision (ids);
- ``traffic``: :func:`~perl_sumo.analysis.traffic.traffic_summary` of every vehicle (``all``),
  of the CAVs (``cavs``) and the ``kpi_edges``' edgeData;
- ``steps.parquet`` (one row per CAV and step, ``platoon_id`` and ``role``; the status in its
  metadata), ``events.parquet`` (one row per manoeuvre), SUMO's ``collisions.xml``,
  ``tripinfo.xml``, ``edgedata.xml`` and, with ``sumo.fcd: all``, ``fcd.xml[.gz]`` of every
  vehicle (``sumo.fcd: platoon``: none, the CAVs are not known before they depart).

What CAV traffic cannot run is refused by :func:`check_cav_spec` before anything is written (one
line): the point-mass plant, ``--gui`` (the run steps libsumo itself), ``mpc+oracle``, an error
that varies (per vehicle, schedule, drift). The reference run (controller ``reference``) is the
same scenario at share 0 without route-file CAVs: SUMO alone.
"""

from __future__ import annotations

import dataclasses
import time
import traceback
from pathlib import Path

import sumolib

from perl_sumo import io
from perl_sumo.analysis.traffic_window import traffic_summary
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.cav_control import check_cav_run
from perl_sumo.experiments.cav_traffic import run_cav_traffic
from perl_sumo.experiments.run_files import (
    clear_run,
    publish_sumo_outputs,
    remove_unpublished,
    write_steps,
)
from perl_sumo.records import status as st
from perl_sumo.records.schema import STEPS
from perl_sumo.scenario.schema import ERROR_PRESETS, ErrorModel, Scenario
from perl_sumo.sim.sumo.check import check_sumo_scenario
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.files import defines_signals, read_sumocfg
from perl_sumo.sim.sumo.setup import fcd_suffix
from perl_sumo.sim.sumo.traffic_outputs import TrafficOutputs, traffic_files, write_additional
from perl_sumo.sim.sumo.user_options import run_settings

EVENTS = "events.parquet"
"""A CAV-traffic run's manoeuvres, one row each."""
SHARE = "sumo.cavs.share"
"""The sweep key of the CAV share."""
REFERENCE = "reference"
"""The controller name of the reference run (as :data:`perl_sumo.experiments.execute.REFERENCE`)."""


def is_cav(scenario: Scenario) -> bool:
    """Whether ``scenario`` is CAV traffic (it has ``sumo.cavs``)."""
    return scenario.sumo is not None and scenario.sumo.cavs is not None


def is_reference_point(scenario: Scenario) -> bool:
    """Whether ``scenario``'s CAV traffic has no CAV at all (share 0, no CAV vTypes): the
    reference run, whatever the controller."""
    cavs = scenario.sumo.cavs if scenario.sumo is not None else None
    return cavs is not None and cavs.share == 0 and not cavs.vtypes


def reference_scenario(scenario: Scenario) -> Scenario:
    """``scenario`` without CAVs (share 0, no CAV vTypes): what its reference run runs."""
    assert scenario.sumo is not None and scenario.sumo.cavs is not None
    cavs = dataclasses.replace(scenario.sumo.cavs, share=0.0, vtypes=())
    return dataclasses.replace(scenario, sumo=dataclasses.replace(scenario.sumo, cavs=cavs))


def check_cav_spec(
    scenario: Scenario,
    controller: str,
    error: ErrorModel,
    plant: str,
    config_path: Path | None = None,
    gui: bool = False,
) -> None:
    """A one-line :class:`ConfigError` for a CAV-traffic run that cannot run (module doc); with
    ``config_path`` (the experiment file), its SUMO files are validated too
    (:func:`check_cav_files`)."""
    where = f"scenarios.{scenario.name}.sumo.cavs"
    if config_path is not None:
        check_cav_files(scenario, config_path)
    if plant != "sumo":
        raise ConfigError(f"{where}: CAV traffic runs in SUMO, not on the {plant} plant")
    if gui:
        raise ConfigError(f"{where}: CAV traffic runs through libsumo; --gui is not supported")
    if controller == REFERENCE:
        return
    if controller.endswith(":native"):
        raise ConfigError(
            f"{where}: CAV traffic's SUMO baselines are native already: "
            f"use {controller.removesuffix(':native')!r}"
        )
    check_cav_run(scenario, controller, error)


def check_cav_files(scenario: Scenario, config_path: Path) -> None:
    """Validate ``scenario``'s SUMO files without starting SUMO
    (:func:`~perl_sumo.sim.sumo.check.check_sumo_scenario`): the configuration and its files,
    ``depart_s`` in its time range, ``cavs.vtype`` defined and ``route`` (the road of the
    report's time-space diagram) defined on the network."""
    assert scenario.sumo is not None and scenario.sumo.cavs is not None
    sumo = dataclasses.replace(scenario.sumo, vtype=scenario.sumo.cavs.vtype)
    where = f"{config_path}: scenarios.{scenario.name}.sumo"
    check_sumo_scenario(sumo, Path(config_path).parent, 0, where, depart_lane=None)


def _sumo_run(
    scenario: Scenario, folder: Path, seed: int, config_path: Path
) -> tuple[SumoRun, Path | None]:
    """SUMO's settings of the run: its outputs next to ``folder / "run"`` (the user's too:
    :func:`~perl_sumo.sim.sumo.user_options.run_settings`), the demand scale."""
    assert scenario.sumo is not None
    base_dir = Path(config_path).parent
    stem = folder / "run"
    where = f"{config_path}: scenarios.{scenario.name}.sumo"
    traffic = TrafficOutputs(
        edges=tuple(scenario.sumo.kpi_edges),
        network=True,
        period_s=scenario.sumo.kpi_period_s,
        signals=defines_signals(read_sumocfg(base_dir / scenario.sumo.sumocfg, where)),
    )
    files = traffic_files(stem, traffic)
    write_additional(traffic, files)
    user = run_settings(base_dir / scenario.sumo.sumocfg, scenario.sumo.extra_args, folder, where)
    if scenario.sumo.demand_scale != 1.0:
        scale = ("--scale", repr(float(scenario.sumo.demand_scale)))
        user["extra_args"] = scale + user["extra_args"]
    run = SumoRun(
        traffic=traffic,
        traffic_files=files,
        collision_output=stem.with_name("run.collisions.xml"),
        seed=seed,
        **user,
    )
    fcd = None
    if scenario.sumo.fcd == "all":
        fcd = stem.with_name("run" + fcd_suffix(scenario.sumo))
    return run, fcd


def collisions(path: Path) -> list[tuple[str, str]]:
    """``(collider, victim)`` of every collision in SUMO's collision output ``path``."""
    return [(str(c.collider), str(c.victim)) for c in sumolib.xml.parse(str(path), "collision")]


def run_cav_into(
    scenario: Scenario,
    controller: str,
    error: ErrorModel,
    error_name: str,
    seed: int,
    config_path: Path,
    folder: Path,
    record: dict,
) -> list[str]:
    """Run CAV traffic into ``folder`` (module doc), filling ``record`` (its writer's; not
    written here); returns the CAVs' ids. SUMO's outputs are left as ``folder/run.<name>`` for
    the caller to publish; an exception is the caller's to record."""
    assert scenario.sumo is not None
    base_dir = Path(config_path).parent
    if controller == REFERENCE:
        scenario, controller, error = reference_scenario(scenario), "mpc", ERROR_PRESETS["none"]
    run, fcd = _sumo_run(scenario, folder, seed, config_path)
    t0 = time.perf_counter()
    result = run_cav_traffic(scenario, controller, error, seed, error_name, base_dir, run, fcd)
    wall_s = time.perf_counter() - t0
    status, metrics = result.status, dict(result.metrics)
    message = result.message
    collided = collisions(folder / "run.collisions.xml") if run.collision_output else []
    cav_ids = set(result.steps["vehicle_id"])
    background = sum(a not in cav_ids and b not in cav_ids for a, b in collided)
    metrics["collisions"] = float(len(collided))
    metrics["background_collisions"] = float(background)
    metrics["cav_collisions"] = float(len(collided) - background)  # (the output's, every step)
    in_them = {v for pair in collided for v in pair}
    metrics["cav_collided_vehicles"] = float(len(in_them & cav_ids))
    record["collided_vehicles"] = sorted(in_them)
    if collided and st.kind(status) == st.OK:
        status = st.COLLISION
        message = f"collision: {len(collided)} collision(s) in SUMO, {background} without a CAV"
    write_steps(folder / STEPS, result.steps, status)
    result.events.to_parquet(folder / EVENTS, index=False)
    record["outputs"] |= {"steps": STEPS, "events": EVENTS}
    record["status"] = status
    if message:
        record["message"] = message
    record["metrics"] = metrics
    assert scenario.sumo is not None
    simulated_s = (
        round((scenario.sumo.depart_s + scenario.duration_s) / scenario.dt_s) * scenario.dt_s
    )
    record["simulated_s"] = simulated_s
    record["loop_wall_s"] = wall_s
    record["startup_s"] = 0.0
    record["realtime_factor"] = simulated_s / wall_s if wall_s > 0 else float("nan")
    return sorted(cav_ids)


def run_cav_folder(
    scenario: Scenario,
    controller: str,
    error: ErrorModel,
    error_name: str,
    seed: int,
    config_path: Path,
    folder: Path,
    record: dict,
    strict: bool = False,
) -> Exception | None:
    """:func:`run_cav_into` into ``folder`` (an earlier run's outputs removed first), SUMO's
    outputs then published whole (:func:`~perl_sumo.experiments.run_files.
    publish_sumo_outputs`) and the record's ``traffic`` read from them; returns the exception
    that failed the run (recorded ``failed`` with its traceback), or None. With ``strict``, bad
    input (:class:`ConfigError`) is raised, as is an output folder without room, and the
    folder cleared: no record. The record is the caller's to write."""
    problem: Exception | None = None
    cav_ids: list[str] = []
    clear_run(folder)
    (folder / EVENTS).unlink(missing_ok=True)
    stop: Exception | None = None
    try:
        args = (controller, error, error_name, seed, config_path)
        cav_ids = run_cav_into(scenario, *args, folder, record)
    except Exception as exc:  # recorded, and the other runs go on
        problem = exc
        if (strict and isinstance(exc, ConfigError)) or io.no_room(exc):
            stop = exc
        record["status"] = st.failed(f"{type(exc).__name__}: {exc}".splitlines()[0])
        record["message"] = traceback.format_exc()
    if stop is None:
        stop = publish_sumo_outputs(folder, record)
    if stop is not None:  # the user's to fix (input, or room): no record, no outputs
        clear_run(folder)
        (folder / EVENTS).unlink(missing_ok=True)
        remove_unpublished(folder)
        raise stop
    if "steps" not in record["outputs"]:  # cut short or failed: no events without the log
        (folder / EVENTS).unlink(missing_ok=True)
        record["outputs"].pop("events", None)
    (folder / "run.traffic.add.xml").unlink(missing_ok=True)  # an input of SUMO, ours
    if "tripinfo" in record["outputs"]:
        record["traffic"] = cav_traffic(scenario, folder, record["outputs"], cav_ids)
    return problem


def cav_traffic(scenario: Scenario, folder: Path, outputs: dict, cav_ids: list[str]) -> dict:
    """The record's ``traffic`` of a CAV-traffic run
    (:func:`~perl_sumo.analysis.traffic_window.traffic_summary`): every vehicle's (``all``), the
    CAVs' (``cavs``; none at share 0), the ``kpi_edges``' (``edges``) and the measurement
    ``window`` from ``sumo.depart_s`` (the warm-up before it left out; ``kpi_window_s`` long,
    ``kpi_sections``' flows)."""
    assert scenario.sumo is not None
    out = traffic_summary(
        folder,
        outputs,
        cav_ids,
        control_start_s=scenario.sumo.depart_s,
        window_length_s=scenario.sumo.kpi_window_s,
        sections=scenario.sumo.kpi_sections,
    )
    if "platoon" in out:
        out["cavs"] = out.pop("platoon")
    return out
