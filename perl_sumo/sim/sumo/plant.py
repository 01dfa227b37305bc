"""SUMO plant: the platoon driven in SUMO, with the point-mass plant's actuator lag (eq. 1).

SUMO moves the vehicles; the actuator lag is the point-mass plant's. The plant owns the
simulation (:class:`~perl_sumo.sim.sumo.bridge.SumoBackend`), how it is started
(:class:`~perl_sumo.sim.sumo.launch.Launch`: command line, FCD selection, the baselines' vType
file, what the configuration's files define) and the platoon in it
(:class:`~perl_sumo.sim.sumo.platoon.SumoPlatoon`: placement, observation, counters, the
baselines' speeds), each part given what it needs. The settings are the scenario's
:class:`~perl_sumo.scenario.schema.SumoScenario` plus a
:class:`~perl_sumo.sim.sumo.command.SumoRun` (outputs, seed, GUI, baseline model). What it can
do is declared in :attr:`SumoPlant.capabilities`
(:class:`~perl_sumo.platoon.plant.PlantCapabilities`).

Design points (checked against SUMO 1.28 by ``tests/test_sumo_plant.py`` and
``tests/test_sumo_corridor.py``):

* Speed and lane-change modes: :mod:`perl_sumo.sim.sumo.modes`.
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
* The leader arriving at the end of its route ends the run normally
  (:class:`~perl_sumo.errors.RouteEnd`: status ``ok``, ``placement.end_sumo_s`` the SUMO time
  of its last state); any other platoon vehicle that leaves the simulation (removed, arrived,
  teleported) ends it with :class:`~perl_sumo.errors.PlantError`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path

import numpy as np

from perl_sumo.errors import ConfigError, PlantError
from perl_sumo.platoon.plant import PlantCapabilities, PlantReport
from perl_sumo.platoon.state import DEFAULT_LENGTH_M, PlatoonState, check_collision
from perl_sumo.scenario.loop_settings import VehicleLimits
from perl_sumo.scenario.profiles import Profile, make_profile
from perl_sumo.scenario.schema import Scenario
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.followers import FollowerActuators
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.counters import SafetyCounters
from perl_sumo.sim.sumo.launch import Launch
from perl_sumo.sim.sumo.modes import LANE_CHANGE_MODE, SPEED_MODE
from perl_sumo.sim.sumo.observe import lost_vehicle
from perl_sumo.sim.sumo.placement import LEADER_ID, given_ids
from perl_sumo.sim.sumo.platoon import SumoPlatoon

__all__ = ["LANE_CHANGE_MODE", "LEADER_ID", "SPEED_MODE", "SumoPlant"]

TIMING_KEYS = ("sumo_step", "read", "write", "steps", "reset", "follow")
"""The parts of :attr:`SumoPlant.timing`, in the record's order."""
STEP_MS_TOLERANCE = 1e-9
"""How far ``dt_s`` in milliseconds may be from a whole number (SUMO's step is whole
milliseconds) [ms]."""


