"""One resolved run into a folder, and its record: the one run executor of every command.

``perl-sumo paper``, ``run`` and ``batch`` (local and dask executors) all call :func:`run_into`,
so every run leaves the same files, whichever command started it:

- ``record.json``: identity, resolved config (what the run id hashes), versions, status (one of
  :mod:`perl_sumo.records.status`: ``ok``, ``collision``, ``diverged``, ``aborted: ...``,
  ``failed: ...``), metrics (Table 1's, :mod:`perl_sumo.analysis.safety`'s and the plant's
  counts), ``realtime_factor`` (simulated seconds per wall second of the control loop, from
  the first control step to the last) beside ``startup_s`` (what came before it: the learners'
  set-up and, in SUMO, start-up, warm-up and the platoon's insertion or formation), in SUMO
  ``placement`` (:attr:`perl_sumo.sim.sumo.plant.SumoPlant.plant_info`: the
  SUMO time at which control started, ``t0_sumo_s``, its wait after ``depart_s``, the take-over's
  formation wait, insertion retries, SUMO's collision and red-light counts), part timings,
  output files, wall time, real-time factor and peak memory; written last;
- ``steps.parquet``: the step log of :mod:`perl_sumo.experiments.runner`, with the run's status
  under the key ``status`` of the file's metadata;
- in SUMO, SUMO's own ``fcd.xml[.gz]``, ``collisions.xml``, ``tripinfo.xml`` (emissions device
  on every vehicle) and, for a scenario's ``kpi_edges``, ``edgedata.xml``; the record's
  ``traffic`` holds their KPIs (:func:`perl_sumo.analysis.traffic_window.traffic_summary`).

:func:`execute` runs into ``runs/.<id>.partial`` and renames it to ``runs/<id>`` when the run
has ended, so an interrupted run never leaves a half-written result;
:func:`perl_sumo.experiments.run_files.is_complete` says whether a run folder holds a whole run
(a resume redoes any other).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from perl_sumo import io
from perl_sumo.analysis.safety import extended_metrics
from perl_sumo.analysis.traffic_window import traffic_summary
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.cav_run import is_cav, run_cav_folder
from perl_sumo.experiments.provenance import peak_rss_mb, versions
from perl_sumo.experiments.run_files import (
    clear_run,
    publish_sumo_outputs,
    remove_unpublished,
    write_steps,
)
from perl_sumo.experiments.runner import RunResult, run
from perl_sumo.platoon.plant import Plant
from perl_sumo.records import schema
from perl_sumo.records import status as st
from perl_sumo.records.files import write_record
from perl_sumo.records.schema import RECORD, STEPS
from perl_sumo.scenario.controllers import CONTROLLERS
from perl_sumo.scenario.mpc_bounds import mpc_bounds
from perl_sumo.scenario.schema import ERROR_PRESETS, ErrorModel, Scenario
from perl_sumo.sim.pointmass import PointMassPlant
from perl_sumo.sim.sumo.plant import SumoPlant
from perl_sumo.sim.sumo.setup import sumo_plant

PLANTS = ("sumo", "pointmass")
REFERENCE = "reference"
"""The controller name of the no-platoon reference run (:func:`reference_spec`)."""
REFERENCE_LOOP = "sumo:krauss:native"
"""What the loop runs for it: SUMO drives the followers natively with its default model."""


@dataclass(frozen=True)
class RunSpec:
    """One run, fully resolved."""

    experiment: str
    """The experiment it belongs to (``paper`` for ``perl-sumo paper``, ``run`` for
    ``perl-sumo run``)."""
    scenario: Scenario
    """The scenario, any sweep applied."""
    controller: str
    """``mpc``, ``mpc+q``, ``mpc+nn``, ``mpc+oracle`` or ``sumo:<model>[:native]``."""
    error_name: str
    """The injected error's name."""
    error: ErrorModel
    """The injected error."""
    seed: int
    """The run's seed."""
    plant: str
    """``sumo`` or ``pointmass``."""
    params: tuple[tuple[str, float], ...]
    """The sweep values of this run (empty without a sweep)."""
    config_path: str
    """The experiment file (a scenario's SUMO files are relative to its folder)."""
    baseline_params: tuple[tuple[str, str, float], ...] = ()
    """vType overrides for SUMO baselines (see ``Experiment.baseline_params``)."""
    gui: bool = False
    """Watch the run in sumo-gui (TraCI); does not change the numbers."""

    @property
    def resolved(self) -> dict:
        """Everything that determines the run's numbers (what the hash covers)."""
        scenario = dataclasses.asdict(self.scenario)
        if scenario["sumo"] is not None and scenario["sumo"]["cavs"] is None:
            del scenario["sumo"]["cavs"]  # no CAVs: the hash of before sumo.cavs existed
        if scenario["sumo"] is not None and scenario["sumo"]["demand_scale"] == 1.0:
            del scenario["sumo"]["demand_scale"]  # the files' demand: the hash of before the key
        out = {
            "scenario": scenario,
            "controller": self.controller,
            "error": dataclasses.asdict(self.error),
            "seed": self.seed,
            "plant": self.plant,
        }
        if self.controller.startswith("sumo:"):  # not the reference: SUMO's defaults
            out["baseline_params"] = [list(t) for t in self.baseline_params]
        return out

    @property
    def run_id(self) -> str:
        """``<scenario>__<error>__<controller>__seed<S>__<hash of resolved>``."""
        digest = hashlib.sha256(
            json.dumps(self.resolved, sort_keys=True, default=str).encode()
        ).hexdigest()[:10]
        name = run_name(self.scenario.name, self.error_name, self.controller, self.seed)
        return f"{name}__{digest}"


