"""What the controller measures: the true platoon state plus Gaussian noise, optionally late.

Each quantity (position, speed, acceleration) of every vehicle, the leader included, gets its
own noise draw from the sensor's seeded generator. With ``delay_steps = d`` the measurement
handed over at step k is the one taken at step k - d (the first one until d steps have passed),
stamped with the current time: the controller does not know it is late. The MPC and the
learners see these values; the step log and the metrics keep the true ones.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.loop_settings import SensingConfig


class Sensor:
    """Turns true states into measured ones; call :meth:`measure` once per step, in order."""

    def __init__(self, cfg: SensingConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self._std = np.array([cfg.position_std_m, cfg.speed_std_mps, cfg.accel_std_mps2])
        self._noisy = bool(np.any(self._std > 0))
        self._past: deque[PlatoonState] = deque(maxlen=cfg.delay_steps + 1)

    def _noise(self, state: PlatoonState) -> PlatoonState:
        if not self._noisy:
            return state
        n = state.p.shape[0]
        # One (3, I + 1) draw per step: rows p, v, a; column 0 the leader.
        e = self.rng.normal(0.0, 1.0, size=(3, n + 1)) * self._std[:, None]
        return PlatoonState(
            state.time_s,
            state.leader + e[:, 0],
            state.p + e[0, 1:],
            state.v + e[1, 1:],
            state.a + e[2, 1:],
            state.ahead,
        )

    def measure(self, state: PlatoonState) -> PlatoonState:
        """The measurement the controller gets at ``state.time_s``."""
        self._past.append(self._noise(state))
        old = self._past[0]
        if old is self._past[-1]:
            return old
        return PlatoonState(state.time_s, old.leader, old.p, old.v, old.a, old.ahead)
