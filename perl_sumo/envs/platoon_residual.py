"""``perl_sumo/PlatoonResidual-v0``: residual learning on the platoon's MPC as a Gymnasium env.

The environment is the project's run loop (:class:`~perl_sumo.experiments.loop.RunLoop`, built
by :func:`~perl_sumo.experiments.runner.assemble` exactly as ``perl-sumo run`` builds it), with
the agent in the residual learner's place: each step the MPC plans
(:meth:`RunLoop.decide`), the agent's action is every follower's residual, added to the MPC's
command, and the link, the injected actuation error and the plant follow as in a run
(:meth:`RunLoop.advance`). A policy that acts as ``mpc+q``'s fuzzy-Q learner reproduces
``perl-sumo run --controller mpc+q`` step for step; a zero action reproduces ``--controller
mpc``.

Action
    ``Box(-1, 1, (I,))``: follower i's residual is ``action[i] * residual_range_mps`` [m/s]
    (default: the scenario's ``residual.q.max_residual_mps``, the bound of the project's own
    fuzzy-Q residual, 5 m/s in the shipped scenarios); values outside [-1, 1] are clipped.
Observation
    ``Box(-inf, inf, (5 I,))``, follower-major (``obs.reshape(I, 5)``), per follower the fields
    of :data:`OBSERVATION`, all as the controller measures them (through the scenario's sensor
    and uplink when it has them), never the injected error: the position and speed errors
    against the reference ``p - p*`` [m] and ``v - v*`` [m/s], the MPC's command of this step
    [m/s], the command sent last step [m/s] and the last realised command ``v_{k-1} + a_k / g``
    [m/s] (what the actuator made of it through the MPC's lag model: the quantity the
    project's learners learn from). At t_0 the last command and the realised one are
    ``v_0 + a_0 / g``; in the observation after the last step (none follows) the MPC's command
    is the measured speed.
Reward
    ``-(w_p sum_i |p_i - p*_i| + w_v sum_i |v_i - v*_i|)`` of the true state reached, the
    paper's errors (the summand of CAE_p and CAE_v), weights ``reward_weights`` (default
    ``(1, 1)``).
Episode
    ``terminated`` on a collision (a follower's gap below 0; the step's reward counts the
    colliding state), ``truncated`` at the scenario's end (t_K) or when the plant ended the run
    otherwise (a vehicle left SUMO, the platoon diverged); ``info["status"]`` says which in the
    words of :mod:`perl_sumo.records.status`. :meth:`PlatoonResidualEnv.result` is the ended
    episode as a :class:`~perl_sumo.experiments.runner.RunResult` (step log and metrics).
Seeding
    ``reset(seed=s)`` runs the scenario with seed ``s`` as ``perl-sumo run --seed s`` does (the
    actuation noise, sensors, links and SUMO's ``--seed``); ``reset()`` without a seed draws the
    run's seed from the environment's generator.
Plants
    ``plant="pointmass"`` or ``"sumo"`` (default: as ``perl-sumo run``, SUMO when the scenario
    has a ``sumo`` block); in SUMO every environment starts its own libsumo, so a vectorised
    environment needs one process per environment (``gymnasium.vector.AsyncVectorEnv``), and
    SUMO's outputs go to a temporary folder removed by :meth:`close`.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from perl_sumo.control.reference import make_reference
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.execute import choose_plant
from perl_sumo.experiments.loop import RunLoop
from perl_sumo.experiments.platoon_control import ControlledPlatoon
from perl_sumo.experiments.runner import RunResult, assemble, loop_result
from perl_sumo.platoon.model import platoon_model
from perl_sumo.platoon.plant import Plant
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.records import status as st
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.schema import Config
from perl_sumo.sim.sumo.setup import sumo_plant

OBSERVATION = ("p_error_m", "v_error_mps", "u_mpc_mps", "u_sent_mps", "u_realised_mps")
"""The observation's fields per follower, in order (see the module docstring)."""
CONTROLLER = "mpc"
"""What the environment runs under the agent: the MPC, its residual the agent's."""


