"""The ``realtime`` section of ``benchmarks/run.py``: real-time factor, quiet and loaded.

Runs SUMO corridor cases in this process (one BLAS thread, as every run) and reports, per case
and load, the real-time factor (simulated seconds per wall second of the closed loop, as in a
run's record), the worst single step, the share of steps whose MPC solved the soft QP (the hard
QP infeasible) and the CPU time the process got per wall second. Load is made here: ``burners``
pure-Python busy loops in their own processes (4 on this 2-core machine: five runnable processes
for two cores, a load average of about 5-6), started before the run and stopped after it; the
load average is noted beside each row. Cases:

* ``corridor`` (``mpc+q``, affine error);
* ``corridor-infeasible``: the corridor with a 1 m spacing band and +-1 m/s^2 (the hard QP
  infeasible in long stretches, :func:`qp.infeasible_corridor`);
* ``corridor-infeasible-most``: the same with a 0.2 m band and +-0.5 m/s^2, infeasible on most
  steps.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import time
from pathlib import Path

from qp import infeasible_corridor

from perl_sumo import run


def _busy(stop) -> None:
    while not stop.is_set():
        for _ in range(100_000):
            pass


def mostly_infeasible_corridor(cfg):
    """The corridor with a 0.2 m spacing band and +-0.5 m/s^2: the hard QP infeasible on most
    steps."""
    s = infeasible_corridor(cfg)
    lim = dataclasses.replace(
        s.mpc.limits, d_min_m=25.4, d_max_m=25.6, a_min_mps2=-0.5, a_max_mps2=0.5
    )
    return dataclasses.replace(
        s, name="corridor-infeasible-most", mpc=dataclasses.replace(s.mpc, limits=lim)
    )


def _one(cfg, root: Path, scenario, controller: str, error: str, seed: int) -> dict:
    from perl_sumo.sim.sumo.command import SumoRun
    from perl_sumo.sim.sumo.plant import SumoPlant

    plant = SumoPlant.from_scenario(scenario, root, SumoRun(seed=seed))
    cpu0, t0 = time.process_time(), time.perf_counter()
    result = run(scenario, controller, cfg.error(error), seed, error, plant=plant)
    wall = time.perf_counter() - t0 - plant.timing["reset"] - result.timing["finish"]
    cpu = time.process_time() - cpu0
    steps = int(result.timing["steps"])
    status = result.steps.loc[result.steps.vehicle == 1, "solver_status"]
    return {
        "scenario": scenario.name,
        "controller": controller,
        "error": error,
        "seed": seed,
        "status": result.status,
        "steps": steps,
        "soft_share": float((status == "soft").mean()) if len(status) else float("nan"),
        "realtime_factor": steps * scenario.dt_s / wall,
        "worst_step_ms": 1e3 * float(result.timing["worst_step_s"]),
        "cpu_per_wall": cpu / (time.perf_counter() - t0),
    }


def realtime_section(
    cfg, root: Path, burners: int, seeds: list[int], duration_s: float | None = None
) -> list[dict]:
    """One row per (case, load, seed); see the module docstring. ``duration_s``: shorten the
    runs (None: the scenarios' own)."""
    cases = [
        (cfg.scenario("corridor"), "mpc+q", "affine"),
        (infeasible_corridor(cfg), "mpc", "affine"),
        (mostly_infeasible_corridor(cfg), "mpc", "affine"),
    ]
    if duration_s is not None:
        cases = [(dataclasses.replace(s, duration_s=duration_s), c, e) for s, c, e in cases]
    rows = []
    ctx = multiprocessing.get_context("spawn")
    for load in (0, burners):
        stop = ctx.Event()
        procs = [ctx.Process(target=_busy, args=(stop,), daemon=True) for _ in range(load)]
        for p in procs:
            p.start()
        try:
            if load:
                time.sleep(5.0)  # let the load average rise
            for scenario, controller, error in cases:
                for seed in seeds:
                    row = _one(cfg, root, scenario, controller, error, seed)
                    row["burners"] = load
                    row["load_1min"] = os.getloadavg()[0]
                    rows.append(row)
        finally:
            stop.set()
            for p in procs:
                p.join(timeout=5.0)
                if p.is_alive():
                    p.terminate()
    return rows


REALTIME_COLS = [
    ("scenario", "case", "s"),
    ("controller", "controller", "s"),
    ("seed", "seed", "d"),
    ("burners", "burners", "d"),
    ("load_1min", "load (1 min)", ".1f"),
    ("soft_share", "soft-QP share", ".2f"),
    ("realtime_factor", "real-time factor", ".1f"),
    ("worst_step_ms", "worst step ms", ".1f"),
    ("cpu_per_wall", "CPU s / wall s", ".2f"),
    ("status", "status", "s"),
]
