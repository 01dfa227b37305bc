"""CAV traffic at scale: the control step's cost beside SUMO's own step, and its growth with the
number of platoons (issue 20's speed targets).

Runs the corridor's CAV traffic (``mpc+q``, no injected error, seed 0) at each share of
``--shares`` and times, every step and in the same run, the control step (``CavTraffic.step``:
tag and observe the CAVs, manage the platoons, every platoon's MPC, every vehicle's residual,
the commands and the step log) and SUMO's step (``simulationStep``), each by the wall clock and
by this thread's CPU clock (``time.thread_time``: what the step itself costs when the machine's
other work competes for the cores; the wall clock's ratio moves with that load). Prints one line
per share: the mean CAVs and platoons in the simulation, the control step's mean and p99 [ms],
SUMO's mean [ms] and their ratio, by wall and by CPU; then the cost against the number of
platoons (the sweep, by CPU): the control step's mean and p99, SUMO's mean step and their ratio
over the steps of every share with each number of platoons (those of :data:`SWEEP` starred),
beside the least-squares line over all steps; last the scale target over the steps with at least
:data:`TARGET_CAVS` CAVs, met or not, and the machine's load average (``--json`` writes it all).

    python benchmarks/cav_scale.py [--shares 0.25 0.5 1.0] [--duration 100] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np

from perl_sumo.experiments.cav_control import CavTraffic
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.sumo_block import CavConfig
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.command import SumoRun, sumo_args

ROOT = Path(__file__).resolve().parents[1]


def timed_run(share: float, duration_s: float, scenario_name: str = "corridor") -> dict:
    """One CAV-traffic run's per-step control and SUMO times [s] and platoon counts."""
    cfg = load_config(ROOT / "scenarios.yaml")
    scenario = cfg.scenarios[scenario_name]
    assert scenario.sumo is not None
    sumo = dataclasses.replace(
        scenario.sumo, sumocfg=str(ROOT / scenario.sumo.sumocfg), cavs=CavConfig(share=share)
    )
    scenario = dataclasses.replace(scenario, duration_s=duration_s, sumo=sumo)
    backend = SumoBackend()
    cav = CavTraffic(scenario, "mpc+q", cfg.errors["none"], 0, backend)
    steps = round((sumo.depart_s + duration_s) / scenario.dt_s)
    control, simulation, platoons, cavs = [], [], [], []
    control_cpu, simulation_cpu = [], []
    clock, cpu = time.perf_counter, time.thread_time
    backend.start(sumo_args(Path(sumo.sumocfg), scenario.dt_s, SumoRun(seed=0), None))
    try:
        for k in range(steps):
            t0, c0 = clock(), cpu()
            cav.step(round(k * scenario.dt_s, 9))
            t1, c1 = clock(), cpu()
            backend.step()
            t2, c2 = clock(), cpu()
            control.append(t1 - t0)
            simulation.append(t2 - t1)
            control_cpu.append(c1 - c0)
            simulation_cpu.append(c2 - c1)
            platoons.append(len(cav.manager.platoons))
            cavs.append(len(cav.fleet.ids))
    finally:
        backend.close()
    return {
        "control_s": np.array(control),
        "sumo_s": np.array(simulation),
        "control_cpu_s": np.array(control_cpu),
        "sumo_cpu_s": np.array(simulation_cpu),
        "platoons": np.array(platoons),
        "cavs": np.array(cavs),
        "collisions": cav.counts["cav_collisions"],
    }


SWEEP = (1, 5, 10, 20)
"""The platoon counts the sweep prints on their own lines (the issue's sweep)."""
TARGET_CAVS = 100
"""The scale target's steps: those with at least this many CAVs (issue 20: 100 CAVs in up to
20 platoons)."""
TARGET_RATIO, TARGET_P99_MS = 0.5, 5.0
"""The targets: mean control step <= this x SUMO's mean step, its p99 <= this [ms]."""


