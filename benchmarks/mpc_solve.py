"""MPC solve time per step: set-up-once + warm-started vector updates vs a fresh set-up each step.

Runs the paper's Scenario 2 (affine error, MPC alone, point-mass plant) for the platoon sizes
given, records the MPC's per-step wall time (vector update + OSQP solve, as logged in every step
log) and then re-solves the same sequence of QPs with a new OSQP set-up at every step. Prints
medians and their ratio, both measured in this run on this machine.

    python benchmarks/mpc_solve.py [--followers 4 8] [--repeat 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np
import osqp
import scipy.sparse as sp

from perl_sumo import load_config, run
from perl_sumo.mpc import PlatoonMPC

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--followers", type=int, nargs="+", default=[4, 8])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cfg = load_config(ROOT / "scenarios.yaml")
    base = cfg.scenario("paper-s2")
    print(f"{'I':>3} {'N':>3} {'warm median [us]':>17} {'fresh median [us]':>18} "
          f"{'fresh/warm':>10} {'p95 warm [us]':>14}")
    for n in args.followers:
        s = dataclasses.replace(base, followers=n)
        warm = []
        for seed in range(args.repeat):
            steps = run(s, "mpc", cfg.error("affine"), seed=seed).steps
            warm.extend(steps[steps.vehicle == 1]["solve_time_s"].dropna())
        # The same QPs, set up from scratch each step (what a naive implementation does).
        steps = run(s, "mpc", cfg.error("affine"), seed=0).steps
        mpc = PlatoonMPC(s.mpc, s.dt_s, n)
        P = sp.triu(sp.csc_matrix(2.0 * mpc.H), format="csc")
        A = sp.csc_matrix(mpc._A)
        fresh = []
        f = steps[steps.vehicle >= 1]
        times = sorted(f.time_s.unique())[:-1]
        ref = np.column_stack([f.pivot(index="time_s", columns="vehicle", values=c)
                               for c in ("p_ref_m", "v_ref_mps", "a_ref_mps2")])
        lead = steps[steps.vehicle == 0].set_index("time_s")["p_ref_m"]
        N = s.mpc.horizon
        for k, t in enumerate(times[: len(times) - N]):
            row = f[f.time_s == t].sort_values("vehicle")
            x = np.concatenate([row.p_m, row.v_mps, row.a_mps2])
            if k > 0:  # U_{k-1}: the MPC command logged at the previous step
                mpc.u_prev = f[f.time_s == times[k - 1]].sort_values("vehicle").u_mpc_mps.values
            else:
                mpc.u_prev = row.v_mps.to_numpy()
            q, lo, hi = mpc.qp_vectors(x, ref[k + 1:k + N + 1], lead.iloc[k + 1:k + N + 1].values)
            t0 = time.perf_counter()
            prob = osqp.OSQP()
            prob.setup(P, q, A, lo, hi, **mpc._settings)
            prob.solve(raise_error=False)
            fresh.append(time.perf_counter() - t0)
        w, fr = statistics.median(warm), statistics.median(fresh)
        p95 = float(np.percentile(warm, 95))
        print(f"{n:>3} {N:>3} {w * 1e6:>17.1f} {fr * 1e6:>18.1f} {fr / w:>10.2f} "
              f"{p95 * 1e6:>14.1f}")


if __name__ == "__main__":
    main()
