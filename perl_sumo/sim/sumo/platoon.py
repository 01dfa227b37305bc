"""One platoon in a running SUMO simulation: placed at ``t_0``, commanded and read every step.

SUMO moves the vehicles; the actuator lag is the point-mass plant's
(:class:`~perl_sumo.sim.followers.FollowerActuators`: a lag per follower in a heterogeneous
platoon, each follower with a vType of its own: :mod:`perl_sumo.sim.sumo.limits`). The platoon
keeps each follower's acceleration ``a_k`` (the one applied over the coming step).
:meth:`SumoPlatoon.commands` gives the speed ``v_{k+1} = v_k + a_k dt`` to command with
``vehicle.setSpeed``, and with SUMO's ballistic update the vehicle then moves
``p_{k+1} = p_k + (v_k + v_{k+1}) dt / 2 = p_k + v_k dt + a_k dt^2 / 2``, exactly eq. (1);
the new ``a_{k+1} = g (u_k - v_k)`` is computed from the speed SUMO reports.

The leader is either *scripted* (a profile: commanded its profile's speed at ``t_{k+1}``, its
``a`` is the profile's) or *free* (no profile, the scenario's leader profile ``sumo``: not
commanded; it keeps SUMO's speed mode and car-following model and drives in traffic, and its
``a`` is SUMO's measured acceleration). With native followers (a ``sumo:<model>:native``
baseline) SUMO drives the followers too, and their ``a`` is SUMO's.

Its parts, each given what it needs: :class:`~perl_sumo.sim.sumo.placement.Placement` places it
(insertion, departure time, take-over), :class:`~perl_sumo.sim.sumo.observe.Observation` reads
its state (subscriptions, cut-ins, traffic lights),
:class:`~perl_sumo.sim.sumo.counters.SafetyCounters` counts collisions, cut-ins and emergency
brakings and :class:`~perl_sumo.sim.sumo.follow.CarFollowing` gives the baselines' speeds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perl_sumo.platoon.plant import PlantReport
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.profiles import Profile
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.followers import FollowerActuators
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.counters import SafetyCounters
from perl_sumo.sim.sumo.follow import CarFollowing
from perl_sumo.sim.sumo.limits import apply_vehicle_attributes
from perl_sumo.sim.sumo.observe import Observation
from perl_sumo.sim.sumo.placement import (
    Placed,
    Placement,
    given_ids,
    leader_depart_pos_m,
    road_position_m,
)


class SumoPlatoon:
    """A leader and I followers in SUMO (module doc).

    Parameters
    ----------
    backend
        The simulation the platoon drives in.
    sumo
        The scenario's SUMO block (placement, look-aheads).
    sumocfg
        The SUMO configuration (named in error messages).
    profile
        The scripted leader's profile; ``None`` for a free leader.
    spacing_m
        Inserted: the front-to-front distance between consecutive vehicles; taken over: the
        spacing the platoon must have formed [m].
    actuators
        The followers' true lag and limits.
    lengths_m
        Every platoon vehicle's length, leader first, shape ``(I + 1,)`` [m].
    own_vtypes
        Each follower a vType of its own with its limits, enabled or not
        (:func:`~perl_sumo.sim.sumo.limits.apply_vehicle_attributes`).
    native_followers
        SUMO drives the followers (their commands are ignored).
    baseline_vtype
        The vType the followers are switched to once placed (a baseline's), else ``None``.
    stop_offset_m, comfortable_decel_mps2
        Red and yellow lights as stop rows (:mod:`perl_sumo.sim.sumo.signals`): the MPC's
        ``d_min_m`` [m] and the yellow rule's deceleration [m/s^2].
    """

    def __init__(
        self,
        backend: SumoBackend,
        sumo: SumoScenario,
        sumocfg: Path,
        profile: Profile | None,
        spacing_m: float,
        actuators: FollowerActuators,
        lengths_m: np.ndarray,
        own_vtypes: bool,
        native_followers: bool,
        baseline_vtype: str | None,
        stop_offset_m: float,
        comfortable_decel_mps2: float,
    ):
        self.n = n = len(lengths_m) - 1
        offsets = -spacing_m * np.arange(n + 1)
        depart_pos_m = leader_depart_pos_m(sumo, n, spacing_m)
        self.backend = backend
        self.profile = profile
        self.actuators = actuators
        self.lengths_m = lengths_m
        self.vtype_limits = actuators.given if own_vtypes else actuators.limits
        """The limits SUMO's followers' vTypes get (own vTypes: even when not enabled)."""
        self.own_vtypes = own_vtypes
        self.native_followers = native_followers
        self.dt_s = dt_s = actuators.model.dt_s
        leader_speed = None if profile is None else float(profile.state(np.zeros(1))[1][0])
        self.placement = Placement(
            backend,
            sumo,
            sumocfg,
            offsets,
            spacing_m,
            dt_s,
            depart_pos_m,
            leader_speed,
            native_followers,
            baseline_vtype,
        )
        self.observation = Observation(
            backend,
            sumo.lookahead_m,
            sumo.signal_lookahead_m,
            stop_offset_m,
            comfortable_decel_mps2,
            float(np.max(actuators.model.tau_s)),  # the slowest follower's lag [s]
        )
        self.counters = SafetyCounters(backend, self.dt_s)
        self.car_following = CarFollowing(backend, self.dt_s)
        self.p0 = offsets.copy()
        """Position offsets (leader first) [m]: ``p = odometer + p0``, fixed at ``t_0``."""
        self.t0_sumo_s = float("nan")
        """SUMO time of the state at ``t_0`` (the time stamp of that state in SUMO's outputs)."""
        self.road_offset_m = 0.0
        """``p + road_offset_m`` is the position along the leader's route from its start [m]:
        the leader's edges before ``t_0`` plus its lane position at ``t_0``, then its odometer
        (which counts junction lanes too); the step log's ``road_pos_m``."""
        self.present_sumo_s = float("nan")
        """SUMO time at which every platoon vehicle was driving (take-over; insertion: t_0)."""
        self.state: PlatoonState | None = None
        """The platoon's state at ``t_k`` (``None`` before it is placed and after ``close``)."""
        self.k = 0
        """The step of :attr:`state`: ``t_k = k dt``."""
        self._scripted: np.ndarray | None = None
        self._a_next = np.zeros(self.n)

    @property
    def ids(self) -> list[str]:
        """SUMO ids of the platoon, leader first (known once placed with ``follower_prefix``
        or ``follower_vtype``)."""
        return self.placement.ids

    @property
    def free_leader(self) -> bool:
        """Whether the leader drives freely under SUMO's models (no profile)."""
        return self.profile is None

    def leader_at(self, t: float) -> np.ndarray:
        """The scripted leader's profile [p, v, a] at ``t`` [s]."""
        assert self.profile is not None, "a free leader has no profile"
        p, v, a = self.profile.state(np.array([t]))
        return np.array([p[0], v[0], a[0]])

    def forget(self) -> None:
        """Forget the last run: no state, counts 0, the ids as given."""
        self.state = None
        self.counters.reset()
        self.car_following.reset()
        self.placement.ids = given_ids(self.placement.sumo, self.n)
        self.t0_sumo_s = self.present_sumo_s = float("nan")

    def place(self) -> PlatoonState:
        """Place the platoon (the simulation started), attach the parts, fix ``t_0``, the
        offsets and the road offset; the state at ``t_0``."""
        placed: Placed = self.placement.place()
        ids, api = placed.ids, self.backend.api
        apply_vehicle_attributes(api, ids, self.vtype_limits, self.lengths_m, self.own_vtypes)
        self.observation.attach(ids)
        self.counters.start(ids)
        odometer, v, a = self.observation.read(0.0)
        if placed.gaps_m is not None:  # taken over: each behind the leader by its distance
            self.p0 = -placed.gaps_m - odometer
        p = odometer + self.p0
        a_leader = a[0] if self.profile is None else self.leader_at(0.0)[2]
        # inserted, the followers' a_0 is the leader's, as in the point-mass plant (on their
        # references); taken over or native, SUMO's
        measured = placed.gaps_m is not None or self.native_followers
        a0 = a[1:] if measured else np.full(self.n, a_leader)
        self.k = 0
        self.t0_sumo_s = round(api.simulation.getTime() - self.dt_s, 9)
        self.present_sumo_s = self.t0_sumo_s if placed.gaps_m is None else placed.present_sumo_s
        self.road_offset_m = road_position_m(api, ids[0]) - float(p[0])
        leader = np.array([p[0], v[0], a_leader])
        self.state = PlatoonState(
            0.0, leader, p[1:], v[1:], np.asarray(a0, dtype=float), self._ahead(0.0, p, v)
        )
        return self.state

    def commands(self, state: PlatoonState, u_actuated: np.ndarray) -> list[tuple[str, float]]:
        """The speeds [m/s] to command by SUMO id for the step from ``state`` under the
        followers' actuated commands ``u_actuated`` [m/s] (none for native followers)."""
        t_next = (self.k + 1) * self.dt_s
        self._scripted = None if self.free_leader else self.leader_at(t_next)
        commands: list[tuple[str, float]] = []
        if not self.native_followers:
            _, v_next, self._a_next = self.actuators.step(state.p, state.v, state.a, u_actuated)
            v_next = np.maximum(v_next, 0.0)  # SUMO does not reverse
            commands = list(zip(self.ids[1:], v_next.tolist(), strict=True))
        if self._scripted is not None:
            commands = [(self.ids[0], max(float(self._scripted[1]), 0.0)), *commands]
        return commands

    def observe(self, before: PlatoonState) -> PlatoonState:
        """The state after SUMO's step from ``before`` (commanded by :meth:`commands`): read,
        counted, its ahead rows found.

        Raises
        ------
        PlantError
            A platoon vehicle left the simulation or the road.
        """
        t_next = (self.k + 1) * self.dt_s
        odometer, v, a = self.observation.read(t_next)
        p = odometer + self.p0
        self.counters.count(t_next, np.concatenate(([before.leader[1]], before.v)), v)
        ahead = self._ahead(t_next, p, v)
        self.k += 1
        a_leader = a[0] if self._scripted is None else self._scripted[2]
        a_next = a[1:] if self.native_followers else self._a_next
        leader = np.array([p[0], v[0], a_leader])
        self.state = PlatoonState(t_next, leader, p[1:], v[1:], a_next, ahead)
        return self.state

    def _ahead(self, t: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The followers' ahead rows at plant time ``t``, the new cut-ins counted."""
        ahead, intruders = self.observation.ahead(p, v, self.t0_sumo_s + t)
        self.counters.intrusions(t, intruders)
        return ahead

    @property
    def info(self) -> dict[str, float]:
        """What the record should say about the placement and SUMO's own counts:
        ``t0_sumo_s`` (SUMO time at which control started), ``start_wait_s`` (its wait after
        ``depart_s``), ``formation_wait_s`` (take-over: from every member driving to the
        platoon formed; 0 when inserted), ``insert_retries``, ``sumo_collisions``,
        ``red_light_violations`` and ``end_sumo_s`` (SUMO time of the platoon's last state:
        where the run ended); NaN before it is placed."""
        t0 = self.t0_sumo_s
        return {
            "t0_sumo_s": t0,
            "start_wait_s": round(t0 - self.placement.sumo.depart_s, 9),
            "formation_wait_s": round(t0 - self.present_sumo_s, 9),
            "insert_retries": self.placement.insert_retries,
            "sumo_collisions": self.counters.collisions,
            "red_light_violations": self.observation.red_light_violations,
            "end_sumo_s": round(t0 + self.k * self.dt_s, 9),
        }

    def report(self) -> PlantReport:
        """The safety counts (:meth:`SafetyCounters.counts`), :attr:`info` and the
        ``red_light_violations`` metric."""
        violations = self.observation.red_light_violations
        return PlantReport(self.counters.counts(), self.info, {"red_light_violations": violations})

    def follow_speeds(self, state: PlatoonState) -> np.ndarray:
        """The speed [m/s] each follower's car-following model chooses from its speed in
        ``state`` (:mod:`perl_sumo.sim.sumo.follow`), shape ``(I,)``."""
        return self.car_following.speeds(self.ids[1:], state.v, self.observation.leaders())