class AgentResidual:
    """The agent in the residual learner's place: adds :attr:`residual_mps` to the MPC's
    command, learns nothing itself (the agent learns outside the loop)."""

    def __init__(self, n: int):
        self.residual_mps = np.zeros(n)
        """The residual of each follower for the coming step [m/s], shape (I,)."""

    def command(self, u_mpc: np.ndarray, state: PlatoonState) -> np.ndarray:
        return np.asarray(u_mpc, dtype=float) + self.residual_mps

    def observe(self, *args: Any, **kwargs: Any) -> None:
        return None


class PlatoonResidualEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """Residual learning on the platoon's MPC, one episode one run (module docstring).

    Parameters
    ----------
    config
        The experiment file (``scenarios.yaml``) or a loaded :class:`Config`.
    scenario
        A scenario of it.
    error
        The injected error: a preset or one of the file's ``errors``.
    plant
        ``pointmass`` or ``sumo``; default as ``perl-sumo run``.
    residual_range_mps
        The residual an action of 1 means [m/s]; default the scenario's
        ``residual.q.max_residual_mps``.
    reward_weights
        ``(w_p, w_v)`` of the reward [1/m, s/m].
    """

    metadata = {"render_modes": []}  # noqa: RUF012  (gymnasium.Env declares it so)

    def __init__(
        self,
        config: str | Path | Config = "scenarios.yaml",
        scenario: str = "paper-s2",
        error: str = "affine",
        plant: str | None = None,
        residual_range_mps: float | None = None,
        reward_weights: tuple[float, float] = (1.0, 1.0),
    ):
        cfg = config if isinstance(config, Config) else load_config(config)
        self.config_path = Path(cfg.path)
        self.scenario = cfg.scenario(scenario)
        self.error_name = error
        self.error = cfg.error(error)
        self.plant_name = choose_plant(self.scenario, plant)
        scale = self.scenario.residual.q.max_residual_mps
        self.residual_range_mps = float(scale if residual_range_mps is None else residual_range_mps)
        if not self.residual_range_mps > 0:
            raise ConfigError(f"residual_range_mps {residual_range_mps}: must be > 0")
        self.reward_weights = tuple(float(w) for w in reward_weights)
        n = self.n = self.scenario.followers
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (len(OBSERVATION) * n,), np.float64)
        self.gain = platoon_model(self.scenario.dt_s, self.scenario.mpc_dynamics()).gain
        self.reference = make_reference(self.scenario)
        self.agent = AgentResidual(n)
        self.loop: RunLoop | None = None
        self.seed_used = 0
        """The run's seed of the current episode."""
        self._plant: Plant | None = None
        self._folder: Path | None = None
        self._done = False
        self._u_sent = self._u_realised = np.zeros(n)

    # ------------------------------------------------------------------ episode

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._close_plant()
        self.seed_used = int(seed) if seed is not None else int(self.np_random.integers(2**31))
        plant = self._make_plant(self.seed_used)
        self._plant = plant
        self.agent.residual_mps = np.zeros(self.n)
        loop = self.loop = assemble(
            self.scenario,
            CONTROLLER,
            self.error,
            self.seed_used,
            self.error_name,
            plant,
            residual=self.agent,
        )
        loop.started_s = time.perf_counter()
        self._done = not (loop.guarded(loop.start) and loop.guarded(loop.decide))
        view = self._platoon.view
        assert view is not None
        self._u_sent = self._u_realised = view.v + view.a / self.gain
        if self._done:
            self._end()
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        loop = self.loop
        if loop is None or self._done:
            raise RuntimeError("step() after the episode ended: call reset() first")
        residual = np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * self.residual_range_mps
        self.agent.residual_mps = residual
        platoon = self._platoon
        before = platoon.view
        assert before is not None
        ok = loop.guarded(loop.advance)
        reward = self._reward(loop.k)
        if ok:
            view = platoon.view
            assert view is not None
            self._u_sent = platoon.u_cmd.copy()
            self._u_realised = before.v + view.a / self.gain
            if loop.k < loop.steps:
                ok = loop.guarded(loop.decide)
        collided = st.from_loop(loop.status) == st.COLLISION
        self._done = not ok or loop.k >= loop.steps
        if self._done:
            self._end()
        truncated = self._done and not collided
        return self._observation(), reward, collided, truncated, self._info()

    def result(self) -> RunResult:
        """The ended episode as a run's result (step log, metrics, status)."""
        if self.loop is None or not self._done:
            raise RuntimeError("result() before the episode ended")
        assert self._plant is not None
        return loop_result(
            self.scenario, CONTROLLER, self.error_name, self.seed_used, self._plant, self.loop
        )

    def close(self) -> None:
        self._close_plant()
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)
            self._folder = None

    # ------------------------------------------------------------------ parts

    @property
    def _platoon(self) -> ControlledPlatoon:
        assert self.loop is not None, "reset() first"
        (platoon,) = self.loop.platoons
        return platoon

    def _make_plant(self, seed: int) -> Plant | None:
        """The SUMO plant of this episode, or ``None`` (the run's point-mass plant)."""
        if self.plant_name != "sumo":
            return None
        if self._folder is None:
            self._folder = Path(tempfile.mkdtemp(prefix="perl-sumo-env-"))
        return sumo_plant(self.scenario, self.config_path, self._folder / "run", seed)

    def _end(self) -> None:
        """The episode ended: the loop's clock stopped and the plant closed, as a run's end."""
        assert self.loop is not None
        self.loop.closed_s = time.perf_counter()
        self.loop.plant.close()
        self._plant = self.loop.plant

    def _close_plant(self) -> None:
        if self.loop is not None:
            self.loop.plant.close()

    def _observation(self) -> np.ndarray:
        platoon = self._platoon
        view = platoon.view
        assert view is not None and self.loop is not None
        _, x_ref = self.reference.now(min(self.loop.k, self.loop.steps), view)
        n = self.n
        u_mpc = platoon.u_mpc if not self._done else view.v
        fields = (view.p - x_ref[:n], view.v - x_ref[n : 2 * n], u_mpc)
        obs = np.column_stack([*fields, self._u_sent, self._u_realised]).ravel()
        return np.nan_to_num(obs.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)

    def _reward(self, k: int) -> float:
        """Minus the weighted position and speed errors of the true state logged at t_k."""
        return float(self.follower_rewards(k).sum())

    def follower_rewards(self, k: int | None = None) -> np.ndarray:
        """Each follower's share of the reward at t_k (default: now), shape (I,): minus its
        weighted position and speed errors |p_i - p*_i|, |v_i - v*_i| of the true state."""
        assert self.loop is not None, "reset() first"
        k = self.loop.k if k is None else k
        block = self._platoon.log.block[k]  # rows of step_log.ROWS, leader in column 0
        lead = block[:3, 0]
        leader = PlatoonState(0.0, lead, block[0, 1:], block[1, 1:], block[2, 1:])
        _, x_ref = self.reference.now(k, leader)
        n, (w_p, w_v) = self.n, self.reward_weights
        e_p = np.abs(block[0, 1:] - x_ref[:n])
        e_v = np.abs(block[1, 1:] - x_ref[n : 2 * n])
        return -(w_p * e_p + w_v * e_v)

    def _info(self) -> dict[str, Any]:
        """What the controller knows, for a policy that needs more than the array: the seen
        state (``leader`` [p, v, a], the followers' ``p_m``, ``v_mps``, ``a_mps2``), this step's
        MPC command ``u_mpc`` (NaN after the last step), the command sent last step ``u_cmd``,
        the run's ``status``, step ``k``, plant time ``time_s`` and the run's ``seed``."""
        assert self.loop is not None
        platoon = self._platoon
        view = platoon.view
        assert view is not None
        return {
            "status": st.from_loop(self.loop.status),
            "k": self.loop.k,
            "time_s": float(view.time_s),
            "leader": np.array(view.leader, dtype=float),
            "p_m": view.p.copy(),
            "v_mps": view.v.copy(),
            "a_mps2": view.a.copy(),
            "u_mpc": np.full(self.n, np.nan) if self._done else platoon.u_mpc.copy(),
            "u_cmd": self._u_sent.copy(),
            "seed": self.seed_used,
        }


def seen_state(info: dict[str, Any]) -> PlatoonState:
    """The seen state of an ``info`` of :class:`PlatoonResidualEnv` as a
    :class:`PlatoonState` (what the project's residual learners take)."""
    return PlatoonState(info["time_s"], info["leader"], info["p_m"], info["v_mps"], info["a_mps2"])
