"""Reading the platoon's state from SUMO each step: subscriptions, cut-ins, safety counters.

A mixin of :class:`~perl_sumo.sim.sumo.plant.SumoPlant` (it uses the plant's backend, ids and
state).

* Cut-ins: every step the vehicle directly ahead of each follower in its lane is read
  (subscription ``VAR_LEADER`` with look-ahead ``lookahead_m``). SUMO's gap is from the
  follower's front plus its ``minGap`` to that vehicle's rear, so its front is at
  ``p_i + gap + minGap_i + length``. If it is not the platoon predecessor, row ``i`` of
  :attr:`PlatoonState.ahead` is ``[p front, v, a]`` of it (else NaN); a non-platoon vehicle
  starting to be directly ahead of a follower counts one cut-in (:attr:`SumoPlant.cutins`;
  one already there at a take-over counts at ``t_0``). A platoon vehicle out of order (not the
  predecessor) fills the row too but is not a cut-in.
* Counters: collisions (SUMO's collision detection, ``warn``) involving a platoon vehicle, a pair
  counted once per contiguous contact; emergency brakings, vehicle-steps in which a platoon
  vehicle decelerated harder than its ``emergencyDecel``; emergency stops as SUMO reports them.
* Car-following baselines: :meth:`Observation.follow_speeds` asks SUMO for the speed each
  follower's model chooses, from the same step's ``VAR_LEADER`` subscription.
"""

from __future__ import annotations

import time

import numpy as np

from perl_sumo.errors import PlantError
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.sim.sumo.files import one_line
from perl_sumo.sim.sumo.limits import apply_vehicle_attributes
from perl_sumo.sim.sumo.signals import SignalWatch

FREE_GAP_M = 1.0e6
"""Gap given to ``getFollowSpeed`` when no vehicle is ahead within the look-ahead [m]."""


