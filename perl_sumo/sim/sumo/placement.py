"""Placing the platoon in SUMO at ``t_0``: inserting it on a route, or taking over vehicles.

:class:`Placement` is owned by :class:`~perl_sumo.sim.sumo.plant.SumoPlant`; it is given the
backend, the scenario's SUMO block and what it needs of the platoon, steps SUMO until then
(:class:`~perl_sumo.sim.sumo.warmup.Warmup`), inserts the platoon
(:class:`~perl_sumo.sim.sumo.insertion.Insertion`) or takes it over
(:class:`~perl_sumo.sim.sumo.formation.TakeOver`), and returns a :class:`Placed` platoon: its
ids and where its vehicles are relative to one another. The plant then reads the state at
``t_0`` (:mod:`perl_sumo.sim.sumo.observe`).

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
  the insertion retried later (:attr:`Placement.insert_retries`; those vehicles then have one
  step in the FCD); with no other vehicle on the edge a refusal is final.
  Waiting ends with :class:`~perl_sumo.errors.PlantError` after ``wait_timeout_s``.
* Take-over (``leader`` set): instead of inserting, the plant waits (from ``depart_s``) until
  the leader and the followers (``followers``, or the first I vehicles, in departure order,
  whose id starts with ``follower_prefix`` or whose ``vehicle.getTypeID`` is ``follower_vtype``)
  are all driving; each platoon vehicle gets lane-change mode
  :data:`~perl_sumo.sim.sumo.modes.FORMATION_LANE_CHANGE_MODE` (strategic changes only) as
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

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.demand import Demand, read_demand
from perl_sumo.sim.sumo.files import read_sumocfg
from perl_sumo.sim.sumo.formation import TakeOver
from perl_sumo.sim.sumo.insertion import Insertion
from perl_sumo.sim.sumo.modes import LANE_CHANGE_MODE, SPEED_MODE
from perl_sumo.sim.sumo.warmup import Warmup

__all__ = ["LANE_CHANGE_MODE", "LEADER_ID", "SPEED_MODE", "Placed", "Placement"]

LEADER_ID = "leader"
"""SUMO id of an inserted leader; inserted followers are ``f1`` .. ``fI``."""
DEPART_MARGIN_M = 10.0
"""Inserted without ``depart_pos_m``, the leader starts this far beyond the platoon's length
(``I spacing``) from the start of the departure lane [m]."""


def leader_depart_pos_m(sumo: SumoScenario, n_followers: int, spacing_m: float) -> float:
    """Where an inserted leader departs on its lane [m]: ``depart_pos_m``, by default the
    platoon's length plus :data:`DEPART_MARGIN_M`.

    Raises
    ------
    ValueError
        Inserted, the followers would not fit behind the leader on the lane.
    """
    depart = sumo.depart_pos_m
    pos = n_followers * spacing_m + DEPART_MARGIN_M if depart is None else depart
    if not sumo.leader and pos - n_followers * spacing_m < 0:
        raise ValueError(
            f"depart_pos_m = {pos} m leaves no room "
            f"for {n_followers} followers {spacing_m} m apart behind the leader"
        )
    return pos


def inserted_ids(n_followers: int) -> list[str]:
    """SUMO ids of an inserted platoon, leader first: ``leader``, ``f1`` .. ``fI``."""
    return [LEADER_ID] + [f"f{i}" for i in range(1, n_followers + 1)]


def given_ids(sumo: SumoScenario, n_followers: int) -> list[str]:
    """The platoon's ids as known before SUMO starts, leader first: :func:`inserted_ids`, or the
    take-over's ``leader`` and ``followers`` (with ``follower_prefix`` or ``follower_vtype``
    the followers are found at the take-over: the leader alone)."""
    if not sumo.leader:
        return inserted_ids(n_followers)
    return [sumo.leader, *sumo.followers]


def road_position_m(api: Any, vid: str) -> float:
    """Vehicle ``vid``'s position along its route from the route's start [m]: the lengths of
    the route's edges before its current one (their lane 0) plus its lane position."""
    route, index = api.vehicle.getRoute(vid), api.vehicle.getRouteIndex(vid)
    before = sum(api.lane.getLength(f"{edge}_0") for edge in route[: max(index, 0)])
    return float(before + api.vehicle.getLanePosition(vid))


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


