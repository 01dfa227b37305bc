"""The benchmark's ``env`` section: the Gymnasium environment's cost per step over the plain run
loop (see ``run.py``)."""

from __future__ import annotations

import time

import numpy as np
from tables import log  # benchmarks/tables.py, beside this script

WARMUP = 10
"""The first steps of each episode left out (as in ``run.py``'s other sections)."""
ENV_COLS = [
    ("plant", "plant", "s"),
    ("I", "I", "d"),
    ("steps", "steps", "d"),
    ("loop_median_us", "loop med", ".1f"),
    ("env_median_us", "env med", ".1f"),
    ("overhead_median_us", "overhead med", ".1f"),
    ("loop_mean_us", "loop mean", ".1f"),
    ("env_mean_us", "env mean", ".1f"),
    ("overhead_mean_us", "overhead mean", ".1f"),
]


def env_section(cfg, repeat: int) -> list[dict]:
    """``paper-s2`` (I = 4, affine error, point-mass plant, MPC alone): the wall time of a whole
    control step of the run loop (``RunResult.step_timing``, every part summed) and of one
    ``env.step`` with a zero action (the same step, plus the observation, the reward and the
    info), median and mean over ``repeat`` seeds [us]; ``overhead`` is their difference."""
    try:
        import perl_sumo.envs  # noqa: F401  (registers the environment; needs gymnasium)
        from perl_sumo.envs.platoon_residual import PlatoonResidualEnv
    except ImportError as exc:
        log(f"env section skipped: {exc}")
        return []
    from perl_sumo.experiments.runner import run as run_loop  # the point-mass plant

    scenario = cfg.scenario("paper-s2")
    env = PlatoonResidualEnv(cfg, "paper-s2", "affine", plant="pointmass")
    zero = np.zeros(scenario.followers)
    loop_s, env_s = [], []
    for seed in range(repeat):
        result = run_loop(scenario, "mpc", cfg.error("affine"), seed, "affine")
        loop_s.append(sum(result.step_timing.values())[WARMUP:])
        env.reset(seed=seed)
        times = []
        done = False
        while not done:
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(zero)
            times.append(time.perf_counter() - t0)
            done = terminated or truncated
        env_s.append(np.array(times[WARMUP:]))
    env.close()
    loop_us, env_us = 1e6 * np.concatenate(loop_s), 1e6 * np.concatenate(env_s)
    row: dict = {"plant": "pointmass", "I": scenario.followers, "steps": int(env_us.size)}
    for name, stat in (("median", np.median), ("mean", np.mean)):
        row[f"loop_{name}_us"] = float(stat(loop_us))
        row[f"env_{name}_us"] = float(stat(env_us))
        row[f"overhead_{name}_us"] = row[f"env_{name}_us"] - row[f"loop_{name}_us"]
    return [row]