class Observation:
    """State reading, cut-ins and counters of :class:`~perl_sumo.sim.sumo.plant.SumoPlant`.

    Attributes
    ----------
    collisions
        Collisions involving a platoon vehicle (a pair counted once per contiguous contact).
    collision_events
        ``(t_s, collider, victim)`` of each counted collision (plant time).
    cutins
        Cut-ins: a vehicle not of the platoon becoming directly ahead of a follower (a pair
        counted once per contiguous stay).
    cutin_events
        ``(t_s, intruder, follower)`` of each counted cut-in (plant time).
    emergency_brakes
        Vehicle-steps in which a platoon vehicle decelerated harder than ``emergency_decel``
        (SUMO warns about strong braking but exposes no count of it).
    emergency_decel
        Each platoon vehicle's ``emergencyDecel`` (leader first) [m/s^2], read at ``reset``.
    emergency_stops
        Vehicle-steps of platoon vehicles that SUMO reported as emergency stops
        (``simulation.getEmergencyStoppingVehiclesIDList``).
    insert_retries
        Insertions SUMO refused although the lane looked clear (a vehicle changed into the
        stretch during the insertion step), retried later; each leaves the vehicles SUMO did
        insert in SUMO's outputs for that one time step.
    """

    def _reset_counters(self) -> None:
        self.collisions = 0
        self.collision_events: list[tuple[float, str, str]] = []
        self.cutins = 0
        self.cutin_events: list[tuple[float, str, str]] = []
        self.emergency_brakes = 0
        self.emergency_stops = 0
        self.timing = {
            "sumo_step": 0.0,
            "read": 0.0,
            "write": 0.0,
            "steps": 0,
            "reset": 0.0,
            "follow": 0.0,
        }
        self._contacts: set[tuple[str, str]] = set()
        self._intrusions: set[tuple[str, str]] = set()
        self._departed: list[str] = []
        self._types: dict[str, str] = {}
        """With ``follower_vtype``: the vType of each departed vehicle."""
        self.insert_retries = 0
        self._signals: SignalWatch | None = None
        self._follow_limits: list[tuple[float, float, float]] | None = None

    def _subscribe(self) -> None:
        apply_vehicle_attributes(
            self.backend.api, self.ids, self.vtype_limits, self.lengths_m, self.own_vtypes
        )
        tc = self.backend.tc
        self._vars = (
            tc.VAR_SPEED,
            tc.VAR_DISTANCE,
            tc.VAR_ROAD_ID,
            tc.VAR_ACCELERATION,
            tc.VAR_LEADER,
            tc.VAR_LANE_ID,
        )
        self._estop_var = tc.VAR_EMERGENCYSTOPPING_VEHICLES_IDS
        self._invalid = tc.INVALID_DOUBLE_VALUE
        for j, vid in enumerate(self.ids):
            self.backend.subscribe_vehicle(
                vid,
                self._vars if j else self._vars[:4] + self._vars[5:],
                leader_dist=self.sumo.lookahead_m if j else None,
            )
        self.backend.api.simulation.subscribe([self._estop_var])
        api = self.backend.api
        self._min_gap = np.array([api.vehicle.getMinGap(vid) for vid in self.ids])
        self.emergency_decel = np.array([api.vehicle.getEmergencyDecel(vid) for vid in self.ids])
        self._brake_limit = self.emergency_decel + 1e-9
        self._platoon = set(self.ids)
        if api.trafficlight.getIDCount() > 0:
            self._signals = SignalWatch(
                self.ids,
                self.sumo.signal_lookahead_m,
                self.stop_offset_m,
                self.comfortable_decel_mps2,
                float(np.max(1.0 / np.asarray(self.model.gain))),  # the slowest follower's
            )

    @property
    def red_light_violations(self) -> int:
        """Platoon vehicles' fronts that crossed a stop line while its light was red."""
        return 0 if self._signals is None else self._signals.violations

    def _ahead_and_lights(self, t: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """:meth:`_ahead`, with a red or yellow light's stop line where it is nearer."""
        ahead = self._ahead(t, p)
        if self._signals is None:
            return ahead
        api = self.backend.api
        now = self.t0_sumo_s + t if np.isfinite(self.t0_sumo_s) else api.simulation.getTime()
        stops = self._signals.update(api.vehicle, api.trafficlight, now, p[1:], v[1:])
        if not self._signals.stopping:  # no stop row: the cut-in rows stand as they are
            return ahead
        nearer = np.isnan(ahead[:, 0]) | (stops[:, 0] < ahead[:, 0])
        ahead[nearer] = stops[nearer]
        return ahead

    def follow_speeds(self, state: PlatoonState | None = None) -> np.ndarray | None:
        """The speed [m/s] each follower's SUMO car-following model chooses now, shape (I,);
        ``None`` with :attr:`native_followers` (SUMO applies it itself).

        For follower ``i`` with speed ``state.v[i]`` (``state``: the current state, the
        default; the gaps are always the current step's) and the vehicle directly ahead of it
        in SUMO (its predecessor or a cut-in, from the step's ``VAR_LEADER`` subscription):
        ``vehicle.getFollowSpeed(follower, v, gap, v_ahead, apparentDecel_ahead, id_ahead)``,
        with no vehicle within ``lookahead_m`` a free road (gap 1e6 m). Then SUMO's
        ``moveHelper`` bounds: at most ``min(lane speed limit x speedFactor, maxSpeed,
        v + accel dt)``, at least ``v - emergencyDecel dt`` (and 0); ``maxSpeed``, ``accel``
        and ``emergencyDecel`` (the vTypes', set before the run) are read once per run. The
        model is the followers' vType's (``follower_model``, else ``vtype``'s own). This is the
        speed the model wants at the next step;
        :func:`perl_sumo.sim.sumo.baselines.speed_command` makes it a command for the lagged
        vehicle. Stateful models (ACC/CACC control-mode hysteresis)
        update their state on the first call in a time step, as SUMO's own call would; call
        it at most once per step.
        """
        if self._state is None:
            raise RuntimeError("SumoPlant.follow_speeds called before reset")
        if self.native_followers:
            return None
        start = time.perf_counter()
        s = self._state if state is None else state
        api, dt, var = self.backend.api, self.model.dt_s, self._vars[4]
        veh = api.vehicle
        out = np.empty(self.n)
        try:
            if self._follow_limits is None:  # the vTypes' constants, read once per run
                self._follow_limits = [
                    (veh.getMaxSpeed(vid), veh.getAccel(vid), veh.getEmergencyDecel(vid))
                    for vid in self.ids[1:]
                ]
            for i in range(self.n):
                vid, v = self.ids[i + 1], max(float(s.v[i]), 0.0)
                max_speed, accel, emergency = self._follow_limits[i]
                allowed = veh.getAllowedSpeed(vid)
                leader = self._results[i + 1].get(var)
                if leader and leader[0]:
                    lid, gap = leader
                    speed = veh.getFollowSpeed(
                        vid, v, gap, veh.getSpeed(lid), veh.getApparentDecel(lid), lid
                    )
                else:
                    speed = veh.getFollowSpeed(vid, v, FREE_GAP_M, allowed, veh.getDecel(vid), "")
                v_max = min(allowed, max_speed, v + accel * dt)
                v_min = min(v - emergency * dt, v_max)
                out[i] = max(min(speed, v_max), v_min, 0.0)
        except self.backend.errors as exc:
            raise self._lost(exc, s.time_s) from None
        self.timing["follow"] += time.perf_counter() - start
        return out

    def _read(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, speeds and SUMO's accelerations (leader first); raise if one is gone."""
        results = self.backend.api.vehicle.getAllSubscriptionResults()
        speed, distance, road, accel, _, lane_var = self._vars
        invalid = self._invalid
        rows = [results.get(vid) for vid in self.ids]
        odometer, v, a, lanes = [], [], [], []
        for vid, r in zip(self.ids, rows, strict=True):
            if r is None:
                arrived = vid in self.backend.api.simulation.getArrivedIDList()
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
        return np.array(odometer) + self.p0, np.array(v), np.array(a)

    def _ahead(self, t: float, p: np.ndarray) -> np.ndarray:
        """Rows [p front, v, a] of the vehicle directly ahead of each follower when it is not
        its predecessor (NaN rows otherwise); counts the cut-ins."""
        api, var, ids = self.backend.api, self._vars[4], self.ids
        ahead = np.full((self.n, 3), np.nan)
        intrusions = set()
        for i, r in enumerate(self._results[1:]):
            leader = r.get(var)
            if not leader or not leader[0] or leader[0] == ids[i]:
                continue
            vid, gap = leader
            length = api.vehicle.getLength(vid)
            ahead[i] = (
                p[i + 1] + gap + self._min_gap[i + 1] + length,
                api.vehicle.getSpeed(vid),
                api.vehicle.getAcceleration(vid),
            )
            if vid in self._platoon:
                continue  # the platoon out of order: reported, not a cut-in
            pair = (vid, self.ids[i + 1])
            intrusions.add(pair)
            if pair not in self._intrusions:
                self.cutins += 1
                self.cutin_events.append((round(t, 9), *pair))
        self._intrusions = intrusions
        return ahead

    def _count(self, t: float, v_prev: np.ndarray, v: np.ndarray) -> None:
        """Update the collision, emergency-braking and emergency-stop counters."""
        api = self.backend.api
        decel = (v_prev - v) / self.model.dt_s
        self.emergency_brakes += int(np.count_nonzero(decel > self._brake_limit))
        stops = api.simulation.getSubscriptionResults().get(self._estop_var, ())
        if stops:
            self.emergency_stops += sum(vid in self._platoon for vid in stops)
        collisions = api.simulation.getCollisions()
        if not (collisions or self._contacts):
            return
        contacts = set()
        for c in collisions:
            if c.collider in self._platoon or c.victim in self._platoon:
                pair = (c.collider, c.victim)
                contacts.add(pair)
                if pair not in self._contacts:
                    self.collisions += 1
                    self.collision_events.append((round(t, 9), c.collider, c.victim))
        self._contacts = contacts

    def _lost(self, exc: BaseException, t: float) -> PlantError:
        """The PlantError for a refused command: name a platoon vehicle that is gone if any."""
        try:
            present = set(self.backend.api.vehicle.getIDList())
        except self.backend.errors:
            present = set(self.ids)
        for vid in self.ids:
            if vid not in present:
                return PlantError(f"vehicle '{vid}' left the simulation at t={t:.2f} s")
        return PlantError(f"SUMO refused a command at t={t:.2f} s: {one_line(exc)}")
