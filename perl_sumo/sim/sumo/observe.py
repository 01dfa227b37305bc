"""Reading the platoon's state from SUMO each step: subscriptions, lanes, the vehicles and stop
lines directly ahead of the followers.

:class:`Observation` is owned by :class:`~perl_sumo.sim.sumo.plant.SumoPlant` and attached to
the platoon's ids once it is placed.

* State: each platoon vehicle's odometer (``VAR_DISTANCE``), speed, acceleration, road and lane,
  subscribed; a vehicle that is gone or off the road (teleported) ends the run with
  :class:`~perl_sumo.errors.PlantError`. The plant adds its position offsets to the odometers.
* Cut-ins: every step the vehicle directly ahead of each follower in its lane is read
  (subscription ``VAR_LEADER`` with look-ahead ``lookahead_m``). SUMO's gap is from the
  follower's front plus its ``minGap`` to that vehicle's rear, so its front is at
  ``p_i + gap + minGap_i + length``. If it is not the platoon predecessor, row ``i`` of
  :attr:`PlatoonState.ahead` is ``[p front, v, a]`` of it (else NaN); a non-platoon vehicle
  there is an intrusion, counted as a cut-in by :class:`~perl_sumo.sim.sumo.counters.
  SafetyCounters` when it is new (one already there at a take-over counts at ``t_0``). A
  platoon vehicle out of order (not the predecessor) fills the row too but is not a cut-in.
* Traffic lights (when the network has any): red and yellow lights as stop rows, where nearer
  than a cut-in (:mod:`perl_sumo.sim.sumo.signals`), with the followers' actuator lag in
  seconds (``tau``, for either reading of the acceleration row).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from perl_sumo.errors import PlantError, RouteEnd
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.files import one_line
from perl_sumo.sim.sumo.signals import SignalWatch

Leader = tuple[str, float] | None
"""A follower's ``VAR_LEADER`` subscription result: ``(id, gap m)`` of the vehicle directly
ahead within the look-ahead (id ``""`` or ``None``: none)."""


class Observation:
    """The platoon's state, lanes and ahead rows read from SUMO (module doc).

    Parameters
    ----------
    backend
        The simulation the platoon drives in.
    lookahead_m
        How far ahead of a follower the vehicle directly ahead is looked for [m].
    signal_lookahead_m
        How far ahead of a follower a traffic light counts [m].
    stop_offset_m
        Where a stop line sits in a follower's ``ahead`` row: line + this (the MPC's
        ``d_min_m``, so that the follower's front stops at the line) [m].
    comfortable_decel_mps2
        The yellow-light rule's deceleration [m/s^2].
    lag_s
        The yellow-light rule's actuator lag: the slowest follower's time constant ``tau`` [s].
    """

    def __init__(
        self,
        backend: SumoBackend,
        lookahead_m: float,
        signal_lookahead_m: float,
        stop_offset_m: float,
        comfortable_decel_mps2: float,
        lag_s: float,
    ):
        self.backend = backend
        self.lookahead_m = lookahead_m
        self.signal_lookahead_m = signal_lookahead_m
        self.stop_offset_m = stop_offset_m
        self.comfortable_decel_mps2 = comfortable_decel_mps2
        self.lag_s = lag_s
        self.ids: list[str] = []
        """The platoon's SUMO ids, leader first (set by :meth:`attach`)."""
        self.lanes: list[str] = []
        """SUMO lane of each platoon vehicle (leader first) at the last :meth:`read`."""
        self.signals: SignalWatch | None = None
        """The traffic lights' stop rows and red-light counts; ``None`` without lights."""
        self._platoon: frozenset[str] = frozenset()
        self._min_gap = np.zeros(0)
        self._results: list[dict[int, Any]] = []
        self._vars: tuple[int, ...] = ()

    def attach(self, ids: Sequence[str]) -> None:
        """Subscribe to the platoon ``ids`` (leader first; the followers' vehicle ahead too)
        and, in a network with traffic lights, watch them."""
        self.ids = list(ids)
        self._platoon = frozenset(ids)
        self._results, self.lanes = [], []
        tc = self.backend.tc
        self._vars = (
            tc.VAR_SPEED,
            tc.VAR_DISTANCE,
            tc.VAR_ROAD_ID,
            tc.VAR_ACCELERATION,
            tc.VAR_LEADER,
            tc.VAR_LANE_ID,
        )
        self._invalid = tc.INVALID_DOUBLE_VALUE
        for j, vid in enumerate(self.ids):
            self.backend.subscribe_vehicle(
                vid,
                self._vars if j else self._vars[:4] + self._vars[5:],
                leader_dist=self.lookahead_m if j else None,
            )
        api = self.backend.api
        self._min_gap = np.array([api.vehicle.getMinGap(vid) for vid in self.ids])
        self.signals = None
        if api.trafficlight.getIDCount() > 0:
            self.signals = SignalWatch(
                self.ids,
                self.signal_lookahead_m,
                self.stop_offset_m,
                self.comfortable_decel_mps2,
                self.lag_s,
            )

    @property
    def red_light_violations(self) -> int:
        """Platoon vehicles' fronts that crossed a stop line while its light was red."""
        return 0 if self.signals is None else self.signals.violations

    def read(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Odometers [m], speeds [m/s] and SUMO's accelerations [m/s^2] (leader first, shape
        ``(I + 1,)`` each) at plant time ``t`` [s]; raise if a platoon vehicle is gone."""
        results = self.backend.api.vehicle.getAllSubscriptionResults()
        speed, distance, road, accel, _, lane_var = self._vars
        invalid = self._invalid
        rows = [results.get(vid) for vid in self.ids]
        odometer, v, a, lanes = [], [], [], []
        for vid, r in zip(self.ids, rows, strict=True):
            if r is None:
                arrived = vid in self.backend.api.simulation.getArrivedIDList()
                if arrived and vid == self.ids[0]:  # the platoon's drive is over: not a fault
                    raise RouteEnd(
                        f"the leader '{vid}' arrived at the end of its route at t={t:.2f} s"
                    )
                raise PlantError(
                    f"vehicle '{vid}' left the simulation at t={t:.2f} s"
                    + (" (arrived at the end of its route)" if arrived else "")
                )
            d = r[distance]
            if not r[road] or d == invalid:
                raise PlantError(f"vehicle '{vid}' left the road (teleported) at t={t:.2f} s")
            odometer.append(d)
            v.append(r[speed])
            a.append(r[accel])
            lanes.append(r[lane_var])
        self._results = rows
        self.lanes = lanes
        return np.array(odometer), np.array(v), np.array(a)

    def leaders(self) -> list[Leader]:
        """Each follower's vehicle directly ahead at the last :meth:`read` (:data:`Leader`)."""
        var = self._vars[4]
        return [r.get(var) for r in self._results[1:]]

    def ahead(
        self, p: np.ndarray, v: np.ndarray, now_s: float
    ) -> tuple[np.ndarray, list[tuple[str, str]]]:
        """The followers' ahead rows (I, 3) [p front m, v m/s, a m/s^2] at SUMO time ``now_s``
        for the platoon at positions ``p`` and speeds ``v`` (leader first): the vehicle
        directly ahead where it is not the predecessor, or a red or yellow light's stop line
        where nearer (NaN rows: neither); and the ``(intruder, follower)`` pairs of foreign
        vehicles directly ahead, in follower order."""
        ahead, intruders = self._vehicles_ahead(p)
        if self.signals is None:
            return ahead, intruders
        api = self.backend.api
        stops = self.signals.update(api.vehicle, api.trafficlight, now_s, p[1:], v[1:])
        if not self.signals.stopping:  # no stop row: the cut-in rows stand as they are
            return ahead, intruders
        nearer = np.isnan(ahead[:, 0]) | (stops[:, 0] < ahead[:, 0])
        ahead[nearer] = stops[nearer]
        return ahead, intruders

    def _vehicles_ahead(self, p: np.ndarray) -> tuple[np.ndarray, list[tuple[str, str]]]:
        """Rows [p front, v, a] of the vehicle directly ahead of each follower when it is not
        its predecessor (NaN rows otherwise), and the foreign ones' (intruder, follower)."""
        api, ids = self.backend.api, self.ids
        ahead = np.full((len(ids) - 1, 3), np.nan)
        intruders: list[tuple[str, str]] = []
        for i, leader in enumerate(self.leaders()):
            if not leader or not leader[0] or leader[0] == ids[i]:
                continue
            vid, gap = leader
            length = api.vehicle.getLength(vid)
            ahead[i] = (
                p[i + 1] + gap + self._min_gap[i + 1] + length,
                api.vehicle.getSpeed(vid),
                api.vehicle.getAcceleration(vid),
            )
            if vid not in self._platoon:  # else the platoon out of order: not a cut-in
                intruders.append((vid, ids[i + 1]))
        return ahead, intruders


def lost_vehicle(
    backend: SumoBackend, ids: Sequence[str], exc: BaseException, t: float
) -> PlantError:
    """The PlantError for a command SUMO refused at plant time ``t`` [s]: it names a platoon
    vehicle (of ``ids``) that is gone, if any."""
    try:
        present = set(backend.api.vehicle.getIDList())
    except backend.errors:
        present = set(ids)
    for vid in ids:
        if vid not in present:
            return PlantError(f"vehicle '{vid}' left the simulation at t={t:.2f} s")
    return PlantError(f"SUMO refused a command at t={t:.2f} s: {one_line(exc)}")