def run_name(scenario: str, error: str, controller: str, seed: int) -> str:
    """A run's readable name: ``<scenario>__<error>__<controller>__seed<S>``."""
    return f"{scenario}__{error}__{controller.replace('+', '-').replace(':', '-')}__seed{seed}"


def reference_spec(
    experiment: str,
    scenario: Scenario,
    seed: int,
    params: tuple[tuple[str, float], ...],
    config_path: str,
) -> RunSpec:
    """The no-platoon reference run of ``scenario`` and ``seed``: the same SUMO configuration,
    seed and platoon vehicles (same departure or take-over, same leader), the followers driven
    by SUMO's default car-following model (Krauss with the scenario vType's own parameters, no
    control, no injected error); controller ``reference``, error ``none``."""
    return RunSpec(
        experiment,
        scenario,
        REFERENCE,
        "none",
        ERROR_PRESETS["none"],
        seed,
        "sumo",
        params,
        config_path,
    )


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


def base_record(spec: RunSpec) -> dict:
    """The record of ``spec`` before it has run (:func:`perl_sumo.records.schema.blank`:
    status ``failed``, no metrics)."""
    return schema.blank(
        run_id=spec.run_id,
        experiment=spec.experiment,
        scenario=spec.scenario.name,
        controller=spec.controller,
        error=spec.error_name,
        seed=spec.seed,
        plant=spec.plant,
        # the experiment file the run came from: its scenario's relative paths (sumo.sumocfg)
        # are relative to this file's folder, so the report finds the run's SUMO inputs
        config_file=str(Path(spec.config_path).resolve()),
        params=dict(spec.params),
        config=spec.resolved,
        versions=versions(),
    )


def _sumo_plant(spec: RunSpec, folder: Path, controller: str, reference: bool) -> SumoPlant:
    """The SUMO plant of ``spec``, its outputs next to ``folder / "run"``."""
    return sumo_plant(
        spec.scenario,
        Path(spec.config_path),
        folder / "run",
        spec.seed,
        gui=spec.gui,
        controller=controller,
        baseline_params=spec.baseline_params,
        reference=reference,
    )


def run_into(spec: RunSpec, folder: Path, strict: bool = False) -> dict:
    """Run ``spec`` with its outputs in ``folder`` (created if missing; an earlier run's
    outputs in it are removed first); return the record.

    Writes ``steps.parquet``, in SUMO ``fcd.xml[.gz]`` and ``collisions.xml`` and, last,
    ``record.json``. An exception inside the run is recorded as ``failed`` (status and
    traceback), not raised; with ``strict``, a :class:`ConfigError` (bad input, e.g. a SUMO
    file that does not validate) is raised again and no record is written (bad input found
    before the plant is built leaves an earlier run in ``folder`` untouched). The SUMO plant
    is closed whatever happens, so that another run can start in the same process (``paper``,
    a reused batch worker and a dask worker run many runs in sequence).
    """
    return run_into_result(spec, folder, strict)[0]


