"""One closed-loop run: plant state -> MPC -> residual -> actuation error -> plant, logged per step.

:func:`run` assembles a run from the scenario (the plant, unless given, and one platoon's
controller, learner, sensor, link and actuation error: :class:`~perl_sumo.experiments.
platoon_control.ControlledPlatoon`), runs it (:class:`~perl_sumo.experiments.loop.RunLoop`,
whose module doc says how a run ends early) and turns its step log into a :class:`RunResult`.

The loop can be made realistic by the scenario (every default keeps the paper's ideal loop):
vehicle limits in the plant, noisy or late measurements (:mod:`perl_sumo.sim.sensing`), delay
and loss on the radio link with a local fallback (:mod:`perl_sumo.sim.comms`), and errors that
change in time or per vehicle (:mod:`perl_sumo.sim.actuation`). The MPC and the learners see
what the controller receives; the log and the metrics keep the true states.

The step log has one row per vehicle (0 = leader, 1..I followers) and time t_0..t_K: the state
measured at that time, its reference, and the commands computed from it (none at t_K, none for
the leader). So that it joins with SUMO's FCD by (time, id), it also has ``sumo_time_s`` (SUMO's
time stamp of the state; the plant time for the point-mass plant), ``vehicle_id`` (SUMO's id;
``leader``, ``f1``..``fI`` for the point-mass plant), ``edge`` and ``lane`` (SUMO's; empty for
the point-mass plant) and ``road_pos_m``, a position along the road common to all vehicles
(``p_m`` plus the plant's ``road_offset_m``: along the leader's route from its start in SUMO).
Its ``a_mps2`` at t is the acceleration applied over the coming step [t, t + dt] (the model's
a_k, eq. 1), so it equals SUMO's FCD ``acceleration`` at t + dt (SUMO's is over the step that
ended at t); speeds and positions agree at the same time.
What the plant can do and report is declared by it (:class:`~perl_sumo.platoon.plant.Plant`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from perl_sumo.analysis.metrics import run_metrics
from perl_sumo.analysis.spacing import common_rules, policy_metrics
from perl_sumo.control.mpc import PlatoonMPC
from perl_sumo.control.reference import make_reference
from perl_sumo.control.residual import Residual, make_residual
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.loop import RunLoop
from perl_sumo.experiments.platoon_control import (
    CarFollowingController,
    ControlledPlatoon,
    Controller,
    MPCController,
)
from perl_sumo.experiments.step_log import StepLog
from perl_sumo.experiments.step_timing import loop_timing
from perl_sumo.experiments.threads import run_threads
from perl_sumo.platoon.model import platoon_model
from perl_sumo.platoon.plant import Plant
from perl_sumo.records import status as run_status
from perl_sumo.scenario.controllers import check_controller
from perl_sumo.scenario.mpc_bounds import mpc_bounds
from perl_sumo.scenario.schema import ErrorModel, Scenario
from perl_sumo.sim.actuation import ActuationError
from perl_sumo.sim.comms import Network
from perl_sumo.sim.pointmass import PointMassPlant
from perl_sumo.sim.sensing import Sensor
from perl_sumo.sim.sumo.baselines import is_baseline

MPCFactory = Callable[..., PlatoonMPC]
"""Builds a platoon's MPC as ``factory(cfg, dt_s, n_followers, cutin_rows=..., dynamics=...,
bounds=...)`` (:class:`~perl_sumo.control.mpc.PlatoonMPC`'s own arguments): e.g. one that
records its QPs, ``functools.partial(PlatoonMPC, record=qps)``."""
STREAMS = 6
"""Independent random streams of a run's seed: actuation noise, learner, sensors, uplink,
downlink, radars (the first two as they always were)."""


@dataclass
class RunResult:
    """What a run leaves: its identity, the step log and the metrics."""

    scenario: str
    """The scenario's name."""
    controller: str
    """The controller (``mpc``, ``mpc+q``, ``mpc+nn``, ``mpc+oracle``, ``sumo:<model>``)."""
    error: str
    """The injected error's name."""
    seed: int
    """The run's seed (actuation noise, learners, sensors, links and SUMO's ``--seed``)."""
    status: str
    """The vocabulary of :mod:`perl_sumo.records.status`: ``ok``; ``collision`` when a
    follower's gap to its predecessor's rear went below 0; ``diverged``; ``aborted: <reason>``
    when the plant ended the run early otherwise."""
    steps: pd.DataFrame
    """The step log: one row per vehicle (0 leader, 1..I followers) and logged time t_0..t_K
    (plant time ``time_s`` and ``sumo_time_s``, SUMO ids, lane, edge, road position; measured
    and reference p/v/a, spacing; MPC, sent and applied commands, residual; solver status and
    times; limits, link losses and fallback where active)."""
    metrics: dict[str, float]
    """The run's metrics, keyed by name with unit: Table 1's (``CAE_p`` [m], ``CAE_v`` [m/s],
    ``MAE_p``, ``MAE_v``), minimum spacing, violations, solver counts, both spacing policies'
    ``CAE_s_*``, limit and link counts (:mod:`perl_sumo.analysis`)."""
    timing: dict[str, float] = field(default_factory=dict)
    """Wall time [s] of the run's parts, summed over its steps: ``reference`` (references and
    predictions of the leader and cut-ins), ``mpc`` (or the SUMO baseline's speed), ``residual``
    (command and learning), ``actuation`` (the link's downlink and the injected error), ``log``
    (the step log's writes of the step's commands and solver figures), ``plant``
    (``plant.step``), ``steps`` (their number), ``loop`` (the whole loop from ``plant.reset`` to
    the last step: the parts plus logging the new state and bookkeeping), ``worst_step_s`` (the
    wall time of the slowest control step: all of a step but ``plant.step``),
    ``worst_step_time_s`` (the simulated time at which it began; 0 if no step ran) and
    ``finish`` (the step log's DataFrame and the metrics, once)."""
    message: str = ""
    """What ended the run early, in the loop's words (where and when it collided, which vehicle
    left), or why an ``ok`` run ended before its duration (the leader arrived at the end of its
    route); empty for an ``ok`` run that reached its duration."""
    step_timing: dict[str, np.ndarray] = field(default_factory=dict)
    """The parts of :attr:`timing` per control step [s], arrays of length ``steps``:
    ``reference``, ``mpc``, ``residual``, ``actuation``, ``log``, ``plant`` and ``other`` (the
    rest of the step's iteration: logging the new state and the loop's bookkeeping)."""
    plant_info: dict[str, float] = field(default_factory=dict)
    """What the plant reports beyond the step log (SUMO: ``t0_sumo_s``, the SUMO time at which
    control started, ``start_wait_s``, ``formation_wait_s``, ``insert_retries``,
    ``sumo_collisions``, ``red_light_violations``; see
    :attr:`~perl_sumo.sim.sumo.plant.SumoPlant.plant_info`); empty for the point-mass plant."""
    traffic: dict = field(default_factory=dict)
    """The corridor KPIs of a SUMO run, as in its record's ``traffic``
    (:func:`perl_sumo.analysis.traffic.traffic_summary`: ``all`` and ``platoon`` trips, and
    ``edges``); filled by :func:`perl_sumo.run` (``ps.run``), empty from this module's
    :func:`run` and for the point-mass plant."""


@run_threads()
def run(
    scenario: Scenario,
    controller: str,
    error: ErrorModel,
    seed: int = 0,
    error_name: str = "custom",
    plant: Plant | None = None,
    *,
    mpc_factory: MPCFactory | None = None,
) -> RunResult:
    """Run ``scenario`` with ``controller`` under the injected ``error`` for one ``seed``.

    The seed's generator is split into independent streams (:data:`STREAMS`), so every
    controller meets the same noise sequence for the same seed. ``plant`` defaults to the
    point-mass plant (:meth:`~perl_sumo.sim.pointmass.PointMassPlant.from_scenario`);
    ``mpc_factory`` builds the MPC (default :class:`~perl_sumo.control.mpc.PlatoonMPC`; a
    benchmark's records its QPs). The run uses one BLAS thread (``PERL_SUMO_BLAS_THREADS``
    overrides it: :mod:`perl_sumo.experiments.threads`).
    """
    loop = assemble(scenario, controller, error, seed, error_name, plant, mpc_factory=mpc_factory)
    loop.run()
    return loop_result(scenario, controller, error_name, seed, loop.plant, loop)


def assemble(
    scenario: Scenario,
    controller: str,
    error: ErrorModel,
    seed: int = 0,
    error_name: str = "custom",
    plant: Plant | None = None,
    *,
    mpc_factory: MPCFactory | None = None,
    residual: Residual | None = None,
) -> RunLoop:
    """The :class:`RunLoop` that :func:`run` runs, not yet started: the plant (the point-mass
    plant unless given) and the scenario's platoon under ``controller``, its streams split from
    ``seed`` (:data:`STREAMS`). ``residual`` replaces the controller's residual learner (the
    Gymnasium environment's agent, :mod:`perl_sumo.envs`)."""
    learner_name = check_controller(controller)
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(STREAMS)]
    if plant is None:
        plant = PointMassPlant.from_scenario(scenario)
    platoon = _platoon(
        scenario, controller, learner_name, error, error_name, plant, rngs, mpc_factory, residual
    )
    return RunLoop(plant, [platoon], scenario.steps, scenario.dt_s, scenario.mpc.limits.v_max_mps)


