"""Placing the platoon in SUMO at ``t_0``: inserting it on a route, or taking over vehicles.

A mixin of :class:`~perl_sumo.sim.sumo.plant.SumoPlant` (it uses the plant's backend, scenario
and state; :mod:`perl_sumo.sim.sumo.observe` reads the state once the platoon is placed).

* Insertion (the default): the vehicles are added on lane ``depart_lane`` of the route's first
  edge, the leader at ``depart_pos_m`` and the followers ``spacing`` behind one another,
  all at the leader's initial speed: the profile's, or for a free leader its desired speed
  ``min(vType maxSpeed, lane speed limit x vType speedFactor)`` (what SUMO's
  ``departSpeed="desired"`` gives). The vType's ``tau`` is set to ``dt`` for the insertion step
  only (then restored), because SUMO's insertion check refuses a follower whose gap is below the
  car-following model's safe gap (a 15 m gap at 15 m/s with tau 1 s is refused); ``tau`` plays
  no role once the speed is commanded.
* Departure time: SUMO first runs its own traffic until ``depart_s``; the platoon is then
  inserted at the first step at which its stretch of the lane is clear: no vehicle on it, the
  nearest one ahead a secure gap away (SUMO's ``getSecureGap`` formula with ``tau = dt``, or the
  vType's ``tau`` for a free leader, so that it does not start by braking hard), the nearest
  one behind its own secure gap away, and no vehicle beside the stretch on a neighbouring lane
  blinking to change into it (SUMO would refuse the insertion in that step, and a refused
  attempt's accepted vehicles would stand in the FCD for one step). If SUMO still refuses (a
  vehicle changed lanes into the stretch without signalling first) the platoon is removed and
  the insertion retried later (:attr:`SumoPlant.insert_retries`; those vehicles then have one
  step in the FCD); with no other vehicle on the edge a refusal is final.
  Waiting ends with :class:`~perl_sumo.errors.PlantError` after ``wait_timeout_s``.
* Take-over (``leader`` set): instead of inserting, the plant waits (from ``depart_s``) until
  the leader and the followers (``followers``, or the first I vehicles, in departure order,
  whose id starts with ``follower_prefix`` or whose ``vehicle.getTypeID`` is ``follower_vtype``)
  are all driving; each platoon vehicle gets lane-change mode
  :data:`~perl_sumo.sim.sumo.formation.FORMATION_LANE_CHANGE_MODE` (strategic changes only) as
  it departs. Then it waits, at most ``formation_timeout_s``, until the platoon is formed
  (:func:`~perl_sumo.sim.sumo.formation.formation_problem`: one lane, in order, each spacing
  within ``gap_tolerance_m`` of ``spacing_m``, no other vehicle inside), else the run ends with
  ``PlantError("platoon did not form (<what>; ...)")``. It takes them over: followers get speed
  mode 96 (SUMO keeps driving them, with its safety checks, until then), everyone lane-change
  mode 0, and the initial positions are leader 0 and each follower minus its front-to-front
  distance along its route to the leader (``vehicle.getDrivingDistance``). The followers'
  initial ``a`` is SUMO's measured acceleration. :attr:`SumoPlant.plant_info` reports when
  control started and how long formation took.
* The platoon's own ids: in insertion mode the vehicles are ``leader`` and ``f1`` .. ``fI``
  (:func:`inserted_ids`). A ``<vehicle>`` or ``<trip>`` of the configuration's route or
  additional files with one of these ids would be loaded by SUMO as well and drive as
  background traffic beside (or instead of) the inserted one; such files are refused before
  SUMO starts (:func:`check_ids_unused`, one-line :class:`~perl_sumo.errors.ConfigError`): take
  that vehicle over (``leader``, ``followers``) or rename it. Flow vehicles are ``<flow>.<k>``
  and cannot clash.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perl_sumo.errors import ConfigError, PlantError
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.sim.sumo.demand import Demand, read_demand
from perl_sumo.sim.sumo.files import one_line, read_sumocfg
from perl_sumo.sim.sumo.formation import FORMATION_LANE_CHANGE_MODE, formation_problem

SPEED_MODE = 96
"""TraCI speed mode of the commanded vehicles: bits 0-4 off, bit 5 and bit 6 on (see
:mod:`perl_sumo.sim.sumo.plant`)."""
LANE_CHANGE_MODE = 0
"""TraCI lane-change mode of the platoon vehicles: no lane changes."""
LEADER_ID = "leader"
"""SUMO id of an inserted leader; inserted followers are ``f1`` .. ``fI``."""
BLINKER_RIGHT, BLINKER_LEFT = 1, 2
"""SUMO's signal bits of a vehicle that wants to change lanes to its right or left."""
EPS_S = 1e-9
"""Tolerance of SUMO time comparisons [s]."""


