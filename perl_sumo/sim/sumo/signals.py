"""Traffic lights for the followers: red and yellow lights as stop constraints, red-light counts.

The followers drive in speed mode 96, so SUMO does not stop them at a red light; the MPC must.
Each step, for each follower, the next traffic light on its route (``vehicle.getNextTLS``:
light, link index, distance from the vehicle's front to the stop line, state) within
``signal_lookahead_m`` is a stop constraint when it says stop:

* red (``r``, ``R``, ``u``): stop;
* yellow (``y``, ``Y``): stop only if the follower can still stop comfortably, i.e. its distance
  to the line is at least ``v tau + v^2 / (2 b)`` (``tau`` its actuator lag, ``b`` the
  comfortable deceleration ``vehicle_limits.decel_mps2``); the decision is taken when the
  follower first sees the yellow and kept until that light is green again or passed (a
  follower that goes keeps going through the following red, as a driver who cannot stop does).

A stop is an obstacle in the follower's row of ``PlatoonState.ahead`` (like a cut-in) that
ends standing at ``line + d_min - STOP_MARGIN_M``: the MPC keeps its spacing rows
``p_ahead - p_i >= d_min``, so the follower's front stops :data:`STOP_MARGIN_M` before the line.
Because the MPC's horizon (2 s by default) is shorter than a stop from speed, a standing
obstacle would only be seen when it is too late to brake comfortably; so the obstacle is a
virtual vehicle that, when the follower decides to stop, starts ``d_min + v tau`` ahead of it at
its speed ``v`` and then brakes uniformly to stand exactly there: ``[p + d_min + v tau, v,
-v^2 / (2 s)]`` with ``s = distance - STOP_MARGIN_M - v tau``, moved on in time every step (the
runner predicts it at constant acceleration, stopping at zero speed), like a car braking ahead.
When ``s`` is not positive (or the follower stands) it is the standing obstacle
``[p + distance - STOP_MARGIN_M + d_min, 0, 0]`` itself. The row also lifts the
follower's ``d_max`` to the platoon predecessor, so the platoon splits at the light and the part
behind rejoins after green. When a cut-in is there too, the nearer of the two is the row.

Red-light violations: each step, a platoon vehicle whose next light of the last step is no
longer ahead of it (its front crossed the line) while that link's state is red now counts one
(:attr:`SignalWatch.violations`, ``(SUMO time, vehicle, light)`` in :attr:`SignalWatch.events`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

STOP_MARGIN_M = 1.0
"""How far before the stop line a stopping follower's front is held [m]: the soft QP (when the
hard one is infeasible) may overshoot its rows by its tolerance, never past the line."""
RED = frozenset("rRu")
"""Link states that mean stop (red, red-yellow)."""
YELLOW = frozenset("yY")
"""Link states that mean stop if you can."""


class SignalWatch:
    """Stop rows and red-light counts of one simulation's platoon (module doc).

    Parameters
    ----------
    ids
        SUMO ids of the platoon, leader first.
    lookahead_m
        How far ahead of a follower a light counts [m].
    stop_offset_m
        Added to the stop line's position in the row: the MPC's ``d_min_m`` [m].
    decel_mps2
        Comfortable deceleration of the yellow rule [m/s^2].
    tau_s
        Actuator lag of the yellow rule [s].
    """

    def __init__(
        self,
        ids: list[str],
        lookahead_m: float,
        stop_offset_m: float,
        decel_mps2: float,
        tau_s: float,
    ):
        self.ids = list(ids)
        self.lookahead_m = lookahead_m
        self.stop_offset_m = stop_offset_m
        self.decel_mps2 = decel_mps2
        self.tau_s = tau_s
        self.violations = 0
        """Red-light violations of platoon vehicles."""
        self.events: list[tuple[float, str, str]] = []
        """``(SUMO time s, vehicle, light)`` of each violation."""
        self._decided: dict[tuple[str, str, int], bool] = {}
        self._virtual: dict[tuple[str, str, int], tuple[float, float, float, float]] = {}
        self._next: dict[str, tuple[str, int] | None] = {}
        self.stopping = False
        """Whether the last :meth:`update` gave a follower a stop row."""

    def stop_row(self, p_m: float, v_mps: float, distance_m: float) -> tuple[float, float, float]:
        """The obstacle [p front, v, a] that stops a follower at ``p_m`` driving ``v_mps`` with
        its front :data:`STOP_MARGIN_M` before a stop line ``distance_m`` ahead, when it
        decides to stop (module doc)."""
        v = max(v_mps, 0.0)
        lag_m = v * self.tau_s
        room_m = distance_m - STOP_MARGIN_M - lag_m
        if v <= 0.0 or room_m <= 0.0:
            return (p_m + distance_m - STOP_MARGIN_M + self.stop_offset_m, 0.0, 0.0)
        return (p_m + self.stop_offset_m + lag_m, v, -v * v / (2.0 * room_m))

    def _moved(self, key: tuple[str, str, int], now_s: float) -> tuple[float, float, float]:
        """The virtual vehicle of ``key`` at ``now_s``: constant deceleration, then standing."""
        t0, x0, v0, a0 = self._virtual[key]
        if a0 >= 0.0 or v0 <= 0.0:
            return (x0, 0.0, 0.0)
        dt = now_s - t0
        if v0 + a0 * dt <= 0.0:
            return (x0 - v0 * v0 / (2.0 * a0), 0.0, 0.0)
        return (x0 + v0 * dt + 0.5 * a0 * dt * dt, v0 + a0 * dt, a0)

    def update(
        self, vehicle_api: Any, light_api: Any, now_s: float, p: np.ndarray, v: np.ndarray
    ) -> np.ndarray:
        """The stop rows (I, 3) for followers with positions ``p`` and speeds ``v`` (NaN rows:
        no stop), counting the violations since the last call."""
        rows = np.full((len(self.ids) - 1, 3), np.nan)
        self.stopping = False
        for j, vid in enumerate(self.ids):
            upcoming = vehicle_api.getNextTLS(vid)
            first = upcoming[0] if upcoming else None
            before = self._next.get(vid)
            if before is not None and (first is None or (first[0], first[1]) != before):
                light, link = before
                if light_api.getRedYellowGreenState(light)[link] in RED:
                    self.violations += 1
                    self.events.append((round(now_s, 9), vid, light))
            self._next[vid] = None if first is None else (first[0], first[1])
            if j == 0 or first is None:
                continue
            light, link, dist, state = first
            key = (vid, light, link)
            if state in RED or state in YELLOW:
                if key not in self._decided:  # first seen now: red stops, yellow if it can
                    speed = max(float(v[j - 1]), 0.0)
                    need = speed * self.tau_s + speed * speed / (2.0 * self.decel_mps2)
                    self._decided[key] = state in RED or dist >= need
                stop = self._decided[key] and dist <= self.lookahead_m
                if stop and key not in self._virtual:
                    row = self.stop_row(float(p[j - 1]), float(v[j - 1]), float(dist))
                    self._virtual[key] = (now_s, *row)
            else:
                self._decided.pop(key, None)
                self._virtual.pop(key, None)
                stop = False
            if stop:
                rows[j - 1] = self._moved(key, now_s)
                self.stopping = True
        return rows
