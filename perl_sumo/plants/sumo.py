"""SUMO plant: the platoon driven in SUMO, with the point-mass plant's actuator lag (eq. 1).

SUMO moves the vehicles; the actuator lag is the same :class:`~perl_sumo.model.VehicleModel` as
in :class:`~perl_sumo.plants.pointmass.PointMassPlant`. The plant keeps each follower's
acceleration ``a_k`` (the one applied over the coming step). ``step(u)`` commands the speed
``v_{k+1} = v_k + a_k dt`` with ``vehicle.setSpeed``, and with SUMO's ballistic update the vehicle
then moves ``p_{k+1} = p_k + (v_k + v_{k+1}) dt / 2 = p_k + v_k dt + a_k dt^2 / 2``, exactly
eq. (1); the new ``a_{k+1} = g (u_k - v_k)`` is computed from the speed SUMO reports. The leader
is commanded its profile's speed at ``t_{k+1}``.

Design points (checked against SUMO 1.28 by ``tests/test_sumo_plant.py``):

* Speed mode :data:`SPEED_MODE` = 96: every "regard" bit off (safe speed, max acceleration, max
  deceleration, right of way, red lights) and both "disregard" bits on (right of way inside
  junctions, speed limit), so SUMO applies the commanded speed as it is: it is not capped by the
  lane's speed limit, the vType's ``maxSpeed``, ``accel``, ``decel`` or ``emergencyDecel``. The
  vType is therefore left unchanged (its ``emergencyDecel`` is what :attr:`emergency_brakes` counts
  against). Lane-change mode 0: no lane changes of SUMO's own.
* Insertion: vehicles are added at ``departPos`` on lane 0 with ``departSpeed``; the vType's
  ``tau`` is set to ``dt`` for the insertion step only (then restored), because SUMO's insertion
  check refuses a follower whose gap is below the car-following model's safe gap (a 15 m gap at
  15 m/s with tau 1 s is refused); ``tau`` plays no role once the speed is commanded.
* Position: ``p`` is the odometer (``vehicle.getDistance``, the distance driven along the route
  since insertion) plus the initial position of the point-mass plant (leader 0, follower ``i`` at
  ``-i spacing``), so it is the same coordinate on any route, across edges and junctions.
* Time: plant time ``t_k = k dt``. The insertion step is ``t_0``; SUMO's clock
  (``simulation.getTime()``) then reads ``t_k + dt``, while SUMO's outputs (FCD, collisions) carry
  ``t_k``.
* Negative speeds: a commanded ``v_{k+1} < 0`` is clipped to 0 (SUMO does not reverse); the
  point-mass plant does not clip, so the two differ only once a vehicle would stop.
* The leader's ``p``, ``v`` are SUMO's; its ``a`` is the profile's, like the point-mass plant's
  leader. For a profile whose speed is piecewise linear on the step grid (constant, phases) SUMO's
  leader position equals the profile's; otherwise (sinusoid) it is the trapezoidal integral of the
  profile's speed, O(dt^2) off the closed form.
* A platoon vehicle that leaves the simulation (removed, arrived at the end of its route,
  teleported) ends the run with :class:`~perl_sumo.errors.PlantError`.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perl_sumo.bridge import SumoBackend
from perl_sumo.config import Dynamics, Scenario
from perl_sumo.errors import PlantError
from perl_sumo.model import VehicleModel
from perl_sumo.plants.base import PlatoonState
from perl_sumo.profiles import Profile, make_profile

SPEED_MODE = 96
"""TraCI speed mode of the platoon vehicles: bits 0-4 off, bit 5 and bit 6 on (see module doc)."""
LANE_CHANGE_MODE = 0
"""TraCI lane-change mode of the platoon vehicles: no lane changes."""
LEADER_ID = "leader"
"""SUMO id of the leader; followers are ``f1`` .. ``fI``."""


@dataclass(frozen=True)
class SumoOptions:
    """How the SUMO plant runs SUMO and places the platoon."""

    route_id: str = "platoon_route"
    """Route (defined in the scenario's route file) the platoon drives."""
    vtype: str = "cav"
    """Vehicle type of all platoon vehicles."""
    leader_depart_pos_m: float | None = None
    """Leader's insertion position on the route's first lane [m]; ``None`` leaves room for the
    followers behind: ``I x spacing + 10``."""
    fcd_output: Path | None = None
    """Write SUMO's floating-car data (with accelerations) to this file."""
    fcd_gzip: bool = False
    """Write the FCD file gzipped (``.gz`` is appended to its name if missing)."""
    collision_output: Path | None = None
    """Write SUMO's collision output to this file."""
    seed: int = 0
    """SUMO's random seed (``--seed``)."""
    gui: bool = False
    """Run ``sumo-gui`` through TraCI instead of libsumo."""
    extra_args: tuple[str, ...] = ()
    """More SUMO command-line arguments, appended last."""


class SumoPlant:
    """The platoon in SUMO, behind the :class:`~perl_sumo.plants.base.Plant` interface.

    Like :class:`~perl_sumo.plants.pointmass.PointMassPlant`, the followers start on their
    references (``spacing_m`` behind one another, at the leader's initial speed and acceleration).
    ``reset`` starts SUMO (closing any simulation this plant had open); ``close`` ends it.

    Parameters
    ----------
    sumocfg
        The SUMO configuration (network and route file with ``route_id`` and ``vtype``).
    profile
        Leader reference; the leader is commanded its speed.
    n_followers
        Number of followers I.
    spacing_m
        Initial front-to-front distance between consecutive vehicles [m].
    dt_s
        Step [s]; SUMO's step length (a whole number of milliseconds).
    dynamics
        The followers' true actuator lag.
    options
        SUMO settings; keyword arguments (fields of :class:`SumoOptions`) override its fields.

    Attributes
    ----------
    collisions
        Collisions involving a platoon vehicle (a pair counted once per contiguous contact).
    collision_events
        ``(t_s, collider, victim)`` of each counted collision.
    emergency_brakes
        Vehicle-steps in which a platoon vehicle decelerated harder than ``emergency_decel``
        (SUMO warns about strong braking but exposes no count of it).
    emergency_decel
        The vType's ``emergencyDecel`` [m/s^2], read from SUMO at ``reset``.
    emergency_stops
        Vehicle-steps of platoon vehicles that SUMO reported as emergency stops
        (``simulation.getEmergencyStoppingVehiclesIDList``).
    timing
        Accumulated wall time [s] of ``sumo_step``, ``read`` (subscription results, checks,
        counters) and ``write`` (speed commands), and the number of ``steps``.
    """

    def __init__(self, sumocfg: Path | str, profile: Profile, n_followers: int, spacing_m: float,
                 dt_s: float, dynamics: Dynamics, options: SumoOptions | None = None,
                 **overrides):
        self.sumocfg = Path(sumocfg)
        self.profile = profile
        self.n = n_followers
        self.spacing_m = spacing_m
        self.model = VehicleModel(dt_s, dynamics)
        self.options = dataclasses.replace(options or SumoOptions(), **overrides)
        if abs(dt_s * 1000.0 - round(dt_s * 1000.0)) > 1e-9 or dt_s <= 0:
            raise ValueError(f"dt_s must be a positive whole number of milliseconds, got {dt_s}")
        self.ids = [LEADER_ID] + [f"f{i}" for i in range(1, n_followers + 1)]
        self.p0 = -spacing_m * np.arange(n_followers + 1)
        """Initial positions (leader first) [m]; ``p = odometer + p0``."""
        depart = self.options.leader_depart_pos_m
        self.leader_depart_pos_m = n_followers * spacing_m + 10.0 if depart is None else depart
        """Leader's insertion position on the first lane of the route [m]."""
        if self.leader_depart_pos_m + self.p0[-1] < 0:
            raise ValueError(f"leader_depart_pos_m = {self.leader_depart_pos_m} m leaves no room "
                             f"for {n_followers} followers {spacing_m} m apart behind the leader")
        self.backend = SumoBackend(gui=self.options.gui)
        self._k = 0
        self._state: PlatoonState | None = None
        self._reset_counters()

    @classmethod
    def from_scenario(cls, scenario: Scenario, sumocfg: Path | str,
                      options: SumoOptions | None = None, **overrides) -> SumoPlant:
        """The SUMO plant for ``scenario``, with the leader profile the runner builds for it."""
        profile = make_profile(scenario.leader,
                               scenario.duration_s + scenario.dt_s * scenario.mpc.horizon,
                               f"scenarios.{scenario.name}.leader")
        return cls(sumocfg, profile, scenario.followers, scenario.spacing_m, scenario.dt_s,
                   scenario.vehicle, options, **overrides)

    # ------------------------------------------------------------------ lifecycle

    def _reset_counters(self) -> None:
        self.collisions = 0
        self.collision_events: list[tuple[float, str, str]] = []
        self.emergency_brakes = 0
        self.emergency_stops = 0
        self.timing = {"sumo_step": 0.0, "read": 0.0, "write": 0.0, "steps": 0}
        self._contacts: set[tuple[str, str]] = set()
        self._platoon = set(self.ids)

    def sumo_args(self) -> list[str]:
        """SUMO's command line (without the binary); an option in ``extra_args`` replaces ours."""
        o = self.options
        ours = [("-c", str(self.sumocfg)), ("--step-length", repr(float(self.model.dt_s))),
                ("--begin", "0"), ("--seed", str(o.seed)), ("--collision.action", "warn"),
                ("--collision.check-junctions", "true"), ("--no-step-log", "true"),
                ("--no-warnings", "true"), ("--duration-log.disable", "true")]
        if o.fcd_output is not None:
            fcd = str(o.fcd_output)
            if o.fcd_gzip and not fcd.endswith(".gz"):
                fcd += ".gz"
            ours += [("--fcd-output", fcd), ("--fcd-output.acceleration", "true")]
        if o.collision_output is not None:
            ours.append(("--collision-output", str(o.collision_output)))
        given = {a.split("=")[0] for a in o.extra_args if a.startswith("-")}
        return [a for pair in ours if pair[0] not in given for a in pair] + list(o.extra_args)

    def reset(self) -> PlatoonState:
        """Start SUMO, insert the platoon at its initial state and return that state."""
        self.close()
        if not self.sumocfg.is_file():
            raise PlantError(f"SUMO configuration not found: {self.sumocfg}")
        self._reset_counters()
        self.backend.start(self.sumo_args())
        try:
            return self._insert()
        except BaseException:
            self.close()
            raise

    def _insert(self) -> PlatoonState:
        api, o = self.backend.api, self.options
        leader0 = self._leader(0.0)
        v0 = max(float(leader0[1]), 0.0)  # everyone starts at the leader's initial speed
        depart0 = self.leader_depart_pos_m
        try:
            tau = api.vehicletype.getTau(o.vtype)
            self.emergency_decel = api.vehicletype.getEmergencyDecel(o.vtype)
            api.vehicletype.setTau(o.vtype, self.model.dt_s)  # let the insertion check pass
            for vid, p0 in zip(self.ids, self.p0, strict=True):
                api.vehicle.add(vid, o.route_id, typeID=o.vtype, depart="now",
                                departLane="0", departPos=repr(float(depart0 + p0)),
                                departSpeed=repr(float(v0)))
                api.vehicle.setSpeedMode(vid, SPEED_MODE)
                api.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE)
            self.backend.step()
            api.vehicletype.setTau(o.vtype, tau)
        except self.backend.errors as exc:
            raise PlantError(f"cannot add the platoon in SUMO ({self.sumocfg}): "
                             f"{' '.join(str(exc).split())}") from None
        present = set(api.vehicle.getIDList())
        for vid, p0 in zip(self.ids, self.p0, strict=True):
            if vid not in present:
                raise PlantError(f"SUMO did not insert vehicle '{vid}' at {depart0 + p0:.2f} m "
                                 f"on route '{o.route_id}' (lane occupied or off the lane?)")
        tc = self.backend.tc
        self._vars = (tc.VAR_SPEED, tc.VAR_DISTANCE, tc.VAR_ROAD_ID)
        self._estop_var = tc.VAR_EMERGENCYSTOPPING_VEHICLES_IDS
        self._invalid = tc.INVALID_DOUBLE_VALUE
        for vid in self.ids:
            api.vehicle.subscribe(vid, self._vars)
        api.simulation.subscribe([self._estop_var])
        self._k = 0
        p, v = self._read(0.0)
        # the followers' a_0 is the leader's, as in the point-mass plant (on their references)
        self._state = PlatoonState(0.0, np.array([p[0], v[0], leader0[2]]), p[1:], v[1:],
                                   np.full(self.n, leader0[2]))
        return self._state

    def close(self) -> None:
        """Close SUMO (safe to call more than once)."""
        self._state = None
        self.backend.close()

    def __enter__(self) -> SumoPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.backend.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ stepping

    def _leader(self, t: float) -> np.ndarray:
        p, v, a = self.profile.state(np.array([t]))
        return np.array([p[0], v[0], a[0]])

    def step(self, u_actuated: np.ndarray) -> PlatoonState:
        """Apply the followers' actuated speed commands [m/s] for one step; return the new state.

        Raises
        ------
        PlantError
            A platoon vehicle left the simulation, or SUMO refused a command.
        """
        s = self._state
        if s is None:
            raise RuntimeError("SumoPlant.step called before reset")
        api, clock = self.backend.api, time.perf_counter
        _, v_next, a_next = self.model.step(s.p, s.v, s.a, np.asarray(u_actuated, dtype=float))
        v_next = np.maximum(v_next, 0.0)  # SUMO does not reverse
        t_next = (self._k + 1) * self.model.dt_s
        leader = self._leader(t_next)
        speeds = np.r_[max(leader[1], 0.0), v_next]
        t0 = clock()
        try:
            for vid, speed in zip(self.ids, speeds.tolist(), strict=True):
                api.vehicle.setSpeed(vid, speed)
            t1 = clock()
            self.backend.step()
        except self.backend.errors as exc:
            raise self._lost(exc, s.time_s) from None
        t2 = clock()
        p, v = self._read(t_next)
        self._count(t_next, np.r_[s.leader[1], s.v], v)
        t3 = clock()
        tm = self.timing
        tm["write"] += t1 - t0
        tm["sumo_step"] += t2 - t1
        tm["read"] += t3 - t2
        tm["steps"] += 1
        self._k += 1
        self._state = PlatoonState(t_next, np.array([p[0], v[0], leader[2]]), p[1:], v[1:],
                                   a_next)
        return self._state

    def _read(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and speeds (leader first) from the subscriptions; raise if one is gone."""
        results = self.backend.api.vehicle.getAllSubscriptionResults()
        speed, distance, road = self._vars
        p = np.empty(self.n + 1)
        v = np.empty(self.n + 1)
        for j, vid in enumerate(self.ids):
            r = results.get(vid)
            if r is None:
                raise PlantError(f"vehicle '{vid}' left the simulation at t={t:.2f} s")
            if not r[road] or r[distance] == self._invalid:
                raise PlantError(f"vehicle '{vid}' left the road (teleported) at t={t:.2f} s")
            p[j] = r[distance] + self.p0[j]
            v[j] = r[speed]
        return p, v

    def _count(self, t: float, v_prev: np.ndarray, v: np.ndarray) -> None:
        """Update the collision, emergency-braking and emergency-stop counters."""
        api = self.backend.api
        decel = (v_prev - v) / self.model.dt_s
        self.emergency_brakes += int(np.sum(decel > self.emergency_decel + 1e-9))
        stops = api.simulation.getSubscriptionResults().get(self._estop_var, ())
        self.emergency_stops += sum(vid in self._platoon for vid in stops)
        contacts = set()
        for c in api.simulation.getCollisions():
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
        return PlantError(f"SUMO refused a command at t={t:.2f} s: {' '.join(str(exc).split())}")
