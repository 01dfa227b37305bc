"""Train a residual policy of your own on the MPC: the Gymnasium environment
``perl_sumo/PlatoonResidual-v0`` (``pip install 'perl-sumo[gym]'``), no deep learning.

The policy is the simplest residual learner there is: each follower keeps a residual r_i and
moves it by ``gain x e_i`` every step, where ``e_i`` is how far the realised command fell from
what the MPC asked for last step (``u_mpc`` of the last observation minus ``u_realised`` of
this one: the actuator's error once the residual is in). Its one parameter,
the gain, is trained by the cross-entropy method on the environment's return (minus the paper's
position and speed errors): a few thousand environment steps in all. The trained gain is then
evaluated on seeds it never saw, beside ``mpc`` (M) and ``mpc+q`` (M+Q) run as ``perl-sumo run``
runs them.

    python examples/train_residual.py [ITERATIONS] [SAMPLES]     # default: 4 6 (3600 steps)
"""

# %% Set-up
import sys
from pathlib import Path

import gymnasium
import numpy as np

import perl_sumo as ps
import perl_sumo.envs  # registers perl_sumo/PlatoonResidual-v0
from perl_sumo.envs.platoon_residual import OBSERVATION

ROOT = Path(__file__).resolve().parents[1]
ITERATIONS = int(sys.argv[1]) if len(sys.argv) > 1 else 4
SAMPLES = int(sys.argv[2]) if len(sys.argv) > 2 else 6
SCENARIO, ERROR = "paper-s2", "quadratic"
TRAIN_SEEDS, TEST_SEEDS = (100, 101, 102), (0, 1, 2)
MPC, REALISED = OBSERVATION.index("u_mpc_mps"), OBSERVATION.index("u_realised_mps")

env = gymnasium.make(
    "perl_sumo/PlatoonResidual-v0",
    config=ROOT / "scenarios.yaml",
    scenario=SCENARIO,
    error=ERROR,
    plant="pointmass",
)
scale = env.unwrapped.residual_range_mps  # an action of 1 is this residual [m/s]


def episode(gain: float, seed: int) -> tuple[float, int, dict]:
    """One episode of the integral residual with ``gain``: return, steps, the run's metrics."""
    obs, _ = env.reset(seed=seed)
    fields = obs.reshape(-1, len(OBSERVATION))
    residual = np.zeros(len(fields))
    total, steps, done = 0.0, 0, False
    asked = None  # the MPC's command of the last step
    while not done:
        if asked is not None:  # the realised command short of what the MPC asked for
            residual = np.clip(residual + gain * (asked - fields[:, REALISED]), -scale, scale)
        asked = fields[:, MPC].copy()
        obs, reward, terminated, truncated, _ = env.step(residual / scale)
        fields = obs.reshape(-1, len(OBSERVATION))
        total, steps, done = total + reward, steps + 1, terminated or truncated
    return total, steps, env.unwrapped.result().metrics


# %% Train: the cross-entropy method on the gain
rng = np.random.default_rng(0)
mean, std, used = 0.5, 0.4, 0
for iteration in range(ITERATIONS):
    gains = np.clip(rng.normal(mean, std, SAMPLES), 0.0, 2.0)
    returns = []
    for gain in gains:
        seed = TRAIN_SEEDS[int(rng.integers(len(TRAIN_SEEDS)))]
        total, steps, _ = episode(float(gain), seed)
        returns.append(total)
        used += steps
    elite = gains[np.argsort(returns)[-max(2, SAMPLES // 3) :]]
    mean, std = float(elite.mean()), float(elite.std()) + 0.02
    print(f"iteration {iteration}: gain {mean:.3f} +- {std:.3f} (best return {max(returns):.1f})")
print(f"trained on {used} environment steps: gain {mean:.3f}")

# %% Evaluate on unseen seeds, beside M and M+Q
cfg = ps.load_config(ROOT / "scenarios.yaml")
scenario, error = cfg.scenario(SCENARIO), cfg.error(ERROR)
rows = {"mpc (M)": [], "mpc+q (M+Q)": [], "trained gain": []}
for seed in TEST_SEEDS:
    for name, controller in (("mpc (M)", "mpc"), ("mpc+q (M+Q)", "mpc+q")):
        result = ps.run(scenario, controller, error, seed=seed, plant="pointmass")
        rows[name].append(result.metrics["CAE_p"])
    rows["trained gain"].append(episode(mean, seed)[2]["CAE_p"])
env.close()
print(f"\nCAE_p [m] on {SCENARIO} / {ERROR}, seeds {', '.join(map(str, TEST_SEEDS))}:")
for name, values in rows.items():
    print(f"  {name:14s} {np.mean(values):8.1f} +- {np.std(values):6.1f}")