@dataclass(frozen=True)
class Placed:
    """A platoon placed in SUMO at ``t_0``, as :meth:`Placement.place` leaves it."""

    ids: list[str]
    """SUMO ids, leader first."""
    gaps_m: np.ndarray | None
    """Taken over: each vehicle's front-to-front distance along its route to the leader (0 for
    the leader), shape ``(I + 1,)`` [m]; inserted: ``None`` (the vehicles stand at the
    insertion offsets)."""
    present_sumo_s: float
    """SUMO time at which every platoon vehicle was driving (taken over); NaN when inserted."""


class Placement:
    """Insertion or take-over of the SUMO plant's platoon (module doc).

    Parameters
    ----------
    backend
        The simulation (started before :meth:`place`).
    sumo
        The scenario's SUMO block: route, vType and lane to insert on, or vehicles to take
        over; departure time, waits and formation tolerance.
    sumocfg
        The SUMO configuration (named in error messages).
    offsets_m
        Insertion: each vehicle's position relative to the leader, leader first (0,
        ``-spacing``, ...), shape ``(I + 1,)`` [m].
    spacing_m
        Take-over: the front-to-front spacing the platoon must have formed [m].
    dt_s
        SUMO's step [s].
    depart_pos_m
        Insertion: the leader's position on the departure lane [m].
    leader_speed_mps
        A scripted leader's initial speed [m/s]; ``None`` for a free leader.
    native_followers
        SUMO drives the followers (they keep its speed mode).
    baseline_vtype
        The vType the followers are switched to once placed (a baseline's), else ``None``.
    """

    def __init__(
        self,
        backend: SumoBackend,
        sumo: SumoScenario,
        sumocfg: Path,
        offsets_m: np.ndarray,
        spacing_m: float,
        dt_s: float,
        depart_pos_m: float,
        leader_speed_mps: float | None,
        native_followers: bool,
        baseline_vtype: str | None,
    ):
        self.backend = backend
        self.sumo = sumo
        self.n = len(offsets_m) - 1
        self.dt_s = dt_s
        self.warmup = Warmup(backend, sumo)
        self.insertion = Insertion(
            backend,
            self.warmup,
            sumo,
            sumocfg,
            offsets_m,
            dt_s,
            depart_pos_m,
            leader_speed_mps,
            native_followers,
            baseline_vtype,
        )
        self.takeover = TakeOver(
            backend,
            self.warmup,
            sumo,
            self.n,
            spacing_m,
            dt_s,
            leader_speed_mps is None,
            native_followers,
            baseline_vtype,
        )
        self.ids = given_ids(sumo, self.n)
        """The platoon's SUMO ids, leader first: as known before SUMO starts
        (:func:`given_ids`), then, taken over, as found once every member drives."""

    @property
    def insert_retries(self) -> int:
        """Insertions SUMO refused although the lane looked clear (a vehicle changed into the
        stretch during the insertion step), retried later; each leaves the vehicles SUMO did
        insert in SUMO's outputs for that one time step."""
        return self.insertion.retries

    def place(self) -> Placed:
        """Run SUMO to ``depart_s``, then insert the platoon or take it over (module doc).

        Raises
        ------
        PlantError
            The platoon could not be placed (module doc).
        """
        self.ids = given_ids(self.sumo, self.n)
        self.insertion.retries = 0
        self.warmup.departed, self.warmup.types = [], {}
        self.warmup.run_until(self.sumo.depart_s)
        if not self.sumo.leader:
            self.insertion.insert(self.ids)
            return Placed(self.ids, None, float("nan"))
        self.ids = self.takeover.members()
        present_sumo_s = self.backend.api.simulation.getTime() - self.dt_s
        gaps = self.takeover.formed(self.ids, present_sumo_s)
        self.takeover.take(self.ids)
        return Placed(self.ids, gaps, present_sumo_s)
