"""perl-sumo's benchmark suite: MPC solve time, co-simulation step, batch throughput, memory.

Prints each section as a table and writes everything as JSON (``--json``). Every figure is
measured in this process run on this machine; ratios compare runs of the same run.

* ``mpc``: closed-loop point-mass runs of ``paper-s2`` (affine error, MPC alone) for platoon
  sizes I and horizons N; per step the MPC's wall time (QP data, solve, command: median, p95,
  p99, max) and the solver's own reported time, for the condensed and the sparse QP through
  OSQP and the condensed QP through DAQP on every step (``shortcut`` off), and for the default
  set-up (``auto`` formulation and solver, shortcut on). The first 10 steps of each run are
  warm-up and left out; medians over ``--repeat`` seeds. (``osqp_*`` keys: the solver's.)
* ``qp``: the QPs the MPC meets, recorded in closed loop (paper tests, the SUMO corridor and
  arterial, an infeasible corridor, I x N) and solved again side by side by the MPC's step
  (replayed on the recorded inputs), OSQP and DAQP (the library's adapters), PIQP and SLSQP
  (``benchmarks/qp.py``), with each first move against a high-accuracy reference and each
  row's median and p99 over DAQP's.
* ``cosim``: time per co-simulation step in SUMO (libsumo) on ``straight/`` (``paper-s2``) and
  ``corridor/``, split into SUMO's ``simulationStep``, state read, references (and cut-in
  predictions), MPC, residual and speed write (the control step is read + references + MPC +
  residual + write), the rest (the injected error, the plant's and the runner's bookkeeping),
  next to the same scenario with every follower driven by SUMO's CACC (``sumo:cacc:native``,
  SUMO alone), as a ratio of the loop's time per step; SUMO's start-up and the step log's
  DataFrame and metrics (once per run) are left out of the per-step figures.
* ``step``: the per-step work outside the MPC on the point-mass plant (``paper-s2``, I = 4,
  affine error), from the runner's per-step part timings (``RunResult.step_timing``, the split of
  ``RunResult.timing``): ``overhead`` = references + residual (command and learning) + the
  injected error + logging and bookkeeping (a step's iteration minus the MPC and
  ``plant.step``), ``controller`` the same without the injected error (the simulation's, not
  the controller's), and the residual alone, for ``mpc``, ``mpc+q`` and ``mpc+nn``: median, p99
  and mean over the steps of ``--repeat`` seeds (the first 10 steps of each run left out); the
  mean of the residual is its cost with the learner's training amortised over the steps.
* ``env``: the Gymnasium environment (``perl_sumo/PlatoonResidual-v0``, ``benchmarks/env.py``)
  on ``paper-s2`` (I = 4, affine error, point-mass plant, zero action: the MPC alone): the wall
  time of one ``env.step`` beside that of the run loop's whole control step, median and mean
  over the steps of ``--repeat`` seeds (at least 3), and their difference, the environment's
  own cost (observation, reward, info).
* ``batch``: a whole batch of corridor runs with 1 and 2 local workers (and 2 dask workers when
  dask is installed): runs per minute, and the peak resident memory of the processes that ran
  them (``peak_rss_mb`` of each run's record); beside each, the machine's own speed-up of two
  CPU-bound pure-Python processes over one, measured just before (a virtual machine's second
  core is not always a whole core).

* ``realtime``: the real-time factor, worst step and soft-QP share of SUMO corridor runs (one
  whose hard QP is infeasible in long stretches, one where it is infeasible on most steps), on
  the machine as it is and with ``--burners`` busy processes loading it
  (``benchmarks/realtime.py``).

The load average (1, 5, 15 min) is noted at the start and after each section.

    python benchmarks/run.py [--sections mpc qp cosim step env batch realtime] [--quick]
                             [--repeat 2] [--burners 4]
                             [--json results/bench/bench.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import env as env_bench  # benchmarks/env.py, beside this script
import numpy as np
import qp as qp_bench  # benchmarks/qp.py, beside this script
import realtime  # benchmarks/realtime.py
import step as step_bench  # benchmarks/step.py
from tables import log, machine, table

from perl_sumo import load_config, run
from perl_sumo.control.mpc import PlatoonMPC

ROOT = Path(__file__).resolve().parents[1]
WARMUP = 10
DAQP_BENCH_MAX = 1280
"""Dense solvers (DAQP, PIQP's dense interface) only up to this many variables I N."""


# --- MPC --------------------------------------------------------------------------------------

VARIANTS = {  # (formulation, shortcut, solver)
    "condensed": ("condensed", False, "osqp"),
    "sparse": ("sparse", False, "osqp"),
    "daqp": ("condensed", False, "daqp"),
    "default": ("auto", True, "auto"),
}


def mpc_section(cfg, sizes: list[int], horizons: list[int], repeat: int) -> list[dict]:
    base = cfg.scenario("paper-s2")
    rows = []
    for n in sizes:
        for horizon in horizons:
            for name, (form, shortcut, solver) in VARIANTS.items():
                if solver == "daqp" and n * horizon > DAQP_BENCH_MAX:
                    continue
                mpc_cfg = dataclasses.replace(
                    base.mpc, horizon=horizon, formulation=form, shortcut=shortcut, solver=solver
                )
                s = dataclasses.replace(base, followers=n, mpc=mpc_cfg)
                t0 = time.perf_counter()
                chosen = PlatoonMPC(mpc_cfg, s.dt_s, n).formulation
                setup = time.perf_counter() - t0
                wall, qp, iters = [], [], []
                for seed in range(repeat):
                    steps = run(s, "mpc", cfg.error("affine"), seed=seed, plant="pointmass").steps
                    f = steps[(steps.vehicle == 1) & (steps.solver_status != "")].iloc[WARMUP:]
                    wall.append(f.solve_time_s.to_numpy())
                    qp.append(f.qp_time_s.to_numpy())
                    iters.append(f.qp_iterations.to_numpy())
                w, q, it = (np.concatenate(x) for x in (wall, qp, iters))
                osqp_steps = it > 0
                row = {
                    "I": n,
                    "N": horizon,
                    "variant": name,
                    "formulation": chosen,
                    "setup_ms": 1e3 * setup,
                    "steps": int(w.size),
                    "wall_median_us": 1e6 * float(np.median(w)),
                    "wall_p95_us": 1e6 * float(np.percentile(w, 95)),
                    "wall_p99_us": 1e6 * float(np.percentile(w, 99)),
                    "wall_max_us": 1e6 * float(w.max()),
                    "osqp_share": float(osqp_steps.mean()),
                }
                if osqp_steps.any():
                    wq, qq = w[osqp_steps], q[osqp_steps]
                    row |= {
                        "osqp_wall_median_us": 1e6 * float(np.median(wq)),
                        "osqp_median_us": 1e6 * float(np.median(qq)),
                        "wall_over_osqp": float(np.median(wq) / np.median(qq)),
                        "iterations_median": float(np.median(it[osqp_steps])),
                    }
                rows.append(row)
                print(
                    f"  I={n:>2} N={horizon:>2} {name:<9} ({chosen}): wall median "
                    f"{row['wall_median_us']:.0f} us",
                    file=sys.stderr,
                    flush=True,
                )
    return rows


MPC_COLS = [
    ("I", "I", "d"),
    ("N", "N", "d"),
    ("variant", "variant", "s"),
    ("formulation", "QP", "s"),
    ("wall_median_us", "step med us", ".1f"),
    ("wall_p95_us", "step p95 us", ".1f"),
    ("wall_p99_us", "step p99 us", ".1f"),
    ("wall_max_us", "step max us", ".1f"),
    ("osqp_share", "solver share", ".2f"),
    ("osqp_wall_median_us", "solver-step med us", ".1f"),
    ("osqp_median_us", "solver own med us", ".1f"),
    ("wall_over_osqp", "wall/solver", ".2f"),
    ("iterations_median", "iters", ".0f"),
    ("setup_ms", "setup ms", ".1f"),
]


# --- co-simulation ----------------------------------------------------------------------------


def _sumo_run(cfg, name: str, controller: str, error: str, seed: int) -> dict:
    from perl_sumo.sim.sumo.baselines import is_baseline
    from perl_sumo.sim.sumo.command import SumoRun
    from perl_sumo.sim.sumo.plant import SumoPlant
    from perl_sumo.sim.sumo.setup import baseline_options

    scenario = cfg.scenario(name)
    extra = baseline_options(scenario, controller) if is_baseline(controller) else {}
    plant = SumoPlant.from_scenario(scenario, ROOT, SumoRun(seed=seed, **extra))
    t0 = time.perf_counter()
    result = run(scenario, controller, cfg.error(error), seed, error, plant=plant)
    tm, rt = plant.timing, result.timing
    wall = time.perf_counter() - t0 - tm["reset"] - rt["finish"]  # the loop alone
    k = max(int(rt["steps"]), 1)
    parts = {
        "sumo_step": tm["sumo_step"],
        "read": tm["read"],
        "write": tm["write"],
        "reference": rt["reference"],
        "mpc": rt["mpc"],
        "residual": rt["residual"],
    }
    parts["other"] = wall - sum(parts.values())
    row = {f"{key}_us": 1e6 * v / k for key, v in parts.items()}
    row["total_us"] = 1e6 * wall / k
    row["control_us"] = sum(
        row[f"{key}_us"] for key in ("read", "reference", "mpc", "residual", "write")
    )
    row["finish_ms"] = 1e3 * rt["finish"]
    solve = result.steps.loc[result.steps.vehicle == 1, "solve_time_s"].dropna()
    row["mpc_median_us"] = 1e6 * float(solve.median()) if len(solve) else float("nan")
    row |= {
        "scenario": name,
        "controller": controller,
        "error": error,
        "steps": k,
        "status": result.status,
    }
    return row


def cosim_section(cfg, controller: str, errors: list[str], repeat: int) -> list[dict]:
    rows = []
    for name in ("paper-s2", "corridor"):
        runs: dict[str, list[dict]] = {}
        for seed in range(repeat):  # alternate the runs, so drifts hit both alike
            for err in errors:
                runs.setdefault(err, []).append(_sumo_run(cfg, name, controller, err, seed))
            runs.setdefault("alone", []).append(
                _sumo_run(cfg, name, "sumo:cacc:native", "none", seed)
            )
        alone = statistics.median(r["total_us"] for r in runs["alone"])
        for group in runs.values():
            row = {
                k: (statistics.median(r[k] for r in group) if k.endswith("_us") else v)
                for k, v in group[0].items()
            }
            row["over_sumo_alone"] = row["total_us"] / alone
            row["control_over_sumo_step"] = row["control_us"] / row["sumo_step_us"]
            rows.append(row)
            print(
                f"  {name} {row['controller']} {row['error']}: {row['total_us']:.0f} us/step",
                file=sys.stderr,
                flush=True,
            )
    return rows


COSIM_COLS = [
    ("scenario", "scenario", "s"),
    ("controller", "controller", "s"),
    ("error", "error", "s"),
    ("sumo_step_us", "SUMO step", ".0f"),
    ("read_us", "read", ".0f"),
    ("reference_us", "reference", ".0f"),
    ("mpc_us", "MPC", ".0f"),
    ("mpc_median_us", "MPC median", ".0f"),
    ("residual_us", "residual", ".0f"),
    ("write_us", "write", ".0f"),
    ("other_us", "other", ".0f"),
    ("total_us", "total us", ".0f"),
    ("control_us", "control", ".0f"),
    ("control_over_sumo_step", "control/SUMO step", ".2f"),
    ("over_sumo_alone", "x SUMO alone", ".2f"),
    ("finish_ms", "log+metrics ms", ".0f"),
]


# --- batch ------------------------------------------------------------------------------------


def _burn(n: int) -> int:
    """Pure-Python CPU work, for the machine's own parallel speed-up."""
    s = 0
    for i in range(n):
        s += i * i % 7
    return s


def machine_parallelism(n: int = 15_000_000) -> float:
    """Wall time of two CPU-bound tasks in one process over that in two: what 2 workers can
    gain on this machine at this moment (1.0 to 2.0 on 2 cores)."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    walls = []
    for procs in (1, 2):
        with ctx.Pool(procs) as pool:
            pool.map(_burn, [1000, 1000])  # start-up out of the timing
            t0 = time.perf_counter()
            pool.map(_burn, [n, n])
            walls.append(time.perf_counter() - t0)
    return walls[0] / walls[1]


def batch_section(cfg, runs: int, scenario: str) -> list[dict]:
    from perl_sumo.experiments.batch import run_batch
    from perl_sumo.scenario.schema import Experiment

    exp = Experiment(
        scenarios=(scenario,), controllers=("mpc+q",), errors=("affine",), seeds=tuple(range(runs))
    )
    cfg = dataclasses.replace(cfg, experiments={**cfg.experiments, "bench": exp})
    setups = [("local", 1), ("local", 2)]
    try:
        import distributed  # noqa: F401

        setups.append(("dask", 2))
    except ImportError:
        pass
    rows = []
    for executor, jobs in setups:
        machine = machine_parallelism()  # the same moment's ceiling for 2 workers
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            summary = run_batch(
                cfg, "bench", Path(tmp), jobs=jobs, progress=False, executor=executor
            )
            wall = time.perf_counter() - t0
        ok = int(summary.status.eq("ok").sum())
        rss = summary["peak_rss_mb"].to_numpy(float)
        rows.append(
            {
                "executor": executor,
                "workers": jobs,
                "runs": len(summary),
                "ok": ok,
                "wall_s": wall,
                "runs_per_min": 60.0 * len(summary) / wall,
                "run_wall_median_s": float(summary.wall_time_s.median()),
                "peak_rss_median_mb": float(np.nanmedian(rss)),
                "peak_rss_max_mb": float(np.nanmax(rss)),
                "machine_2proc_speedup": machine,
            }
        )
        print(
            f"  {executor} x{jobs}: {rows[-1]['runs_per_min']:.1f} runs/min",
            file=sys.stderr,
            flush=True,
        )
    for r in rows:
        r["speedup_vs_1"] = r["runs_per_min"] / rows[0]["runs_per_min"]
    return rows


BATCH_COLS = [
    ("executor", "executor", "s"),
    ("workers", "workers", "d"),
    ("runs", "runs", "d"),
    ("ok", "ok", "d"),
    ("wall_s", "wall s", ".1f"),
    ("runs_per_min", "runs/min", ".1f"),
    ("speedup_vs_1", "x 1 worker", ".2f"),
    ("run_wall_median_s", "run s", ".2f"),
    ("peak_rss_median_mb", "peak RSS med MB", ".0f"),
    ("peak_rss_max_mb", "peak RSS max MB", ".0f"),
    ("machine_2proc_speedup", "machine 2-proc x", ".2f"),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--sections",
        nargs="+",
        default=["mpc", "qp", "cosim", "step", "env", "batch", "realtime"],
        choices=["mpc", "qp", "cosim", "step", "env", "batch", "realtime"],
    )
    ap.add_argument(
        "--burners",
        type=int,
        default=4,
        help="busy processes that load the machine in the realtime section (default: 4)",
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="I in {4, 16, 64}, N in {5, 20}, one seed, 4 batch runs (else 12)",
    )
    ap.add_argument("--repeat", type=int, default=2, help="seeds per measurement")
    ap.add_argument("--sizes", type=int, nargs="+", default=None)
    ap.add_argument("--horizons", type=int, nargs="+", default=None)
    ap.add_argument("--controller", default="mpc+q")
    ap.add_argument("--batch-runs", type=int, default=None)
    ap.add_argument("--batch-scenario", default="corridor")
    ap.add_argument("--json", type=Path, default=ROOT / "results" / "bench" / "bench.json")
    args = ap.parse_args()
    quick = args.quick
    sizes = args.sizes or ([4, 16, 64] if quick else [4, 8, 16, 32, 64])
    horizons = args.horizons or ([5, 20] if quick else [5, 10, 20, 40])
    repeat = 1 if quick else args.repeat
    batch_runs = args.batch_runs or (4 if quick else 12)
    cfg = load_config(ROOT / "scenarios.yaml")
    out: dict = {"machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
    out["load_avg"] = [("start", os.getloadavg())]  # 1, 5 and 15 min: others' work on the cores
    m = out["machine"]
    print(
        f"# perl-sumo benchmark, {out['date']}\n{m['cpu']}, {m['cores']} cores, Python "
        f"{m['python']}, " + ", ".join(f"{k} {v}" for k, v in m["versions"].items())
    )
    if "batch" in args.sections:  # first: its workers fork from this process, whose memory
        # after the qp section (its recorded QPs) they would inherit and report as their own
        out["batch"] = batch_section(cfg, batch_runs, args.batch_scenario)
        out["load_avg"].append(("after batch", os.getloadavg()))
    if "mpc" in args.sections:
        out["mpc"] = mpc_section(cfg, sizes, horizons, repeat)
        print("\n## MPC step (paper-s2, affine, point-mass) [us]\n" + table(out["mpc"], MPC_COLS))
        out["load_avg"].append(("after mpc", os.getloadavg()))
    if "qp" in args.sections:
        qp_sizes = args.sizes or ([4, 64] if quick else [4, 16, 64])
        qp_horizons = args.horizons or ([20] if quick else [5, 20, 40])
        out["qp"] = qp_bench.qp_section(cfg, ROOT, quick, qp_sizes, qp_horizons, log)
        print(
            "\n## The MPC's recorded QPs through each solver (per step) [us]\n"
            + table(out["qp"], qp_bench.QP_COLS)
        )
        out["load_avg"].append(("after qp", os.getloadavg()))
    if "cosim" in args.sections:
        out["cosim"] = cosim_section(cfg, args.controller, ["none", "affine"], repeat)
        print("\n## Co-simulation step in SUMO [us per step]\n" + table(out["cosim"], COSIM_COLS))
    if "step" in args.sections:
        out["step"] = step_bench.step_section(cfg, max(repeat, 3))
        print(
            "\n## Per-step work outside the MPC (paper-s2, I = 4, affine, point-mass) [us]\n"
            + table(out["step"], step_bench.STEP_COLS)
        )
        out["load_avg"].append(("after step", os.getloadavg()))
    if "env" in args.sections:
        out["env"] = env_bench.env_section(cfg, max(repeat, 3))
        print(
            "\n## The Gymnasium environment's step over the run loop's (paper-s2, I = 4, "
            "mpc, point-mass) [us]\n" + table(out["env"], env_bench.ENV_COLS)
        )
        out["load_avg"].append(("after env", os.getloadavg()))
    if "batch" in args.sections:
        print(
            f"\n## Batch throughput ({batch_runs} {args.batch_scenario} runs, mpc+q, affine)\n"
            + table(out["batch"], BATCH_COLS)
        )
    if "realtime" in args.sections:
        seeds = [0] if quick else list(range(repeat))
        out["realtime"] = realtime.realtime_section(cfg, ROOT, args.burners, seeds)
        print(
            f"\n## Real-time factor, quiet and with {args.burners} busy processes\n"
            + table(out["realtime"], realtime.REALTIME_COLS)
        )
        out["load_avg"].append(("after realtime", os.getloadavg()))
    print(
        "\nload average (1, 5, 15 min): "
        + "; ".join(f"{k} {a:.2f} {b:.2f} {c:.2f}" for k, (a, b, c) in out["load_avg"])
    )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    from perl_sumo.experiments.threads import run_threads

    with run_threads():  # one BLAS thread for the re-solved QPs too (PERL_SUMO_BLAS_THREADS)
        main()