class SumoPlant:
    """The platoon in SUMO, behind the :class:`~perl_sumo.platoon.plant.Plant` interface.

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
    backend, launch, platoon
        The simulation, how it is started, and the platoon in it (module doc).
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
        if abs(dt_s * 1000.0 - round(dt_s * 1000.0)) > STEP_MS_TOLERANCE or dt_s <= 0:
            raise ValueError(f"dt_s must be a positive whole number of milliseconds, got {dt_s}")
        if sumo.followers and len(sumo.followers) != n_followers:
            raise ValueError(
                f"sumo.followers lists {len(sumo.followers)} vehicles for {n_followers} followers"
            )
        if run is None and sumo.extra_args:  # not dropped silently
            raise ConfigError(
                "sumo.extra_args: perl-sumo's runs apply them (ps.run, the CLI); a SumoPlant "
                "made directly takes SUMO options as SumoRun(extra_args=...)"
            )
        self.sumo = sumo
        self.run = run = run or SumoRun()
        actuators = FollowerActuators(dt_s, dynamics, limits, n_followers)
        self.model = actuators.model
        """The followers' true model (a gain per follower when they differ)."""
        self.limits = actuators.limits
        """The followers' limits (as in the point-mass plant), ``None`` when off."""
        self.backend = SumoBackend(gui=run.gui)
        sumocfg = Path(base_dir) / sumo.sumocfg
        self.launch = Launch(sumocfg, sumo, run, dt_s, given_ids(sumo, n_followers))
        self.platoon = SumoPlatoon(
            self.backend,
            sumo,
            sumocfg,
            profile,
            spacing_m,
            actuators,
            np.zeros(n_followers + 1) + np.asarray(length_m, dtype=float),
            own_vtypes,
            self.native_followers,
            self.launch.baseline_vtype_id,
            stop_offset_m,
            comfortable_decel_mps2,
        )
        self.timing: dict[str, float] = dict.fromkeys(TIMING_KEYS, 0.0) | {"steps": 0}

    # ------------------------------------------------------------------ what it declares

    @cached_property
    def capabilities(self) -> PlantCapabilities:
        """Traffic (:attr:`Launch.has_traffic`), the limits when enabled, SUMO's car-following
        models, and whether SUMO drives the followers itself."""
        return PlantCapabilities(
            traffic=self.launch.has_traffic,
            vehicle_limits=self.limits is not None,
            car_following=True,
            native_followers=self.native_followers,
        )

    @property
    def n(self) -> int:
        """Number of followers I."""
        return self.platoon.n

    @property
    def ids(self) -> list[str]:
        """SUMO ids of the platoon, leader first (:attr:`SumoPlatoon.ids`)."""
        return self.platoon.ids

    @property
    def t0_sumo_s(self) -> float:
        """SUMO time of the state at ``t_0`` (:attr:`SumoPlatoon.t0_sumo_s`)."""
        return self.platoon.t0_sumo_s

    @property
    def road_offset_m(self) -> float:
        """``p + road_offset_m`` is the position along the leader's route (the step log's
        ``road_pos_m``, :attr:`SumoPlatoon.road_offset_m`) [m]."""
        return self.platoon.road_offset_m

    @property
    def counters(self) -> SafetyCounters:
        """The platoon's safety counts (:class:`~perl_sumo.sim.sumo.counters.SafetyCounters`)."""
        return self.platoon.counters

    @property
    def lanes(self) -> list[str]:
        """SUMO lane of each platoon vehicle (leader first) at the last state."""
        return self.platoon.observation.lanes

    @property
    def a_demanded(self) -> np.ndarray:
        """The acceleration the last step's command asked for, before the limits [m/s^2]."""
        return self.platoon.actuators.a_demanded

    @property
    def limited(self) -> np.ndarray:
        """Where a limit bound on the last step."""
        return self.platoon.actuators.limited

    @property
    def native_followers(self) -> bool:
        """Whether SUMO drives the followers with their car-following model (not commanded:
        :attr:`SumoRun.native_followers`)."""
        return self.run.native_followers

    @property
    def plant_info(self) -> dict[str, float]:
        """What the record says about the placement (:attr:`SumoPlatoon.info`)."""
        return self.platoon.info

    def report(self) -> PlantReport:
        """The platoon's safety counts, :attr:`plant_info` and its ``red_light_violations``."""
        return self.platoon.report()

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
        if sumo is not None and sumo.cavs is not None:
            raise ConfigError(
                f"scenarios.{scenario.name}.sumo.cavs: CAV traffic runs through "
                f"perl_sumo.experiments.cav_traffic.run_cav_traffic, not the one-platoon plant"
            )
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
        if not self.launch.sumocfg.is_file():
            raise PlantError(f"SUMO configuration not found: {self.launch.sumocfg}")
        self.platoon.forget()
        self.timing = dict.fromkeys(TIMING_KEYS, 0.0) | {"steps": 0}
        start = time.perf_counter()
        self.launch.start(self.backend)
        try:
            state = self.platoon.place()
        except BaseException:
            self.close()
            raise
        self.timing["reset"] = time.perf_counter() - start
        return state

    def close(self) -> None:
        """Close SUMO (safe to call more than once)."""
        self.platoon.state = None
        self.backend.close()
        self.launch.cleanup()

    def __enter__(self) -> SumoPlant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.backend.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ stepping

    def step(self, u_actuated: np.ndarray) -> PlatoonState:
        """Apply the followers' actuated speed commands [m/s] for one step; return the new state.

        With :attr:`native_followers` the commands are ignored: SUMO moves the followers with
        their car-following model, and their ``a`` is SUMO's measured acceleration.

        Raises
        ------
        PlantError
            A platoon vehicle left the simulation, or SUMO refused a command.
        Collision
            A follower's front reached its predecessor's rear (the gap test).
        """
        s = self.platoon.state
        if s is None:
            raise RuntimeError("SumoPlant.step called before reset")
        api, clock = self.backend.api, time.perf_counter
        commands = self.platoon.commands(s, u_actuated)
        t0 = clock()
        try:
            for vid, speed in commands:
                api.vehicle.setSpeed(vid, speed)
            t1 = clock()
            self.backend.step()
        except self.backend.errors as exc:
            raise lost_vehicle(self.backend, self.ids, exc, s.time_s) from None
        t2 = clock()
        state = self.platoon.observe(s)
        t3 = clock()
        tm = self.timing
        tm["write"] += t1 - t0
        tm["sumo_step"] += t2 - t1
        tm["read"] += t3 - t2
        tm["steps"] += 1
        check_collision(state, self.platoon.lengths_m)
        return state

    def follow_speeds(self, state: PlatoonState | None = None) -> np.ndarray | None:
        """The speed [m/s] each follower's SUMO car-following model chooses now, shape (I,)
        (:mod:`perl_sumo.sim.sumo.follow`), from the followers' speeds in ``state`` (the
        current state by default; the gaps are always the current step's); ``None`` with
        :attr:`native_followers` (SUMO applies it itself). Call it at most once per step."""
        current = self.platoon.state
        if current is None:
            raise RuntimeError("SumoPlant.follow_speeds called before reset")
        if self.native_followers:
            return None
        start = time.perf_counter()
        s = current if state is None else state
        try:
            out = self.platoon.follow_speeds(s)
        except self.backend.errors as exc:
            raise lost_vehicle(self.backend, self.ids, exc, s.time_s) from None
        self.timing["follow"] += time.perf_counter() - start
        return out