def summary(control_ms: np.ndarray, sumo_ms: np.ndarray) -> dict:
    """Mean and p99 of the control step, SUMO's mean step and their ratio, over some steps."""
    return {
        "steps": int(control_ms.size),
        "control_mean_ms": float(control_ms.mean()),
        "control_p99_ms": float(np.percentile(control_ms, 99)),
        "sumo_mean_ms": float(sumo_ms.mean()),
        "ratio_mean": float(control_ms.mean() / sumo_ms.mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shares", type=float, nargs="+", default=[0.25, 0.5, 1.0])
    parser.add_argument("--duration", type=float, default=100.0, help="after depart_s [s]")
    parser.add_argument("--scenario", default="corridor")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    load_before = os.getloadavg()
    rows, runs = [], []
    for share in args.shares:
        r = timed_run(share, args.duration, args.scenario)
        runs.append(r)
        wall = summary(1e3 * r["control_s"], 1e3 * r["sumo_s"])
        cpu = summary(1e3 * r["control_cpu_s"], 1e3 * r["sumo_cpu_s"])
        row = {
            "scenario": args.scenario,
            "share": share,
            "steps": wall["steps"],
            "mean_cavs": float(r["cavs"].mean()),
            "max_cavs": int(r["cavs"].max()),
            "mean_platoons": float(r["platoons"].mean()),
            "max_platoons": int(r["platoons"].max()),
            **{k: v for k, v in wall.items() if k != "steps"},
            **{k.replace("_", "_cpu_", 1): v for k, v in cpu.items() if k != "steps"},
            "cav_collisions": int(r["collisions"]),
        }
        rows.append(row)
        print(
            f"{args.scenario} share {share:g}: {row['mean_cavs']:.0f} CAVs (max "
            f"{row['max_cavs']}), {row['mean_platoons']:.1f} platoons (max "
            f"{row['max_platoons']}); control {row['control_mean_ms']:.2f} ms mean, "
            f"{row['control_p99_ms']:.2f} ms p99; SUMO {row['sumo_mean_ms']:.2f} ms; "
            f"ratio {row['ratio_mean']:.2f}; by CPU: control {row['control_cpu_mean_ms']:.2f} ms "
            f"mean, {row['control_cpu_p99_ms']:.2f} ms p99, SUMO {row['sumo_cpu_mean_ms']:.2f} ms, "
            f"ratio {row['ratio_cpu_mean']:.2f}",
            flush=True,
        )
    every = {k: np.concatenate([r[k] for r in runs]) for k in runs[0] if k != "collisions"}
    t, s, n = 1e3 * every["control_cpu_s"], 1e3 * every["sumo_cpu_s"], every["platoons"]
    slope, intercept = np.polyfit(n, t, 1)
    fit = {"ms_per_platoon": float(slope), "ms_at_0_platoons": float(intercept)}
    sweep = []
    print("by the number of platoons (CPU clock; the steps of every share with that many):")
    for k in np.unique(n):
        at = n == k
        row = {"platoons": int(k), **summary(t[at], s[at])}
        row["mean_cavs"] = float(every["cavs"][at].mean())
        row["over_fit"] = row["control_mean_ms"] / (intercept + slope * k)
        sweep.append(row)
        print(
            f"{'*' if k in SWEEP else ' '}{k:3d} platoons: {row['steps']:5d} steps, "
            f"{row['mean_cavs']:5.1f} CAVs, control {row['control_mean_ms']:.2f} ms mean, "
            f"{row['control_p99_ms']:.2f} ms p99, SUMO {row['sumo_mean_ms']:.2f} ms, ratio "
            f"{row['ratio_mean']:.2f}, mean / line {row['over_fit']:.2f}"
        )
    print(f"control step (CPU) ~ {intercept:.3f} ms + {slope:.3f} ms x platoons (least squares)")
    big = every["cavs"] >= TARGET_CAVS
    target: dict = {"cavs_at_least": TARGET_CAVS, "steps": int(big.sum())}
    if big.any():
        target["cpu"] = summary(t[big], s[big])
        target["wall"] = summary(1e3 * every["control_s"][big], 1e3 * every["sumo_s"][big])
        target["max_platoons"] = int(n[big].max())
        c = target["cpu"]
        target["met"] = bool(
            c["ratio_mean"] <= TARGET_RATIO and c["control_p99_ms"] <= TARGET_P99_MS
        )
        print(
            f"steps with >= {TARGET_CAVS} CAVs ({target['steps']}, up to "
            f"{target['max_platoons']} platoons), CPU clock: control {c['control_mean_ms']:.2f} "
            f"ms mean, {c['control_p99_ms']:.2f} ms p99, SUMO {c['sumo_mean_ms']:.2f} ms, ratio "
            f"{c['ratio_mean']:.2f} (wall: ratio {target['wall']['ratio_mean']:.2f}, p99 "
            f"{target['wall']['control_p99_ms']:.2f} ms); target ratio <= {TARGET_RATIO}, p99 <= "
            f"{TARGET_P99_MS} ms: {'met' if target['met'] else 'not met'}"
        )
    else:
        print(f"no step with >= {TARGET_CAVS} CAVs: the scale target not measured")
    load = {"before": list(load_before), "after": list(os.getloadavg())}
    print(f"load average (1, 5, 15 min): before {load_before}, after {tuple(load['after'])}")
    if args.json is not None:
        out = {"rows": rows, "sweep": sweep, "fit": fit, "target": target, "load_avg": load}
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
