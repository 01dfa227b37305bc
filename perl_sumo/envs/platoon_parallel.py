"""The platoon as a PettingZoo ``ParallelEnv``: one agent per follower (``f1`` .. ``fI``), each
choosing its own residual (``pip install pettingzoo``).

It wraps :class:`~perl_sumo.envs.platoon_residual.PlatoonResidualEnv` (the same run loop, plants,
seeding and episode ends): agent ``fi``'s action is ``Box(-1, 1, (1,))``, follower i's entry of
the single-agent action; its observation ``Box(-inf, inf, (5,))`` is follower i's row of the
single-agent observation (:data:`~perl_sumo.envs.platoon_residual.OBSERVATION`); its reward is
its own share, minus its weighted position and speed errors (the single-agent reward is their
sum). Every agent is terminated on a collision and truncated at the scenario's end (then
``agents`` is empty); an agent missing from ``actions`` adds no residual.

    from perl_sumo.envs.platoon_parallel import parallel_env
    env = parallel_env(config="scenarios.yaml", scenario="paper-s2", error="affine")
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from perl_sumo.envs.platoon_residual import OBSERVATION, PlatoonResidualEnv

Obs = dict[str, np.ndarray]


class PlatoonParallelEnv(ParallelEnv[str, np.ndarray, np.ndarray]):
    """One agent per follower (module docstring); ``kwargs`` as
    :class:`PlatoonResidualEnv`'s."""

    metadata = {"name": "perl_sumo_platoon_residual_v0", "render_modes": []}  # noqa: RUF012

    def __init__(self, **kwargs: Any):
        self.env = PlatoonResidualEnv(**kwargs)
        n = self.env.n
        self.possible_agents = [f"f{i}" for i in range(1, n + 1)]
        self.agents: list[str] = []
        self._obs = spaces.Box(-np.inf, np.inf, (len(OBSERVATION),), np.float64)
        self._act = spaces.Box(-1.0, 1.0, (1,), np.float64)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs

    def action_space(self, agent: str) -> spaces.Box:
        return self._act

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[Obs, dict[str, dict]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._split(obs), {a: self._info(info) for a in self.agents}

    def step(
        self, actions: dict[str, np.ndarray]
    ) -> tuple[Obs, dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]]:
        joint = np.zeros(self.env.n)
        for i, agent in enumerate(self.possible_agents):
            if agent in actions:
                joint[i] = float(np.asarray(actions[agent], dtype=float).reshape(-1)[0])
        obs, _, terminated, truncated, info = self.env.step(joint)
        shares = self.env.follower_rewards()
        agents = self.agents
        rewards = {a: float(shares[self.possible_agents.index(a)]) for a in agents}
        out = (
            {a: o for a, o in self._split(obs).items() if a in agents},
            rewards,
            dict.fromkeys(agents, bool(terminated)),
            dict.fromkeys(agents, bool(truncated)),
            {a: self._info(info) for a in agents},
        )
        if terminated or truncated:
            self.agents = []
        return out

    def close(self) -> None:
        self.env.close()

    def _split(self, obs: np.ndarray) -> Obs:
        rows = obs.reshape(self.env.n, len(OBSERVATION))
        return {a: rows[i].copy() for i, a in enumerate(self.possible_agents)}

    @staticmethod
    def _info(info: dict[str, Any]) -> dict[str, Any]:
        return {"status": info["status"], "k": info["k"], "seed": info["seed"]}


def parallel_env(**kwargs: Any) -> PlatoonParallelEnv:
    """PettingZoo's constructor convention: ``parallel_env(config=..., scenario=..., ...)``."""
    return PlatoonParallelEnv(**kwargs)
