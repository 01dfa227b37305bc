"""The PettingZoo ParallelEnv of the platoon (one agent per follower): PettingZoo's own API test,
the single-agent environment's run split per follower. Skipped without pettingzoo."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test

from perl_sumo.envs.platoon_parallel import parallel_env
from perl_sumo.envs.platoon_residual import OBSERVATION, PlatoonResidualEnv

CONFIG = Path(__file__).resolve().parents[1] / "scenarios.yaml"
KW = {"config": CONFIG, "scenario": "paper-s2", "error": "affine", "plant": "pointmass"}


def test_pettingzoos_api_test_passes():
    env = parallel_env(**KW)
    parallel_api_test(env, num_cycles=200)
    assert env.possible_agents == ["f1", "f2", "f3", "f4"]
    assert env.observation_space("f2").shape == (len(OBSERVATION),)


def test_agents_split_the_single_agent_run():
    multi, single = parallel_env(**KW), PlatoonResidualEnv(**KW)
    obs, _ = multi.reset(seed=4)
    joint, _ = single.reset(seed=4)
    rng = np.random.default_rng(0)
    while multi.agents:
        action = rng.uniform(-0.2, 0.2, 4)
        obs, rewards, terms, truncs, _ = multi.step(
            {f"f{i + 1}": action[i : i + 1] for i in range(4)}
        )
        joint, reward, terminated, truncated, _ = single.step(action)
        rows = joint.reshape(4, len(OBSERVATION))
        assert all(np.array_equal(obs[f"f{i + 1}"], rows[i]) for i in range(4))
        assert sum(rewards.values()) == pytest.approx(reward, rel=1e-12)
        assert set(terms.values()) == {terminated} and set(truncs.values()) == {truncated}
    assert truncated and multi.agents == []
    assert multi.env.result().metrics["CAE_p"] == single.result().metrics["CAE_p"]
