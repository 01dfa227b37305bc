"""SUMO plant: the platoon driven in SUMO, with the point-mass plant's actuator lag (eq. 1).

SUMO moves the vehicles; the actuator lag is the point-mass plant's (a lag per follower in a
heterogeneous platoon, each follower with a vType of its own: :mod:`perl_sumo.sim.sumo.limits`).
The plant keeps each follower's acceleration ``a_k`` (the one applied over the coming step).
``step(u)`` commands the speed ``v_{k+1} = v_k + a_k dt`` with ``vehicle.setSpeed``, and with
SUMO's ballistic update the vehicle then moves
``p_{k+1} = p_k + (v_k + v_{k+1}) dt / 2 = p_k + v_k dt + a_k dt^2 / 2``, exactly eq. (1);
the new ``a_{k+1} = g (u_k - v_k)`` is computed from the speed SUMO reports.

The leader is either *scripted* (a profile: commanded its profile's speed at ``t_{k+1}``, its
``a`` is the profile's) or *free* (``profile=None``, the scenario's leader profile ``sumo``: not
commanded; it keeps SUMO's speed mode and car-following model and drives in traffic, and its
``a`` is SUMO's measured acceleration).

The platoon is placed at ``t_0`` by :mod:`perl_sumo.sim.sumo.placement` (insertion, departure
time, take-over) and its state read each step by :mod:`perl_sumo.sim.sumo.observe` (cut-ins,
collisions and emergency brakings); the settings are the scenario's
:class:`~perl_sumo.scenario.schema.SumoScenario` plus a
:class:`~perl_sumo.sim.sumo.command.SumoRun` (outputs, seed, GUI, baseline model).

Design points (checked against SUMO 1.28 by ``tests/test_sumo_plant.py`` and
``tests/test_sumo_corridor.py``):

* Speed mode :data:`SPEED_MODE` = 96 for the followers and a scripted leader: every "regard" bit
  off (safe speed, max acceleration, max deceleration, right of way, red lights) and both
  "disregard" bits on (right of way inside junctions, speed limit), so SUMO applies the commanded
  speed as it is: it is not capped by the lane's speed limit, the vType's ``maxSpeed``, ``accel``,
  ``decel`` or ``emergencyDecel``, nor by the traffic ahead (a scripted leader runs into a slower
  vehicle ahead of it: use a free leader in traffic). Lane-change mode 0 for every platoon
  vehicle, the free leader too: no lane changes of SUMO's own, so the platoon keeps one lane
  (the route's best continuation of the departure lane) and the followers can follow.
* Position: ``p`` is the odometer (``vehicle.getDistance``, the distance driven along the route)
  plus a per-vehicle offset fixed at ``t_0`` (inserted: leader 0, follower ``i`` at
  ``-i spacing``), so it is the same coordinate on any route, across edges and junctions.
* Time: plant time ``t_k = k dt`` counts from the platoon's insertion (or take-over), ``t_0 = 0``
  whatever ``depart_s``. SUMO's outputs (FCD, collisions) stamp the state at ``t_k`` with SUMO
  time :attr:`SumoPlant.t0_sumo_s` ``+ t_k`` (and ``simulation.getTime()`` reads one ``dt``
  more).
* Negative speeds: a commanded ``v_{k+1} < 0`` is clipped to 0 (SUMO does not reverse); the
  point-mass plant does not clip, so the two differ only once a vehicle would stop.
* A scripted leader's ``p``, ``v`` are SUMO's, its ``a`` the profile's. For a profile whose speed
  is piecewise linear on the step grid (constant, phases) SUMO's leader position equals the
  profile's; otherwise (sinusoid) it is the trapezoidal integral of the profile's speed, O(dt^2)
  off the closed form. A taken-over scripted leader jumps to the profile's speed at ``t_1``.
* A platoon vehicle that leaves the simulation (removed, arrived at the end of its route,
  teleported) ends the run with :class:`~perl_sumo.errors.PlantError`.
* Starting SUMO (its command line, the FCD selection and the baselines' vType file):
  :mod:`perl_sumo.sim.sumo.launch`.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from perl_sumo.errors import PlantError
from perl_sumo.platoon.model import platoon_model
from perl_sumo.platoon.state import DEFAULT_LENGTH_M, PlatoonState, check_collision
from perl_sumo.scenario.loop_settings import VehicleLimits
from perl_sumo.scenario.profiles import Profile, make_profile
from perl_sumo.scenario.schema import Scenario
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo import baselines
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.launch import Launch
from perl_sumo.sim.sumo.limits import enabled, one_or_each
from perl_sumo.sim.sumo.observe import Observation
from perl_sumo.sim.sumo.placement import (  # noqa: F401 (re-exported)
    LANE_CHANGE_MODE,
    LEADER_ID,
    SPEED_MODE,
    Placement,
)
from perl_sumo.sim.vehicle_limits import limit_acceleration


class SumoPlant(Launch, Placement, Observation):
    """The platoon in SUMO, behind the :class:`~perl_sumo.platoon.state.Plant` interface.

    Inserted, the followers start on their references (``spacing_m`` behind one another, at the
    leader's initial speed and acceleration), like the point-mass plant. ``reset`` starts SUMO
    (closing any simulation this plant had open), runs it to the platoon's departure and returns
    the state at ``t_0``; ``close`` ends it.

    Parameters
    ----------
    sumo
        The scenario's SUMO block: configuration, route and vType or vehicles to take over,
        departure, look-ahead, waiting time.
    profile
        Leader reference, the leader is commanded its speed; ``None``: a free leader.
    n_followers
        Number of followers I.
    spacing_m
        Initial front-to-front distance between consecutive inserted vehicles [m].
    dt_s
        Step [s]; SUMO's step length (a whole number of milliseconds).
    dynamics
        The followers' true actuator lag (one for all, or one per follower).
    run
        The run's outputs and SUMO settings (FCD and collision files, seed, GUI, extra
        arguments, the baseline's follower model).
    base_dir
        Folder that a relative ``sumo.sumocfg`` is relative to (the YAML file's folder).
    limits
        The followers' physical limits (one for all or one each); off by default.
    length_m
        Every platoon vehicle's length, or one each (leader first) [m]; collisions by gap.
    stop_offset_m, comfortable_decel_mps2
        Red and yellow lights as stop rows (:mod:`perl_sumo.sim.sumo.signals`): the MPC's
        ``d_min_m`` and the yellow rule's deceleration.
    own_vtypes
        Each follower a vType of its own (:mod:`perl_sumo.sim.sumo.limits`).

    Attributes
    ----------
    ids
        SUMO ids of the platoon, leader first (known after ``reset`` with ``follower_prefix``
        or ``follower_vtype``).
    t0_sumo_s
        SUMO time of the state at ``t_0`` (the time stamp of that state in SUMO's outputs).
    collisions, cutins, emergency_brakes, emergency_stops, insert_retries
        The run's counters (:class:`~perl_sumo.sim.sumo.observe.Observation`).
    timing
        Accumulated wall time [s] of ``sumo_step``, ``read`` (subscription results, checks,
        counters, cut-ins), ``write`` (speed commands) and ``follow`` (:meth:`follow_speeds`),
        the number of ``steps``, and ``reset`` (starting SUMO and running it to ``t_0``).
    """

    def __init__(
        self,
        sumo: SumoScenario,
        profile: Profile | None,
        n_followers: int,
        spacing_m: float,
        dt_s: float,
        dynamics: Dynamics | Sequence[Dynamics],
        run: SumoRun | None = None,
        base_dir: Path | str = ".",
        limits: VehicleLimits | Sequence[VehicleLimits] | None = None,
        length_m: float | Sequence[float] = DEFAULT_LENGTH_M,
        stop_offset_m: float = 0.0,
        comfortable_decel_mps2: float = 4.5,
        own_vtypes: bool = False,
    ):
        self.sumo = sumo
        self.run = run = run or SumoRun()
        self.sumocfg = Path(base_dir) / sumo.sumocfg
        """The SUMO configuration."""
        self.profile = profile
        self.n = n_followers
        self.spacing_m = spacing_m
        self.model = platoon_model(dt_s, dynamics)
        """The followers' true model (a gain per follower when they differ)."""
        limits = one_or_each(limits, n_followers)
        self.limits = limits if limits is not None and enabled(limits) else None
        """The followers' limits (as in the point-mass plant), ``None`` when off."""
        self.own_vtypes = own_vtypes
        self._own_limits = limits
        self.stop_offset_m = stop_offset_m
        """Where a stop line sits in a follower's ``ahead`` row: line + this (the MPC's
        ``d_min_m``, so that the follower's front stops at the line) [m]."""
        self.comfortable_decel_mps2 = comfortable_decel_mps2
        """The yellow-light rule's deceleration (:mod:`perl_sumo.sim.sumo.signals`) [m/s^2]."""
        self.lengths_m = np.zeros(n_followers + 1) + np.asarray(length_m, dtype=float)
        """Vehicle lengths, leader first [m]: SUMO's and the gap-based collision test's."""
        self.a_demanded = np.zeros(n_followers)
        """The acceleration the last step's command asked for, before the limits [m/s^2]."""
        self.limited = np.zeros(n_followers, dtype=bool)
        """Where a limit bound on the last step."""
        if abs(dt_s * 1000.0 - round(dt_s * 1000.0)) > 1e-9 or dt_s <= 0:
            raise ValueError(f"dt_s must be a positive whole number of milliseconds, got {dt_s}")
        if sumo.followers and len(sumo.followers) != n_followers:
            raise ValueError(
                f"sumo.followers lists {len(sumo.followers)} vehicles for {n_followers} followers"
            )
        self.ids = self._given_ids()
        self.p0 = -spacing_m * np.arange(n_followers + 1)
        """Position offsets (leader first) [m]: ``p = odometer + p0``; set again at ``reset``."""
        depart = sumo.depart_pos_m
        self.leader_depart_pos_m = n_followers * spacing_m + 10.0 if depart is None else depart
        """Leader's insertion position on the departure lane [m]."""
        if not sumo.leader and self.leader_depart_pos_m + self.p0[-1] < 0:
            raise ValueError(
                f"depart_pos_m = {self.leader_depart_pos_m} m leaves no room "
                f"for {n_followers} followers {spacing_m} m apart behind the leader"
            )
        self.backend = SumoBackend(gui=run.gui)
        self._traffic: bool | None = None
        self._vtype_dir: tempfile.TemporaryDirectory | None = None
        self.vtype_file: Path | None = None
        """The additional file defining the followers' baseline vType (written at ``reset``
        into a temporary folder removed at ``close``), or ``None`` without ``follower_model``."""
        self.t0_sumo_s = float("nan")
        self.road_offset_m = 0.0
        """``p + road_offset_m`` is the position along the leader's route from its start [m]:
        the leader's edges before ``t_0`` plus its lane position at ``t_0``, then its odometer
        (which counts junction lanes too); the step log's ``road_pos_m``."""
        self.lanes: list[str] = []
        """SUMO lane of each platoon vehicle (leader first) at the last state."""
        self.present_sumo_s = float("nan")
        """SUMO time at which every platoon vehicle was driving (take-over; insertion: t_0)."""
        self._k = 0
        self._state: PlatoonState | None = None
        self._reset_counters()

    @property
    def plant_info(self) -> dict:
        """What the record should say about the placement and SUMO's own counts:
        ``t0_sumo_s`` (SUMO time at which control started), ``start_wait_s`` (its wait after
        ``depart_s``), ``formation_wait_s`` (take-over: from every member driving to the
        platoon formed; 0 when inserted), ``insert_retries``, ``sumo_collisions`` and
        ``red_light_violations``; NaN before ``reset``."""
        t0 = self.t0_sumo_s
        return {
            "t0_sumo_s": t0,
            "start_wait_s": round(t0 - self.sumo.depart_s, 9),
            "formation_wait_s": round(t0 - self.present_sumo_s, 9),
            "insert_retries": self.insert_retries,
            "sumo_collisions": self.collisions,
            "red_light_violations": self.red_light_violations,
        }

    @property
    def vtype_limits(self) -> VehicleLimits | tuple[VehicleLimits, ...] | None:
        """The limits SUMO's followers' vTypes get (own vTypes: even when not enabled)."""
        return self._own_limits if self.own_vtypes else self.limits

    @property
    def native_followers(self) -> bool:
        """Whether SUMO drives the followers with their car-following model (not commanded)."""
        run = self.run
        if run.follower_model is None:
            return False
        if run.follower_native is None:
            return run.follower_model not in baselines.INTERCEPTED
        return run.follower_native

    @property
    def free_leader(self) -> bool:
        """Whether the leader drives freely under SUMO's models (no profile)."""
        return self.profile is None

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        base_dir: Path | str = ".",
        run: SumoRun | None = None,
        *,
        sumocfg: Path | str | None = None,
    ) -> SumoPlant:
        """The SUMO plant for ``scenario``, with its ``sumo`` block (``sumocfg`` relative to
        ``base_dir``, the YAML file's folder) and the run's outputs and settings ``run``.

        ``sumocfg`` replaces the block's configuration (and with no block, gives one with the
        defaults of :class:`~perl_sumo.scenario.schema.SumoScenario`). The leader is free for
        profile ``sumo``, else scripted with the profile the runner builds.
        """
        sumo = scenario.sumo
        if sumocfg is not None:
            sumo = dataclasses.replace(sumo or SumoScenario(sumocfg="-"), sumocfg=str(sumocfg))
        elif sumo is None:
            raise ValueError(f"scenario '{scenario.name}' has no sumo block; give sumocfg")
        profile = None
        if scenario.leader.profile != "sumo":
            profile = make_profile(
                scenario.leader,
                scenario.duration_s + scenario.dt_s * scenario.mpc.horizon,
                f"scenarios.{scenario.name}.leader",
            )
        return cls(
            sumo,
            profile,
            scenario.followers,
            scenario.spacing_m,
            scenario.dt_s,
            scenario.follower_dynamics() if scenario.vehicles else scenario.vehicle,
            run,
            base_dir if sumocfg is None else ".",
            scenario.follower_limits() if scenario.vehicles else scenario.vehicle_limits,
            scenario.lengths_m(),
            scenario.mpc.limits.d_min_m,
            scenario.vehicle_limits.decel_mps2,
            own_vtypes=bool(scenario.vehicles),
        )

    # ------------------------------------------------------------------ lifecycle

    def reset(self) -> PlatoonState:
        """Start SUMO, run it to the platoon's departure, place the platoon, return its state."""
        self.close()
        if not self.sumocfg.is_file():
            raise PlantError(f"SUMO configuration not found: {self.sumocfg}")
        self._reset_counters()
        self.ids = self._given_ids()
        self.t0_sumo_s = self.present_sumo_s = float("nan")
        start = time.perf_counter()
        self._write_follower_vtype()
        self.backend.start(self.sumo_args())
        try:
            self._run_until(self.sumo.depart_s)
            state = self._take_over() if self.sumo.leader else self._insert()
        except BaseException:
            self.close()
            raise
        self.timing["reset"] = time.perf_counter() - start
        return state

    def close(self) -> None:
        """Close SUMO (safe to call more than once)."""
        self._state = None
        self.backend.close()
        if self._vtype_dir is not None:
            self._vtype_dir.cleanup()
            self._vtype_dir = None
            self.vtype_file = None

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
        """The scripted leader's profile [p, v, a] at ``t``."""
        p, v, a = self.profile.state(np.array([t]))
        return np.array([p[0], v[0], a[0]])

    def step(self, u_actuated: np.ndarray) -> PlatoonState:
        """Apply the followers' actuated speed commands [m/s] for one step; return the new state.

        With :attr:`native_followers` the commands are ignored: SUMO moves the followers with
        their car-following model, and their ``a`` is SUMO's measured acceleration.

        Raises
        ------
        PlantError
            A platoon vehicle left the simulation, or SUMO refused a command.
        """
        s = self._state
        if s is None:
            raise RuntimeError("SumoPlant.step called before reset")
        api, clock = self.backend.api, time.perf_counter
        native = self.native_followers
        t_next = (self._k + 1) * self.model.dt_s
        scripted = None if self.free_leader else self._leader(t_next)
        commands: list[tuple[str, float]] = []
        if not native:
            _, v_next, a_next = self.model.step(s.p, s.v, s.a, np.asarray(u_actuated, dtype=float))
            if self.limits is not None:
                self.a_demanded = a_next
                a_next, self.limited = limit_acceleration(a_next, s.a, self.limits, self.model.dt_s)
            v_next = np.maximum(v_next, 0.0)  # SUMO does not reverse
            commands = list(zip(self.ids[1:], v_next.tolist(), strict=True))
        if scripted is not None:
            commands = [(self.ids[0], max(float(scripted[1]), 0.0)), *commands]
        t0 = clock()
        try:
            for vid, speed in commands:
                api.vehicle.setSpeed(vid, speed)
            t1 = clock()
            self.backend.step()
        except self.backend.errors as exc:
            raise self._lost(exc, s.time_s) from None
        t2 = clock()
        p, v, a = self._read(t_next)
        self._count(t_next, np.concatenate(([s.leader[1]], s.v)), v)
        ahead = self._ahead_and_lights(t_next, p, v)
        t3 = clock()
        tm = self.timing
        tm["write"] += t1 - t0
        tm["sumo_step"] += t2 - t1
        tm["read"] += t3 - t2
        tm["steps"] += 1
        self._k += 1
        a_leader = a[0] if scripted is None else scripted[2]
        if native:
            a_next = a[1:]
        self._state = PlatoonState(
            t_next, np.array([p[0], v[0], a_leader]), p[1:], v[1:], a_next, ahead
        )
        check_collision(self._state, self.lengths_m)
        return self._state
