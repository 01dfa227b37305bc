"""One closed-loop run: plant state -> MPC -> residual -> actuation error -> plant, logged per step.

A run ends early (status ``aborted: ...``, the log kept up to that step) when the plant raises
:class:`PlantError` or a follower's speed exceeds 3 x ``v_max`` (the platoon diverged).

The step log has one row per vehicle (0 = leader, 1..I followers) and time t_0..t_K: the state
measured at that time, its reference, and the commands computed from it (none at t_K, none for
the leader).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from perl_sumo.analysis.metrics import run_metrics
from perl_sumo.control.model import VehicleModel
from perl_sumo.control.mpc import MPCStep, PlatoonMPC
from perl_sumo.control.reference import MeasuredLeaderReference, ProfileReference, predict_ahead
from perl_sumo.control.residual import make_residual
from perl_sumo.errors import ConfigError, PlantError
from perl_sumo.scenario.controllers import check_controller
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import ErrorModel, Scenario
from perl_sumo.sim.actuation import ActuationError
from perl_sumo.sim.plant import Plant
from perl_sumo.sim.pointmass import PointMassPlant
from perl_sumo.sim.sumo.baselines import is_baseline, speed_command


@dataclass
class RunResult:
    """What a run leaves: its identity, the step log and the metrics."""

    scenario: str
    controller: str
    error: str
    seed: int
    status: str
    """``ok``, or ``aborted: <reason>`` when the plant ended the run early."""
    steps: pd.DataFrame
    metrics: dict[str, float]
    timing: dict[str, float] = field(default_factory=dict)
    """Wall time [s] of the run's parts, summed over its steps: ``reference`` (references and
    predictions of the leader and cut-ins), ``mpc`` (or the SUMO baseline's speed), ``residual``
    (command and learning), ``actuation`` (the injected error), ``plant`` (``plant.step``),
    ``steps`` (their number) and ``finish`` (the step log's DataFrame and the metrics, once)."""


def run(
    scenario: Scenario,
    controller: str,
    error: ErrorModel,
    seed: int = 0,
    error_name: str = "custom",
    plant: Plant | None = None,
) -> RunResult:
    """Run ``scenario`` with ``controller`` under the injected ``error`` for one ``seed``.

    The seed's generator is split into independent streams for the actuation noise and for the
    learner, so every controller meets the same noise sequence for the same seed. ``plant``
    defaults to the point-mass plant.
    """
    learner_name = check_controller(controller)
    noise_rng, learner_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)
    )
    n, K, dt, N = scenario.followers, scenario.steps, scenario.dt_s, scenario.mpc.horizon
    reference: ProfileReference | MeasuredLeaderReference
    if scenario.leader.profile == "sumo":
        if plant is None:
            raise ConfigError(
                f"scenarios.{scenario.name}.leader: profile 'sumo' (a free "
                f"leader) needs the SUMO plant"
            )
        reference = MeasuredLeaderReference(n, scenario.spacing_m, dt, N)
    else:
        profile = make_profile(
            scenario.leader, scenario.duration_s + dt * N, f"scenarios.{scenario.name}.leader"
        )
        reference = ProfileReference(profile, n, scenario.spacing_m, dt, N, K)
        if plant is None:
            plant = PointMassPlant(profile, n, scenario.spacing_m, dt, scenario.vehicle)
    actuator = ActuationError(error, noise_rng)
    baseline = is_baseline(controller)
    if baseline and not hasattr(plant, "follow_speeds"):
        raise ConfigError(
            f"controller '{controller}' (SUMO's car-following) needs the SUMO "
            f"plant: give the scenario a sumo block"
        )
    # The controller's lag model (g in a+ = g (u - v)), also used to turn a SUMO model's speed
    # into a command; a baseline needs no MPC.
    model_gain = VehicleModel(dt, scenario.mpc.model).gain
    mpc = (
        None
        if baseline
        else PlatoonMPC(scenario.mpc, dt, n, cutin_rows=getattr(plant, "has_traffic", False))
    )
    residual = make_residual(learner_name, scenario, actuator, learner_rng)

    log = {
        key: np.full((K + 1, n + 1), np.nan)
        for key in (
            "p",
            "v",
            "a",
            "spacing",
            "u_mpc",
            "u_cmd",
            "u_applied",
            "p_ref",
            "v_ref",
            "a_ref",
        )
    }
    status_log = np.full(K + 1, "", dtype=object)
    solve_log = np.full(K + 1, np.nan)
    qp_log = np.full(K + 1, np.nan)
    iter_log = np.zeros(K + 1, dtype=int)
    status = "ok"
    k = 0
    speed_bound = 3.0 * scenario.mpc.limits.v_max_mps
    clock = time.perf_counter
    timing = dict.fromkeys(("reference", "mpc", "residual", "actuation", "plant", "steps"), 0.0)
    try:
        state = plant.reset()
        if mpc is not None:
            mpc.reset(state.v + state.a / model_gain)  # the command that explains a_0
        while True:
            lead_now, x_now = reference.now(k, state)
            for j, (key, ref_key, now) in enumerate(
                (("p", "p_ref", state.p), ("v", "v_ref", state.v), ("a", "a_ref", state.a))
            ):
                row, ref_row = log[key][k], log[ref_key][k]
                row[0], row[1:] = state.leader[j], now
                ref_row[0], ref_row[1:] = lead_now[j], x_now[j * n : (j + 1) * n]
            log["spacing"][k, 1:] = state.spacing
            if k == K:
                break
            t0 = clock()
            if mpc is None:  # a baseline: SUMO's model chooses the speed
                t1 = t0
                follow = plant.follow_speeds(state)  # type: ignore[union-attr]
                u = (
                    state.v.copy()
                    if follow is None
                    else speed_command(follow, state.v, dt, model_gain)
                )
                step = MPCStep(u=u, status="", solve_time_s=np.nan)
            else:
                ref_h, lead_h = reference.horizon(k, state)
                ahead = predict_ahead(state, dt, N)
                t1 = clock()
                step = mpc.step(state.x, ref_h, lead_h, ahead)
            t2 = clock()
            u_cmd = residual.command(step.u, state)
            t3 = clock()
            u_applied = actuator.apply(u_cmd)
            t4 = clock()
            next_state = plant.step(u_applied)
            t5 = clock()
            residual.observe(state, step.u, u_cmd, next_state)
            t6 = clock()
            for key, dt_part in (
                ("reference", t1 - t0),
                ("mpc", t2 - t1),
                ("residual", t3 - t2 + t6 - t5),
                ("actuation", t4 - t3),
                ("plant", t5 - t4),
            ):
                timing[key] += dt_part
            timing["steps"] += 1
            log["u_mpc"][k, 1:], log["u_cmd"][k, 1:] = step.u, u_cmd
            log["u_applied"][k, 1:] = u_applied
            status_log[k], solve_log[k] = step.status, step.solve_time_s
            qp_log[k], iter_log[k] = step.qp_time_s, step.iterations
            state = next_state
            k += 1
            fastest = float(np.max(state.v))
            if not fastest <= speed_bound:  # also catches NaN
                i = int(np.nanargmax(state.v)) + 1 if np.isfinite(fastest) else 1
                raise PlantError(
                    f"the platoon diverged: follower {i} at {fastest:.0f} m/s "
                    f"(> 3 x v_max) at t={state.time_s:.1f} s"
                )
    except PlantError as exc:
        status = f"aborted: {exc}"
    finally:
        plant.close()

    t_finish = clock()
    rows = k + 1
    t = np.arange(rows) * dt
    cols = {
        "p_ref": "p_ref_m",
        "v_ref": "v_ref_mps",
        "a_ref": "a_ref_mps2",
        "p": "p_m",
        "v": "v_mps",
        "a": "a_mps2",
        "spacing": "spacing_m",
        "u_mpc": "u_mpc_mps",
        "u_cmd": "u_cmd_mps",
        "u_applied": "u_applied_mps",
    }
    frame = {"time_s": np.repeat(t, n + 1), "vehicle": np.tile(np.arange(n + 1), rows)}
    for key, name in cols.items():
        frame[name] = log[key][:rows].ravel()
    frame["residual_mps"] = frame["u_cmd_mps"] - frame["u_mpc_mps"]
    frame["solver_status"] = np.repeat(status_log[:rows], n + 1)
    frame["solve_time_s"] = np.repeat(solve_log[:rows], n + 1)
    frame["qp_time_s"] = np.repeat(qp_log[:rows], n + 1)
    frame["qp_iterations"] = np.repeat(iter_log[:rows], n + 1)
    steps = pd.DataFrame(frame)
    metrics = run_metrics(steps, scenario.mpc.limits)
    # 0 where SUMO drove the followers itself (a native baseline): no error, no lag applied.
    metrics["error_applied"] = float(not getattr(plant, "native_followers", False))
    timing["finish"] = clock() - t_finish
    return RunResult(scenario.name, controller, error_name, seed, status, steps, metrics, timing)