def inserted_ids(n_followers: int) -> list[str]:
    """SUMO ids of an inserted platoon, leader first: ``leader``, ``f1`` .. ``fI``."""
    return [LEADER_ID] + [f"f{i}" for i in range(1, n_followers + 1)]


def check_ids_unused(sumocfg: Path | str, n_followers: int, where: str) -> None:
    """Insertion mode: raise a one-line :class:`~perl_sumo.errors.ConfigError` (prefixed by
    ``where``) if the route or additional files of ``sumocfg`` define a vehicle with an id of
    the inserted platoon (:func:`inserted_ids`)."""
    key = f"{where}.sumocfg"
    config = read_sumocfg(sumocfg, key)
    demand = Demand()
    for path in config.inputs:
        read_demand(path, demand, key)
    for vid in inserted_ids(n_followers):
        if vid in demand.vehicles:
            veh = demand.vehicles[vid]
            raise ConfigError(
                f"{where}: {veh.file.name} defines {veh.kind} '{vid}', an id of the inserted "
                f"platoon (leader, f1..f{n_followers}); it would drive as background traffic: "
                f"take it over (sumo.leader, sumo.followers) or rename it"
            )


class Placement:
    """Insertion and take-over of :class:`~perl_sumo.sim.sumo.plant.SumoPlant` (module doc),
    ending in :meth:`_start`: ``t_0``, the road offset and the state at ``t_0``."""

    def _given_ids(self) -> list[str]:
        if not self.sumo.leader:
            return inserted_ids(self.n)
        return [self.sumo.leader, *self.sumo.followers]  # prefix or vType followers: at reset

    def _advance(self) -> None:
        """One SUMO step before ``t_0``, remembering the departures (in order) and, with
        ``follower_vtype``, their vTypes."""
        api = self.backend.api
        self.backend.step()
        departed = api.simulation.getDepartedIDList()
        self._departed += departed
        if self.sumo.follower_vtype:
            for vid in departed:
                try:
                    self._types[vid] = api.vehicle.getTypeID(vid)
                except self.backend.errors:
                    pass  # arrived in the step it departed: never a follower
        if self.sumo.leader:  # a platoon member keeps its lane from its departure on
            for vid in departed:
                if self._member(vid):
                    try:
                        api.vehicle.setLaneChangeMode(vid, FORMATION_LANE_CHANGE_MODE)
                    except self.backend.errors:
                        pass  # arrived in the step it departed

    def _member(self, vid: str) -> bool:
        """Whether departed vehicle ``vid`` may be taken over as a platoon vehicle."""
        sumo = self.sumo
        if vid == sumo.leader or vid in sumo.followers:
            return True
        if sumo.follower_vtype:
            return self._types.get(vid) == sumo.follower_vtype
        return bool(sumo.follower_prefix) and vid.startswith(sumo.follower_prefix)

    def _run_until(self, t_s: float) -> None:
        while self.backend.api.simulation.getTime() < t_s - EPS_S:
            self._advance()

    def _waiting(self, what: str) -> None:
        """Step once while waiting for ``what``; raise once waiting is hopeless."""
        sim = self.backend.api.simulation
        now = sim.getTime()
        if now > self.sumo.depart_s + self.sumo.wait_timeout_s + EPS_S:
            raise PlantError(
                f"gave up waiting for {what} at SUMO time {now:.1f} s "
                f"(wait_timeout_s = {self.sumo.wait_timeout_s:g} s after depart_s)"
            )
        if sim.getMinExpectedNumber() == 0 or 0 <= sim.getEndTime() <= now + EPS_S:
            raise PlantError(f"the SUMO simulation ended at {now:.1f} s while waiting for {what}")
        self._advance()

    def _insert(self) -> PlatoonState:
        api = self.backend.api
        try:
            first_edge = api.route.getEdges(self.sumo.route)[0]
            lane = f"{first_edge}_{self.sumo.depart_lane}"
            lane_speed = api.lane.getMaxSpeed(lane)
            vt = self.sumo.vtype
            cav = {
                "length": api.vehicletype.getLength(vt),
                "minGap": api.vehicletype.getMinGap(vt),
                "decel": api.vehicletype.getDecel(vt),
                "tau": api.vehicletype.getTau(vt),
            }
            desired = min(
                api.vehicletype.getMaxSpeed(vt), lane_speed * api.vehicletype.getSpeedFactor(vt)
            )
        except self.backend.errors as exc:
            raise PlantError(
                f"cannot add the platoon in SUMO ({self.sumocfg}): {one_line(exc)}"
            ) from None
        if self.leader_depart_pos_m > api.lane.getLength(lane):
            raise PlantError(
                f"depart_pos_m = {self.leader_depart_pos_m:g} m is beyond "
                f"the end of lane '{lane}' ({api.lane.getLength(lane):.1f} m)"
            )
        leader0 = np.array([0.0, desired, 0.0]) if self.free_leader else self._leader(0.0)
        v0 = max(float(leader0[1]), 0.0)  # everyone starts at the leader's initial speed
        front = self.leader_depart_pos_m
        back = front + self.p0[-1] - cav["length"]
        where = f"lane '{lane}' between {back:.1f} m and {front:.1f} m"
        while True:
            while not self._room(lane, front, back, v0, cav):
                self._waiting(f"room to insert the platoon on {where}")
            missing = self._add_platoon(front, v0, cav["tau"])
            if not missing:
                break
            # refused although the stretch looked clear: a vehicle changed into it during the
            # step. With other traffic on the edge retry later; on an empty edge it is final.
            traffic = set(api.edge.getLastStepVehicleIDs(first_edge)) - set(self.ids)
            for vid in self.ids:
                api.vehicle.remove(vid)  # inserted or still pending (and then never inserted)
            if not traffic:
                j = self.ids.index(missing[0])
                raise PlantError(
                    f"SUMO did not insert vehicle '{missing[0]}' at "
                    f"{front + self.p0[j]:.2f} m on route '{self.sumo.route}' "
                    f"(lane occupied or off the lane?)"
                )
            self.insert_retries += 1
            self._waiting(f"SUMO to accept the platoon on {where}")
        self._subscribe()
        p, v, a_measured = self._read(0.0)
        a_leader = a_measured[0] if self.free_leader else leader0[2]
        # the followers' a_0 is the leader's, as in the point-mass plant (on their references);
        # native followers' is SUMO's
        a0 = a_measured[1:] if self.native_followers else np.full(self.n, a_leader)
        return self._start(p, v, a_leader, a0)

    def _add_platoon(self, front: float, v0: float, tau: float) -> list[str]:
        """Add the platoon (leader at ``front``), run the insertion step; the ids SUMO refused."""
        api = self.backend.api
        try:
            api.vehicletype.setTau(self.sumo.vtype, self.model.dt_s)  # let the insertion check pass
            for j, (vid, p0) in enumerate(zip(self.ids, self.p0, strict=True)):
                api.vehicle.add(
                    vid,
                    self.sumo.route,
                    typeID=self.sumo.vtype,
                    depart="now",
                    departLane=str(self.sumo.depart_lane),
                    departPos=repr(float(front + p0)),
                    departSpeed=repr(float(v0)),
                )
                if (j or not self.free_leader) and not (j and self.native_followers):
                    api.vehicle.setSpeedMode(vid, SPEED_MODE)
                api.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE)
            self._advance()
            api.vehicletype.setTau(self.sumo.vtype, tau)
            if self.run.follower_model is not None:
                # inserted as `vtype` (whose tau the insertion check used), then switched: the
                # baseline vType's own tau is never touched (CACC's setTau also resets its
                # tauCACCToACC)
                present = set(api.vehicle.getIDList())
                for vid in self.ids[1:]:
                    if vid in present:
                        api.vehicle.setType(vid, self.follower_vtype_id)
        except self.backend.errors as exc:
            raise PlantError(
                f"cannot add the platoon in SUMO ({self.sumocfg}): {one_line(exc)}"
            ) from None
        present = set(api.vehicle.getIDList())
        return [vid for vid in self.ids if vid not in present]

    def _room(self, lane: str, front: float, back: float, v0: float, cav: dict) -> bool:
        """Whether ``[back, front]`` of ``lane`` is clear enough to insert at ``v0`` (module
        doc, "Departure time")."""
        api = self.backend.api
        tau = cav["tau"] if self.free_leader else self.model.dt_s
        for vid in api.lane.getLastStepVehicleIDs(lane):
            pos, speed = api.vehicle.getLanePosition(vid), api.vehicle.getSpeed(vid)
            rear = pos - api.vehicle.getLength(vid)
            if rear >= front:  # ahead: our leader's secure gap (SUMO's getSecureGap formula)
                decel = cav["decel"]
                lead_decel = max(decel, api.vehicle.getDecel(vid))
                need = v0 * tau + v0 * v0 / (2.0 * decel) - speed * speed / (2.0 * lead_decel)
                if rear - front - cav["minGap"] < max(need, 0.0) + 1.0:
                    return False
            elif pos <= back:  # behind: its own safe gap to our last follower
                need = api.vehicle.getSecureGap(vid, speed, v0, cav["decel"])
                if back - pos - api.vehicle.getMinGap(vid) < need + 1.0:
                    return False
            else:
                return False
        return not self._changing_in(lane, front, back)

    def _changing_in(self, lane: str, front: float, back: float) -> bool:
        """Whether a vehicle beside ``[back, front]`` of ``lane`` (on a neighbouring lane,
        within one step's travel) signals a lane change into it: SUMO would then refuse the
        insertion in that step (module doc, "Departure time")."""
        api = self.backend.api
        edge, index = api.lane.getEdgeID(lane), int(lane.rsplit("_", 1)[1])
        for side, blinker in ((index - 1, BLINKER_LEFT), (index + 1, BLINKER_RIGHT)):
            if not 0 <= side < api.edge.getLaneNumber(edge):
                continue
            for vid in api.lane.getLastStepVehicleIDs(f"{edge}_{side}"):
                if not api.vehicle.getSignals(vid) & blinker:
                    continue
                pos, reach = api.vehicle.getLanePosition(vid), api.vehicle.getSpeed(vid)
                reach = reach * self.model.dt_s + 1.0
                if pos > back - reach and pos - api.vehicle.getLength(vid) < front + reach:
                    return True
        return False

    def _take_over(self) -> PlatoonState:
        api = self.backend.api
        while True:
            present = set(api.vehicle.getIDList())
            wanted = self._takeover_ids()
            missing = [vid for vid in wanted if vid not in present]
            for vid in wanted:
                if vid in self._departed and vid not in present:
                    raise PlantError(
                        f"vehicle '{vid}' left the simulation before the "
                        f"take-over at SUMO time {api.simulation.getTime():.1f} s"
                    )
            if len(wanted) == self.n + 1 and not missing:
                break
            match = (
                f"of vType '{self.sumo.follower_vtype}'"
                if self.sumo.follower_vtype
                else f"with id prefix '{self.sumo.follower_prefix}'"
            )
            what = (
                f"vehicle '{missing[0]}' to depart"
                if missing
                else f"{self.n - len(wanted) + 1} more vehicle(s) {match} to depart"
                if len(wanted) <= self.n
                else "the platoon"
            )
            self._waiting(what)
        self.ids = wanted
        self.present_sumo_s = api.simulation.getTime() - self.model.dt_s
        problem = None
        while True:
            for vid in wanted:
                if vid not in set(api.vehicle.getIDList()):
                    raise PlantError(
                        f"platoon did not form ({problem}; then vehicle '{vid}' left the "
                        f"simulation at SUMO time {api.simulation.getTime():.1f} s)"
                    )
            problem, dist = formation_problem(
                api.vehicle, wanted, self.spacing_m, self.sumo.gap_tolerance_m
            )
            if problem is None:
                break
            now = api.simulation.getTime() - self.model.dt_s
            if now >= self.present_sumo_s + self.sumo.formation_timeout_s - EPS_S:
                raise PlantError(
                    f"platoon did not form ({problem}; at SUMO time {now:.1f} s, "
                    f"formation_timeout_s = {self.sumo.formation_timeout_s:g} s)"
                )
            self._waiting(f"the platoon to form ({problem})")
        gaps = dist
        for j, vid in enumerate(wanted):
            if (j or not self.free_leader) and not (j and self.native_followers):
                api.vehicle.setSpeedMode(vid, SPEED_MODE)
            api.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE)
            if j and self.run.follower_model is not None:
                api.vehicle.setType(vid, self.follower_vtype_id)
        self.p0 = np.zeros(self.n + 1)
        self._subscribe()
        odometer, v, a = self._read(0.0)
        self.p0 = -np.asarray(gaps) - odometer
        a_leader = a[0] if self.free_leader else self._leader(0.0)[2]
        return self._start(odometer + self.p0, v, a_leader, a[1:])

    def _start(self, p: np.ndarray, v: np.ndarray, a_leader: float, a: np.ndarray) -> PlatoonState:
        """Fix ``t_0`` and return the state at it."""
        self._k = 0
        self.t0_sumo_s = round(self.backend.api.simulation.getTime() - self.model.dt_s, 9)
        if not self.sumo.leader:
            self.present_sumo_s = self.t0_sumo_s
        api, lead = self.backend.api, self.ids[0]
        route, index = api.vehicle.getRoute(lead), api.vehicle.getRouteIndex(lead)
        before = sum(api.lane.getLength(f"{edge}_0") for edge in route[: max(index, 0)])
        self.road_offset_m = before + api.vehicle.getLanePosition(lead) - float(p[0])
        self._state = PlatoonState(
            0.0,
            np.array([p[0], v[0], a_leader]),
            p[1:],
            v[1:],
            np.asarray(a, dtype=float),
            self._ahead_and_lights(0.0, p, v),
        )
        return self._state

    def _takeover_ids(self) -> list[str]:
        if self.sumo.followers:
            return [self.sumo.leader, *self.sumo.followers]
        found = [
            vid
            for vid in self._departed  # follower_prefix "" with a vType
            if vid.startswith(self.sumo.follower_prefix)
            and vid != self.sumo.leader
            and (not self.sumo.follower_vtype or self._types.get(vid) == self.sumo.follower_vtype)
        ]
        return [self.sumo.leader, *found[: self.n]]