def _platoon(
    scenario: Scenario,
    controller: str,
    learner_name: str,
    error: ErrorModel,
    error_name: str,
    plant: Plant,
    rngs: list[np.random.Generator],
    mpc_factory: MPCFactory | None,
    residual: Residual | None = None,
) -> ControlledPlatoon:
    """The scenario's platoon under ``controller`` on ``plant``: its controller, learner,
    actuation error, sensor, link and step log (the streams of ``rngs`` in their order)."""
    noise_rng, learner_rng, sensor_rng, up_rng, down_rng, radar_rng = rngs
    n, K, dt = scenario.followers, scenario.steps, scenario.dt_s
    caps, where = plant.capabilities, f"scenarios.{scenario.name}"
    reference = make_reference(scenario)
    actuator = ActuationError(
        error, noise_rng, n, scenario.duration_s, f"error '{error_name}' in {scenario.name}"
    )
    # The controller's lag model (g in a+ = g (u - v)), also used to turn a SUMO model's speed
    # into a command; a baseline needs no MPC.
    model = platoon_model(dt, scenario.mpc_dynamics())
    chosen: Controller
    if is_baseline(controller):
        if not caps.car_following:
            raise ConfigError(
                f"controller '{controller}' (SUMO's car-following) needs the SUMO "
                f"plant: give the scenario a sumo block"
            )
        chosen = CarFollowingController(plant.follow_speeds, dt, model.gain)
    else:
        make = PlatoonMPC if mpc_factory is None else mpc_factory
        mpc = make(
            scenario.mpc,
            dt,
            n,
            cutin_rows=caps.traffic,
            dynamics=scenario.mpc_dynamics(),
            bounds=mpc_bounds(scenario),
        )
        chosen = MPCController(mpc, reference, dt, model.gain)
    if residual is None:
        residual = make_residual(learner_name, scenario, actuator, learner_rng)
    sensor = Sensor(scenario.sensing, sensor_rng) if scenario.sensing.active else None
    network = None
    if scenario.comms.active:
        lengths = np.array(scenario.lengths_m())
        streams = (up_rng, down_rng, radar_rng)
        network = Network(scenario.comms, n, K, model, scenario.vehicle_limits, lengths, streams)
    if scenario.vehicle_limits.enabled and not caps.vehicle_limits:
        raise ConfigError(
            f"{where}.vehicle_limits: this plant ({type(plant).__name__}) does not apply "
            f"vehicle limits"
        )
    return ControlledPlatoon(
        chosen, reference, residual, actuator, StepLog(K, n), sensor, network, caps.vehicle_limits
    )