def run_into_result(
    spec: RunSpec, folder: Path, strict: bool = False
) -> tuple[dict, RunResult | None, Exception | None]:
    """:func:`run_into` for the Python API: the record, the loop's :class:`RunResult` (``None``
    when the run failed before it ended) and the exception that failed it (``None`` if none),
    the record written unless :func:`run_into` would raise."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    record = base_record(spec)
    t0 = time.perf_counter()
    if is_cav(spec.scenario):  # CAV traffic: many platoons (cav_run), not the one-platoon plant
        args = (spec.controller, spec.error, spec.error_name, spec.seed, Path(spec.config_path))
        failure = run_cav_folder(spec.scenario, *args, folder, record, strict)
        record["wall_time_s"] = time.perf_counter() - t0
        record["peak_rss_mb"] = peak_rss_mb()
        write_record(folder, record)
        return record, None, failure
    plant: Plant | None = None
    sim: SumoPlant | None = None  # the same plant, when it is SUMO's
    result: RunResult | None = None
    problem: Exception | None = None  # what failed the run (recorded)
    stop: Exception | None = None  # bad input (strict), or an output folder without room
    cleared = False  # whether an earlier run's outputs have been removed
    try:
        reference = spec.controller == REFERENCE
        controller = REFERENCE_LOOP if reference else spec.controller
        if reference and spec.plant != "sumo":
            raise ConfigError("the reference run needs the SUMO plant (a sumo block)")
        sim = _sumo_plant(spec, folder, controller, reference) if spec.plant == "sumo" else None
        plant = sim if sim is not None else PointMassPlant.from_scenario(spec.scenario)
        # only now: bad input found above leaves an earlier run in the folder as it was
        cleared = clear_run(folder)
        t_loop = time.perf_counter()
        result = run(spec.scenario, controller, spec.error, spec.seed, spec.error_name, plant=plant)
        loop_wall_s = time.perf_counter() - t_loop - result.timing.get("finish", 0.0)
        counts = dict(plant.report().counts)  # the plant's safety counts
        status = st.with_plant_collisions(st.from_loop(result.status), counts.get("collisions", 0))
        scen = spec.scenario
        thresholds = {}
        if scen.sumo is not None:
            thresholds = {
                "near_miss_gap_m": scen.sumo.near_miss_gap_m,
                "near_miss_ttc_s": scen.sumo.near_miss_ttc_s,
            }
        safety = extended_metrics(result.steps, scen.dt_s, scen.vehicle_length_m, **thresholds)
        metrics = result.metrics | safety | counts
        write_steps(folder / STEPS, result.steps, status)
        record["outputs"]["steps"] = STEPS
        record["status"] = status
        if result.message:
            record["message"] = result.message  # the loop's own words (e.g. where it collided)
        elif status == st.COLLISION:
            record["message"] = (
                f"the plant counted {counts['collisions']} collision(s) of a platoon vehicle"
            )
        bounds = mpc_bounds(scen) if spec.controller in CONTROLLERS else None
        if bounds is not None:  # what the MPC planned with, not mpc.limits' defaults
            record["mpc_bounds"] = bounds.as_record()
        if sim is not None and sim.run.follower_model is not None:
            record["baseline_vtype"] = {
                "carFollowModel": sim.run.follower_model,
                **dict(sim.run.follower_model_params),
            }
        record["metrics"] = metrics
        if result.plant_info:  # SUMO: when control started, the waits, SUMO's own counts
            record["placement"] = dict(result.plant_info)
        record["timing"] = {"run": dict(result.timing)}
        if plant.timing:  # the plant's own parts (SUMO's step, reads, writes, reset)
            record["timing"]["plant"] = dict(plant.timing)
        simulated_s = float(result.timing.get("steps", 0)) * spec.scenario.dt_s
        # the control loop alone: SUMO's start-up, warm-up and the platoon's insertion or
        # formation (the plant's reset) and the learners' set-up are the run's start-up
        reset_s = float(record["timing"].get("plant", {}).get("reset", 0.0))
        control_wall_s = float(result.timing.get("loop", loop_wall_s)) - reset_s
        record["simulated_s"] = simulated_s
        record["loop_wall_s"] = loop_wall_s
        record["startup_s"] = loop_wall_s - control_wall_s
        record["realtime_factor"] = simulated_s / control_wall_s if control_wall_s > 0 else math.nan
    except Exception as exc:  # recorded, and the other runs go on
        problem = exc
        if (strict and isinstance(exc, ConfigError)) or io.no_room(exc):
            stop = exc
        if stop is None or cleared:  # bad input found before the plant: the folder as it was
            cleared = clear_run(folder)
        record["status"] = st.failed(f"{type(exc).__name__}: {exc}".splitlines()[0])
        record["message"] = traceback.format_exc()
    finally:
        if plant is not None:  # runner.run closes it too; this covers a failure before that
            plant.close()
    if stop is None:
        stop = publish_sumo_outputs(folder, record)
    if stop is not None:  # the user's to fix (input, or room): no record, no outputs
        if cleared:
            clear_run(folder)
        remove_unpublished(folder)
        raise stop
    (folder / "run.traffic.add.xml").unlink(missing_ok=True)  # an input of SUMO, ours
    if "tripinfo" in record["outputs"]:
        platoon = [] if plant is None else [str(i) for i in plant.ids]
        sumo = spec.scenario.sumo
        record["traffic"] = traffic_summary(
            folder,
            record["outputs"],
            platoon,
            control_start_s=(record.get("placement") or {}).get("t0_sumo_s"),
            window_length_s=None if sumo is None else sumo.kpi_window_s,
            sections=() if sumo is None else sumo.kpi_sections,
        )
    record["wall_time_s"] = time.perf_counter() - t0
    record["peak_rss_mb"] = peak_rss_mb()
    write_record(folder, record)
    return record, result, problem


def partial_dir(runs_dir: Path, spec: RunSpec) -> Path:
    """Where ``spec`` runs before it is published: ``runs_dir/.<id>.partial``."""
    return io.child(runs_dir, f".{spec.run_id}.partial")


def final_dir(runs_dir: Path, spec: RunSpec) -> Path:
    """Where ``spec``'s finished run lives: ``runs_dir/<id>`` (always inside ``runs_dir``)."""
    return io.child(runs_dir, spec.run_id)


