"""The speeds SUMO's car-following models choose for the followers (the ``sumo:<model>``
baselines that SUMO does not drive natively, :mod:`perl_sumo.sim.sumo.baselines`).

For follower ``i`` with speed ``v_i`` and the vehicle directly ahead of it in SUMO (its
predecessor or a cut-in, from the step's ``VAR_LEADER`` subscription):
``vehicle.getFollowSpeed(follower, v, gap, v_ahead, apparentDecel_ahead, id_ahead)``, with no
vehicle within ``lookahead_m`` a free road (gap :data:`FREE_GAP_M`). Then SUMO's
``moveHelper`` bounds: at most ``min(lane speed limit x speedFactor, maxSpeed, v + accel dt)``,
at least ``v - emergencyDecel dt`` (and 0); ``maxSpeed``, ``accel`` and ``emergencyDecel`` (the
vTypes', set before the run) are read once per run. The model is the followers' vType's
(``follower_model``, else ``vtype``'s own). This is the speed the model wants at the next step;
:func:`perl_sumo.sim.sumo.baselines.speed_command` makes it a command for the lagged vehicle.
Stateful models (ACC/CACC control-mode hysteresis) update their state on the first call in a
time step, as SUMO's own call would; ask at most once per step.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.observe import Leader

FREE_GAP_M = 1.0e6
"""Gap given to ``getFollowSpeed`` when no vehicle is ahead within the look-ahead [m]."""


class CarFollowing:
    """The followers' car-following speeds in one simulation (module doc).

    Parameters
    ----------
    backend
        The simulation the followers drive in.
    dt_s
        SUMO's step [s].
    """

    def __init__(self, backend: SumoBackend, dt_s: float):
        self.backend = backend
        self.dt_s = dt_s
        self._limits: list[tuple[float, float, float]] | None = None

    def reset(self) -> None:
        """Forget the vTypes' constants (a new run reads them again)."""
        self._limits = None

    def speeds(
        self, followers: Sequence[str], v: np.ndarray, leaders: Sequence[Leader]
    ) -> np.ndarray:
        """The speed [m/s] each of ``followers`` (SUMO ids) chooses from speed ``v`` [m/s],
        behind the vehicle directly ahead of it, ``leaders`` (shape ``(I,)`` each).

        Raises
        ------
        the backend's errors
            SUMO refused a call (a vehicle is gone).
        """
        veh, dt = self.backend.api.vehicle, self.dt_s
        if self._limits is None:  # the vTypes' constants, read once per run
            self._limits = [
                (veh.getMaxSpeed(vid), veh.getAccel(vid), veh.getEmergencyDecel(vid))
                for vid in followers
            ]
        out = np.empty(len(followers))
        for i, vid in enumerate(followers):
            speed_i = max(float(v[i]), 0.0)
            max_speed, accel, emergency = self._limits[i]
            allowed = veh.getAllowedSpeed(vid)
            leader = leaders[i]
            if leader and leader[0]:
                lid, gap = leader
                speed = veh.getFollowSpeed(
                    vid, speed_i, gap, veh.getSpeed(lid), veh.getApparentDecel(lid), lid
                )
            else:
                speed = veh.getFollowSpeed(vid, speed_i, FREE_GAP_M, allowed, veh.getDecel(vid), "")
            v_max = min(allowed, max_speed, speed_i + accel * dt)
            v_min = min(speed_i - emergency * dt, v_max)
            out[i] = max(min(speed, v_max), v_min, 0.0)
        return out
