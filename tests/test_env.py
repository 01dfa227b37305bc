"""The Gymnasium environment perl_sumo/PlatoonResidual-v0: Gymnasium's own checker, the run loop
under the agent (a zero action is the mpc run, the fuzzy-Q learner as the policy is the mpc+q
run, step for step), the reward as the paper's errors, collisions, seeding, SUMO and vectorised
use. Skipped without gymnasium (an optional extra: pip install 'perl-sumo[gym]')."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import perl_sumo.envs  # noqa: E402  (registers the environment)
from perl_sumo.control.residual import make_residual  # noqa: E402
from perl_sumo.envs.platoon_residual import OBSERVATION, seen_state  # noqa: E402
from perl_sumo.experiments.runner import STREAMS, run  # noqa: E402
from perl_sumo.scenario.loader import load_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "scenarios.yaml"
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"
NUMBERS = ["p_m", "v_mps", "a_mps2", "u_mpc_mps", "u_cmd_mps", "u_applied_mps", "spacing_m"]
"""Step-log columns compared between the environment's episode and the run."""


def _make(**kw):
    """The environment on the shipped scenarios, on the point-mass plant unless told."""
    kw.setdefault("plant", "pointmass")
    return gymnasium.make(perl_sumo.envs.ENV_ID, config=CONFIG, **kw).unwrapped


def _episode(env, policy, seed):
    """Run one episode with ``policy(info) -> residual [m/s]`` (and its ``learn`` after each
    step); return the rewards, the last step's flags and info."""
    obs, info = env.reset(seed=seed)
    rewards = []
    while True:
        before = info
        action = policy.act(info) / env.residual_range_mps
        obs, reward, terminated, truncated, info = env.step(action)
        assert env.observation_space.contains(obs)
        policy.learn(before, info)
        rewards.append(reward)
        if terminated or truncated:
            return rewards, terminated, truncated, info


class Zero:
    def act(self, info):
        return np.zeros(len(info["u_mpc"]))

    def learn(self, before, after):
        pass


class FuzzyQ:
    """The project's fuzzy-Q learner as a policy: its command minus the MPC's is the action,
    and it learns from the measured transition, as the run loop has it do."""

    def __init__(self, scenario, seed):
        rng = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(STREAMS)][1]
        self.learner = make_residual("q", scenario, None, rng)  # the run's learner stream

    def act(self, info):
        return self.learner.command(info["u_mpc"], seen_state(info)) - info["u_mpc"]

    def learn(self, before, after):
        state, next_state = seen_state(before), seen_state(after)
        self.learner.observe(state, before["u_mpc"], after["u_cmd"], next_state)


def _compare(episode: pd.DataFrame, steps: pd.DataFrame):
    assert len(episode) == len(steps)
    for column in NUMBERS:
        a, b = episode[column].to_numpy(), steps[column].to_numpy()
        assert np.allclose(a, b, rtol=0, atol=1e-9, equal_nan=True), column


def test_gymnasiums_checker_passes():
    env = _make(scenario="paper-s2", error="affine")
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (len(OBSERVATION) * 4,)
    assert env.action_space.shape == (4,)


def test_zero_action_is_the_mpc_run_and_the_reward_its_errors():
    cfg = load_config(CONFIG)
    env = _make(scenario="paper-s2", error="affine")
    rewards, terminated, truncated, info = _episode(env, Zero(), seed=3)
    assert truncated and not terminated and info["status"] == "ok"
    result = env.result()
    reference = run(cfg.scenario("paper-s2"), "mpc", cfg.error("affine"), seed=3)
    _compare(result.steps, reference.steps)
    assert len(rewards) == cfg.scenario("paper-s2").steps
    # the rewards sum to minus CAE_p + CAE_v, less t_0's errors (zero: the platoon starts on
    # its reference)
    m = reference.metrics
    assert -sum(rewards) == pytest.approx(m["CAE_p"] + m["CAE_v"], rel=1e-12)


def test_fuzzy_q_as_the_policy_is_the_mpc_q_run_step_for_step():
    cfg = load_config(CONFIG)
    scenario = cfg.scenario("paper-s2")
    env = _make(scenario="paper-s2", error="quadratic")
    _episode(env, FuzzyQ(scenario, seed=2), seed=2)
    reference = run(scenario, "mpc+q", cfg.error("quadratic"), seed=2)
    _compare(env.result().steps, reference.steps)
    assert env.result().metrics["CAE_p"] == pytest.approx(reference.metrics["CAE_p"], rel=1e-9)


