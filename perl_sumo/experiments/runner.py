"""One closed-loop run: plant state -> MPC -> residual -> actuation error -> plant, logged per step.

A run ends early (status ``aborted: ...``, the log kept up to that step) when the plant raises
:class:`PlantError` or a follower's speed exceeds 3 x ``v_max`` (the platoon diverged); a
collision (a gap to the predecessor's rear below 0) ends it with status ``collision``, the
colliding state logged.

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
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from perl_sumo.analysis.metrics import run_metrics
from perl_sumo.analysis.spacing import common_rules, policy_metrics
from perl_sumo.control.mpc import MPCStep, PlatoonMPC
from perl_sumo.control.reference import (
    MeasuredLeaderReference,
    ProfileReference,
    make_reference,
    predict_ahead,
)
from perl_sumo.control.residual import make_residual
from perl_sumo.errors import ConfigError, PlantError
from perl_sumo.experiments import status as run_status
from perl_sumo.experiments.step_log import step_table
from perl_sumo.experiments.step_timing import loop_timing
from perl_sumo.experiments.threads import run_threads
from perl_sumo.platoon.model import platoon_model
from perl_sumo.platoon.plant import Plant
from perl_sumo.platoon.state import Collision, PlatoonState
from perl_sumo.scenario.controllers import check_controller
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import ErrorModel, Scenario
from perl_sumo.sim.actuation import ActuationError
from perl_sumo.sim.comms import Network
from perl_sumo.sim.pointmass import PointMassPlant
from perl_sumo.sim.sensing import Sensor
from perl_sumo.sim.sumo.baselines import is_baseline, speed_command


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
    """The vocabulary of :mod:`perl_sumo.experiments.status`: ``ok``; ``collision`` when a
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
    left); empty for ``ok``."""
    step_timing: dict[str, np.ndarray] = field(default_factory=dict)
    """The parts of :attr:`timing` per control step [s], arrays of length ``steps``:
    ``reference``, ``mpc``, ``residual``, ``actuation``, ``log``, ``plant`` and ``other`` (the
    rest of the step's iteration: logging the new state and the loop's bookkeeping)."""
    plant_info: dict = field(default_factory=dict)
    """What the plant reports beyond the step log (SUMO: ``t0_sumo_s``, the SUMO time at which
    control started, ``start_wait_s``, ``formation_wait_s``, ``insert_retries``,
    ``sumo_collisions``, ``red_light_violations``; see
    :attr:`~perl_sumo.sim.sumo.plant.SumoPlant.plant_info`); empty for the point-mass plant."""


@run_threads()
def run(
    scenario: Scenario,
    controller: str,
    error: ErrorModel,
    seed: int = 0,
    error_name: str = "custom",
    plant: Plant | None = None,
) -> RunResult:
    """Run ``scenario`` with ``controller`` under the injected ``error`` for one ``seed``.

    The seed's generator is split into independent streams for the actuation noise, the
    learner, the sensors, the uplink, the downlink and the radars (the first two as they always
    were), so every controller meets the same noise sequence for the same seed. ``plant``
    defaults to the point-mass plant. The run uses one BLAS thread (``PERL_SUMO_BLAS_THREADS``
    overrides it: :mod:`perl_sumo.experiments.threads`).
    """
    learner_name = check_controller(controller)
    noise_rng, learner_rng, sensor_rng, up_rng, down_rng, radar_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)
    )
    n, K, dt, N = scenario.followers, scenario.steps, scenario.dt_s, scenario.mpc.horizon
    reference: ProfileReference | MeasuredLeaderReference
    if scenario.leader.profile == "sumo":
        if plant is None:
            raise ConfigError(
                f"scenarios.{scenario.name}.leader: profile 'sumo' (a free "
                f"leader) needs the SUMO plant"
            )
        reference = make_reference(scenario)
    else:
        profile = make_profile(
            scenario.leader, scenario.duration_s + dt * N, f"scenarios.{scenario.name}.leader"
        )
        reference = make_reference(scenario, profile)
        if plant is None:
            plant = PointMassPlant(
                profile,
                n,
                scenario.spacing_m,
                dt,
                scenario.follower_dynamics(),
                scenario.follower_limits(),
                np.array(scenario.lengths_m()),
            )
    actuator = ActuationError(
        error, noise_rng, n, scenario.duration_s, f"error '{error_name}' in {scenario.name}"
    )
    baseline = is_baseline(controller)
    if baseline and not hasattr(plant, "follow_speeds"):
        raise ConfigError(
            f"controller '{controller}' (SUMO's car-following) needs the SUMO "
            f"plant: give the scenario a sumo block"
        )
    # The controller's lag model (g in a+ = g (u - v)), also used to turn a SUMO model's speed
    # into a command; a baseline needs no MPC.
    model_gain = platoon_model(dt, scenario.mpc_dynamics()).gain
    mpc = (
        None
        if baseline
        else PlatoonMPC(
            scenario.mpc,
            dt,
            n,
            cutin_rows=getattr(plant, "has_traffic", False),
            dynamics=scenario.mpc_dynamics(),
        )
    )
    residual = make_residual(learner_name, scenario, actuator, learner_rng)
    sensor = Sensor(scenario.sensing, sensor_rng) if scenario.sensing.active else None
    network = (
        Network(
            scenario.comms,
            n,
            K,
            platoon_model(dt, scenario.mpc_dynamics()),
            scenario.vehicle_limits,
            np.array(scenario.lengths_m()),
            (up_rng, down_rng, radar_rng),
        )
        if scenario.comms.active
        else None
    )
    limited = getattr(plant, "limits", None) is not None
    if scenario.vehicle_limits.enabled and not hasattr(plant, "limits"):
        raise ConfigError(
            f"scenarios.{scenario.name}.vehicle_limits: this plant "
            f"({type(plant).__name__}) does not apply vehicle limits"
        )
    indirect = not (sensor is None and network is None)  # the controller sees other states
    late_by = 0 if network is None else network.up.delay  # the learners learn this late
    last_fresh: PlatoonState | None = None
    executed = np.full((K + 1, n), np.nan)  # the command each vehicle acted on, per step

    # One preallocated block per logged time (the state and its reference rows adjacent, so a
    # step writes them in a few slices); log[key] is a (K+1, I+1) view of one of its rows.
    keys = ("p", "v", "a", "p_ref", "v_ref", "a_ref", "spacing", "u_mpc", "u_cmd", "u_applied")
    block = np.full((K + 1, len(keys) + 1, n + 1), np.nan)
    log = {key: block[:, i] for i, key in enumerate((*keys, "a_demanded"))}
    limited_log = np.zeros((K + 1, n), dtype=bool)
    status_log = np.full(K + 1, "", dtype=object)
    solve_log = np.full(K + 1, np.nan)
    qp_log = np.full(K + 1, np.nan)
    iter_log = np.zeros(K + 1, dtype=int)
    status = "ok"
    k = 0
    speed_bound = 3.0 * scenario.mpc.limits.v_max_mps
    clock = time.perf_counter
    timing: dict[str, float] = {}
    stamps: list = [None] * K  # the clock stamps of each step (experiments/step_timing.py)

    lanes_of = plant if hasattr(plant, "lanes") else None
    lane_log: list[list[str] | None] = [None] * (K + 2)

    logged = [0]  # the times logged so far (a prefix of the block's rows)

    def log_state(k: int, state: PlatoonState) -> None:
        """The measured state at t_k; its references and spacings follow from the logged
        states and are written once after the loop (:func:`_log_derived`)."""
        if lanes_of is not None:
            lane_log[k] = list(lanes_of.lanes)  # type: ignore[attr-defined]
        rows = block[k]  # p, v, a, p_ref, v_ref, a_ref, spacing, ...: leader in column 0
        rows[:3, 0] = state.leader
        rows[0, 1:], rows[1, 1:], rows[2, 1:] = state.p, state.v, state.a
        logged[0] = k + 1

    def controller_view(k: int, state: PlatoonState) -> PlatoonState:
        """What the controller knows at step k: measured, then sent over the uplink."""
        seen = state if sensor is None else sensor.measure(state)
        return seen if network is None else network.uplink(k, seen)

    def plan(u_cmd: np.ndarray) -> np.ndarray | None:
        """The commands (N, I) the MPC plans from now on, the residual kept, for the downlink."""
        if mpc is None or mpc.plan is None:
            return None
        dU = np.asarray(mpc.plan[: N * n]).reshape(N, n).copy()
        dU[0] = 0.0
        return u_cmd + np.cumsum(dU, axis=0)

    t_loop = clock()
    try:
        state = plant.reset()
        view = controller_view(0, state) if indirect else state
        if mpc is not None:
            mpc.reset(state.v + state.a / model_gain)  # the command that explains a_0
        while True:
            log_state(k, state)
            if k == K:
                break
            t0 = clock()
            if mpc is None:  # a baseline: SUMO's model chooses the speed
                t1 = t0
                follow = plant.follow_speeds(view)  # type: ignore[union-attr]
                u = (
                    view.v.copy()
                    if follow is None
                    else speed_command(follow, view.v, dt, model_gain)
                )
                step = MPCStep(u=u, status="", solve_time_s=np.nan)
            else:
                ref_h, lead_h = reference.horizon(k, view)
                ahead = predict_ahead(view, dt, N)
                t1 = clock()
                step = mpc.step(view.x, ref_h, lead_h, ahead)
            t2 = clock()
            u_cmd = residual.command(step.u, view)
            t3 = clock()
            u_vehicle = u_cmd if network is None else network.downlink(k, u_cmd, plan(u_cmd), state)
            u_applied = actuator.apply(u_vehicle, state.time_s)
            t4 = clock()
            rows = block[k]
            rows[7, 1:], rows[8, 1:], rows[9, 1:] = step.u, u_cmd, u_applied
            status_log[k], solve_log[k] = step.status, step.solve_time_s
            qp_log[k], iter_log[k] = step.qp_time_s, step.iterations
            t5 = clock()
            next_state = plant.step(u_applied)
            t6 = clock()
            if limited:
                log["a_demanded"][k + 1, 1:] = plant.a_demanded  # type: ignore[attr-defined]
                limited_log[k + 1] = plant.limited  # type: ignore[attr-defined]
            next_view = controller_view(k + 1, next_state) if indirect else next_state
            if network is None and not (limited and limited_log[k + 1].any()):
                residual.observe(view, step.u, u_cmd, next_view)
            elif network is None:  # some accelerations were clipped by the vehicle's limits
                residual.observe(view, step.u, u_cmd, next_view, limited=limited_log[k + 1])
            else:  # learn from the newest measured transition, late_by steps old
                executed[k] = u_vehicle  # each vehicle reports the command it acted on
                fresh, j = (network.fresh, k - late_by) if late_by else (next_view, k)
                if j >= 0 and fresh is not None and (late_by == 0 or last_fresh is not None):
                    age = network.log["state_age_steps"]  # <= late_by: measured, not predicted
                    residual.observe(
                        view if late_by == 0 else last_fresh,
                        log["u_mpc"][j, 1:],
                        log["u_cmd"][j, 1:],
                        fresh,
                        executed=executed[j],
                        measured=(age[k] <= late_by) & (age[k + 1] <= late_by),
                        limited=limited_log[j + 1] if limited else None,
                    )
                last_fresh = fresh
            stamps[k] = (t0, t1, t2, t3, t4, t5, t6, clock())
            state, view = next_state, next_view
            k += 1
            fastest = float(state.v.max())
            if not fastest <= speed_bound:  # also catches NaN
                i = int(np.nanargmax(state.v)) + 1 if np.isfinite(fastest) else 1
                raise PlantError(
                    f"the platoon diverged: follower {i} at {fastest:.0f} m/s "
                    f"(> 3 x v_max) at t={state.time_s:.1f} s"
                )
    except Collision as exc:
        status = str(exc)  # "collision: follower i ... at t=..."
        if exc.state is not None:  # log the state that collided
            k += 1
            log_state(k, exc.state)
            if limited:
                log["a_demanded"][k, 1:] = plant.a_demanded  # type: ignore[attr-defined]
                limited_log[k] = plant.limited  # type: ignore[attr-defined]
    except PlantError as exc:
        status = f"aborted: {exc}"
    finally:
        t_closed = clock()
        plant.close()

    t_finish = clock()
    _log_derived(block[: logged[0]], reference)
    sums, step_timing = loop_timing([t for t in stamps if t is not None], t_closed, dt)
    worst = {key: sums.pop(key) for key in ("worst_step_s", "worst_step_time_s")}
    timing.update(sums, loop=t_closed - t_loop)
    rows = k + 1
    per_follower = {"limited": limited_log, **(network.log if network is not None else {})}
    solver = {
        "solver_status": status_log,
        "solve_time_s": solve_log,
        "qp_time_s": qp_log,
        "qp_iterations": iter_log,
    }
    steps = step_table(rows, n, dt, log, solver, per_follower, lane_log, plant)
    metrics = run_metrics(steps, scenario.mpc.limits)
    metrics |= policy_metrics(steps, *common_rules(scenario))  # both policies, side by side
    metrics["limited_steps"] = int(limited_log[:rows].sum())
    if network is not None:
        metrics.update(network.counts(rows))
    # 0 where SUMO drove the followers itself (a native baseline): no error, no lag applied.
    metrics["error_applied"] = float(not getattr(plant, "native_followers", False))
    timing.update(worst)  # (the keys in the order they always had)
    timing["finish"] = clock() - t_finish
    info = dict(getattr(plant, "plant_info", {}))
    if "red_light_violations" in info:
        metrics["red_light_violations"] = int(info["red_light_violations"])
    return RunResult(
        scenario.name,
        controller,
        error_name,
        seed,
        run_status.from_loop(status),
        steps,
        metrics,
        timing,
        message="" if status == run_status.OK else status,
        step_timing=step_timing,
        plant_info=info,
    )


def _log_derived(block: np.ndarray, reference: ProfileReference | MeasuredLeaderReference) -> None:
    """Fill the logged times' reference rows (``reference.logged``, from the logged leader
    states) and spacings ``p_{i-1} - p_i`` (:attr:`PlatoonState.spacing`, the leader's position
    in column 0) into ``block`` (times, rows, I+1) in place: the arithmetic of each step's,
    for all steps at once."""
    n = block.shape[2] - 1
    lead_ref, x_ref = reference.logged(block[:, :3, 0])
    block[:, 3:6, 0] = lead_ref
    block[:, 3:6, 1:] = x_ref.reshape(-1, 3, n)
    np.subtract(block[:, 0, :-1], block[:, 0, 1:], out=block[:, 6, 1:])