def publish(runs_dir: Path, spec: RunSpec, partial: Path) -> None:
    """Replace ``runs_dir/<id>`` by the finished ``partial`` folder."""
    final = final_dir(runs_dir, spec)
    shutil.rmtree(final, ignore_errors=True)
    partial.rename(final)


def execute(spec: RunSpec, runs_dir: Path, publishing: Callable[[], bool] = lambda: True) -> dict:
    """Run ``spec`` into ``runs_dir/.<id>.partial`` and move it to ``runs_dir/<id>`` when done,
    if ``publishing()`` still says so then (else the partial folder is removed and
    :class:`Unpublished` raised: a local worker whose batch process died).

    Returns the record; an exception is recorded as ``failed``.
    """
    partial = partial_dir(runs_dir, spec)
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    record = run_into(spec, partial)
    if not publishing():
        shutil.rmtree(partial, ignore_errors=True)
        raise Unpublished(f"{spec.run_id}: not published (its batch process is gone)")
    publish(runs_dir, spec, partial)
    return record


class Unpublished(RuntimeError):
    """A finished run that was not published (:func:`execute`'s ``publishing`` said no)."""


def write_run(runs_dir: Path, spec: RunSpec, files: dict[str, bytes]) -> None:
    """Write a run's ``files`` (relative path -> content, ``record.json`` among them) into
    ``runs_dir/.<id>.partial`` and rename that to ``runs_dir/<id>``: what :func:`execute` leaves,
    for runs made elsewhere (a dask worker)."""
    partial = partial_dir(runs_dir, spec)
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    for name, data in sorted(files.items(), key=lambda kv: kv[0] == RECORD):  # record last
        path = io.inside(partial, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        io.atomic_write(path, functools.partial(_write_bytes, data=data))
    publish(runs_dir, spec, partial)


def _write_bytes(path: Path, data: bytes) -> None:
    path.write_bytes(data)


def failed_record(
    runs_dir: Path, spec: RunSpec, exc: BaseException, why: str = "worker died"
) -> dict:
    """Record a run whose worker never returned (it died, or the result was lost)."""
    record = base_record(spec) | {
        "status": st.failed(f"{why}: {exc}".splitlines()[0]),
        "message": repr(exc),
    }
    final = final_dir(runs_dir, spec)
    shutil.rmtree(final, ignore_errors=True)  # a half-written earlier attempt must not stay
    final.mkdir(parents=True, exist_ok=True)
    write_record(final, record)
    shutil.rmtree(partial_dir(runs_dir, spec), ignore_errors=True)
    return record