def test_observation_is_what_the_controller_measures():
    env = _make(scenario="paper-s2", error="affine")
    obs, info = env.reset(seed=0)
    fields = obs.reshape(4, len(OBSERVATION))
    assert np.allclose(fields[:, 2], info["u_mpc"])  # the MPC's command of this step
    v0 = info["v_mps"]
    assert np.allclose(fields[:, 3], v0) and np.allclose(fields[:, 4], v0)  # a_0 = 0: v_0
    obs, *_, info = env.step(np.full(4, 0.5))
    fields = obs.reshape(4, len(OBSERVATION))
    assert np.allclose(fields[:, 3], info["u_cmd"])  # sent: the MPC's + 0.5 x 5 m/s
    # realised v_0 + a_1 / g with the MPC's model (tau 0.5 s, dt 0.1 s: g = 2 1/s), not the
    # injected error's command: the affine error makes it 0.1 + 1.1 u, seen only through a_1
    assert np.allclose(fields[:, 4], v0 + info["a_mps2"] / 2.0)
    assert not np.allclose(fields[:, 4], fields[:, 3])


def test_collision_terminates_and_the_episode_ends():
    env = _make(scenario="paper-s2", error="none")
    env.reset(seed=0)
    for _ in range(1000):
        _, reward, terminated, truncated, info = env.step(np.ones(4))  # +5 m/s, every step
        if terminated or truncated:
            break
    assert terminated and not truncated and info["status"] == "collision"
    assert env.result().status == "collision" and np.isfinite(reward)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))


def test_reset_seeds_everything():
    env = _make(scenario="paper-s2", error="affine")
    first = [env.reset(seed=5)[0]] + [env.step(np.full(4, 0.1))[0] for _ in range(5)]
    again = [env.reset(seed=5)[0]] + [env.step(np.full(4, 0.1))[0] for _ in range(5)]
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert env.reset(seed=5)[1]["seed"] == 5
    env.reset(seed=7)
    drawn = env.reset()[1]["seed"]  # drawn from the environment's generator, seeded by 7
    env.reset(seed=7)
    assert env.reset()[1]["seed"] == drawn


def test_bad_names_are_one_line():
    with pytest.raises(perl_sumo.errors.ConfigError, match="did you mean 'affine'"):
        _make(scenario="paper-s2", error="afine")
    with pytest.raises(perl_sumo.errors.ConfigError, match="did you mean 'paper-s2'"):
        _make(scenario="paper-s3")
    with pytest.raises(perl_sumo.errors.ConfigError, match="unknown plant 'pointmas'"):
        _make(scenario="paper-s2", plant="pointmas")


def _sumo_config(tmp_path) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(f"""scenarios:
  road:
    duration_s: 3.0
    leader: {{profile: constant, speed_mps: 15.0}}
    sumo: {{sumocfg: {STRAIGHT}}}
""")
    return path


@pytest.mark.sumo
def test_sumo_plant_zero_action_is_the_mpc_run(tmp_path):
    path = _sumo_config(tmp_path)
    env = gymnasium.make(perl_sumo.envs.ENV_ID, config=path, scenario="road").unwrapped
    assert env.plant_name == "sumo"  # as perl-sumo run: SUMO for a scenario with a sumo block
    check_env(env, skip_render_check=True)
    _episode(env, Zero(), seed=1)
    folder = env._folder
    env.close()
    assert folder is not None and not folder.exists()  # SUMO's outputs removed
    cfg = load_config(path)
    from perl_sumo.experiments.single import run as run_in_sumo

    reference = run_in_sumo(cfg, "road", "mpc", "affine", seed=1)
    _compare(env.result().steps, reference.steps)


@pytest.mark.sumo
def test_async_vector_env_one_libsumo_per_process(tmp_path):
    path = _sumo_config(tmp_path)

    def make():
        return gymnasium.make(perl_sumo.envs.ENV_ID, config=path, scenario="road")

    envs = gymnasium.vector.AsyncVectorEnv([make, make], context="spawn")
    try:
        obs, _ = envs.reset(seed=[0, 0])
        assert obs.shape == (2, len(OBSERVATION) * 4)
        for _ in range(5):
            obs, _, terminated, _, _ = envs.step(np.zeros((2, 4)))
        assert np.array_equal(obs[0], obs[1])  # two SUMOs, the same seed: the same run
        assert not terminated.any()
    finally:
        envs.close()
