"""Time per co-simulation step, split into SUMO step, state read, control and speed write.

Runs ``paper-s2`` on the straight road and the ``corridor`` scenario (traffic, free leader) in
SUMO through libsumo with the given controller, and prints the mean time per step of each part,
measured in this run: SUMO's ``simulationStep``, the subscription read, the speed writes (from
the plant's own timers) and the control (MPC + residual + error: the run's wall time outside
the plant, less the one-off start-up).

    python benchmarks/cosim_step.py [--controller mpc+q] [--error affine] [--seed 0]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from perl_sumo import load_config, run
from perl_sumo.plants.sumo import SumoPlant

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="mpc+q")
    ap.add_argument("--error", default="affine")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cfg = load_config(ROOT / "scenarios.yaml")
    print(f"{'scenario':<10} {'steps':>6} {'SUMO step':>10} {'read':>8} {'control':>9} "
          f"{'write':>8} {'total':>8}   [us per step]  start-up [s]")
    for name in ("paper-s2", "corridor"):
        scenario = cfg.scenario(name)
        plant = SumoPlant.from_scenario(scenario, ROOT, seed=args.seed)
        t0 = time.perf_counter()
        result = run(scenario, args.controller, cfg.error(args.error), args.seed, args.error,
                     plant=plant)
        wall = time.perf_counter() - t0
        tm = plant.timing
        steps = max(int(tm["steps"]), 1)
        in_plant = tm["sumo_step"] + tm["read"] + tm["write"] + tm["reset"]
        control = wall - in_plant
        parts = [tm["sumo_step"], tm["read"], control, tm["write"]]
        us = [1e6 * x / steps for x in parts]
        print(f"{name:<10} {steps:>6} {us[0]:>10.1f} {us[1]:>8.1f} {us[2]:>9.1f} {us[3]:>8.1f} "
              f"{sum(us):>8.1f}   {tm['reset']:.2f}  ({result.status})")


if __name__ == "__main__":
    main()