def loop_result(
    scenario: Scenario,
    controller: str,
    error_name: str,
    seed: int,
    plant: Plant,
    loop: RunLoop,
) -> RunResult:
    """The ended ``loop``'s step log, metrics and timings as a :class:`RunResult` (what
    :func:`run` returns; the Gymnasium environment's episode too)."""
    clock = time.perf_counter
    t_finish = clock()
    sums, step_timing = loop_timing(loop.stamps, loop.closed_s, scenario.dt_s)
    worst = {key: sums.pop(key) for key in ("worst_step_s", "worst_step_time_s")}
    timing = sums | {"loop": loop.closed_s - loop.started_s}
    (platoon,) = loop.platoons
    ids = list(plant.ids)
    steps, own = platoon.finish(loop.rows, scenario.dt_s, ids, plant.t0_sumo_s, plant.road_offset_m)
    metrics = run_metrics(steps, scenario.mpc.limits)
    metrics |= policy_metrics(steps, *common_rules(scenario))  # both policies, side by side
    metrics |= own
    # 0 where SUMO drove the followers itself (a native baseline): no error, no lag applied.
    metrics["error_applied"] = float(not plant.capabilities.native_followers)
    timing.update(worst)  # (the keys in the order they always had)
    timing["finish"] = clock() - t_finish
    report = plant.report()
    metrics |= report.metrics
    return RunResult(
        scenario.name,
        controller,
        error_name,
        seed,
        run_status.from_loop(loop.status),
        steps,
        metrics,
        timing,
        message=loop.ended if loop.status == run_status.OK else loop.status,
        step_timing=step_timing,
        plant_info=dict(report.info),
    )
