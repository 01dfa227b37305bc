"""Inserting the platoon into SUMO's traffic at ``t_0``: waiting for room on the departure lane,
adding the vehicles, retrying a refused insertion.

:class:`Insertion` is used by :class:`~perl_sumo.sim.sumo.placement.Placement` (whose module
doc describes insertion and the departure time).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perl_sumo.errors import PlantError
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.files import one_line
from perl_sumo.sim.sumo.modes import set_platoon_modes
from perl_sumo.sim.sumo.warmup import Warmup

BLINKER_RIGHT, BLINKER_LEFT = 1, 2
"""SUMO's signal bits of a vehicle that wants to change lanes to its right or left."""
SECURE_GAP_MARGIN_M = 1.0
"""Room kept beyond SUMO's secure gap to the vehicles ahead of and behind the stretch the
platoon is inserted on [m]."""
BLINKER_REACH_M = 1.0
"""Beyond one step's travel, how far beside the stretch a blinking vehicle counts as changing
into it [m]."""


class Insertion:
    """The platoon added on the departure lane once its stretch is clear.

    Parameters
    ----------
    backend
        The running simulation.
    warmup
        SUMO stepped while waiting for room.
    sumo
        The scenario's SUMO block: ``route``, ``vtype``, ``depart_lane``.
    sumocfg
        The SUMO configuration (named in error messages).
    offsets_m
        Each vehicle's position relative to the leader, leader first, shape ``(I + 1,)`` [m].
    dt_s
        SUMO's step [s] (the insertion step's vType ``tau``).
    depart_pos_m
        The leader's position on the departure lane [m].
    leader_speed_mps
        A scripted leader's initial speed [m/s]; ``None`` for a free leader (its desired speed).
    native_followers
        SUMO drives the followers (they keep its speed mode).
    baseline_vtype
        The vType the followers are switched to after the insertion step, else ``None``.
    """

    def __init__(
        self,
        backend: SumoBackend,
        warmup: Warmup,
        sumo: SumoScenario,
        sumocfg: Path,
        offsets_m: np.ndarray,
        dt_s: float,
        depart_pos_m: float,
        leader_speed_mps: float | None,
        native_followers: bool,
        baseline_vtype: str | None,
    ):
        self.backend = backend
        self.warmup = warmup
        self.sumo = sumo
        self.sumocfg = sumocfg
        self.offsets_m = offsets_m
        self.dt_s = dt_s
        self.depart_pos_m = depart_pos_m
        self.leader_speed_mps = leader_speed_mps
        self.native_followers = native_followers
        self.baseline_vtype = baseline_vtype
        self.retries = 0
        """Insertions SUMO refused although the lane looked clear, retried later."""

    @property
    def free_leader(self) -> bool:
        """Whether the leader drives freely under SUMO's models (no profile)."""
        return self.leader_speed_mps is None

    def insert(self, ids: list[str]) -> None:
        """Wait for room, add the platoon ``ids`` (leader first) and run the insertion step.

        Raises
        ------
        PlantError
            SUMO cannot add the platoon, refuses it on an empty edge, or waiting was hopeless.
        """
        api = self.backend.api
        first_edge, lane, cav, desired = self._departure()
        if self.depart_pos_m > api.lane.getLength(lane):
            raise PlantError(
                f"depart_pos_m = {self.depart_pos_m:g} m is beyond "
                f"the end of lane '{lane}' ({api.lane.getLength(lane):.1f} m)"
            )
        lead = desired if self.leader_speed_mps is None else self.leader_speed_mps
        v0 = max(lead, 0.0)  # everyone starts at the leader's initial speed
        front = self.depart_pos_m
        back = front + self.offsets_m[-1] - cav["length"]
        where = f"lane '{lane}' between {back:.1f} m and {front:.1f} m"
        while True:
            while not self._room(lane, front, back, v0, cav):
                self.warmup.wait(f"room to insert the platoon on {where}")
            missing = self._add_platoon(ids, front, v0, cav["tau"])
            if not missing:
                return
            # refused although the stretch looked clear: a vehicle changed into it during the
            # step. With other traffic on the edge retry later; on an empty edge it is final.
            traffic = set(api.edge.getLastStepVehicleIDs(first_edge)) - set(ids)
            for vid in ids:
                api.vehicle.remove(vid)  # inserted or still pending (and then never inserted)
            if not traffic:
                j = ids.index(missing[0])
                raise PlantError(
                    f"SUMO did not insert vehicle '{missing[0]}' at "
                    f"{front + self.offsets_m[j]:.2f} m on route '{self.sumo.route}' "
                    f"(lane occupied or off the lane?)"
                )
            self.retries += 1
            self.warmup.wait(f"SUMO to accept the platoon on {where}")

    def _departure(self) -> tuple[str, str, dict[str, float], float]:
        """The route's first edge, the departure lane, the vType's ``length``, ``minGap``,
        ``decel`` and ``tau``, and its desired speed on that lane [m/s] (what SUMO's
        ``departSpeed="desired"`` gives)."""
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
        return first_edge, lane, cav, desired

    def _add_platoon(self, ids: list[str], front: float, v0: float, tau: float) -> list[str]:
        """Add the platoon (leader at ``front``), run the insertion step; the ids SUMO refused."""
        api = self.backend.api
        try:
            api.vehicletype.setTau(self.sumo.vtype, self.dt_s)  # let the insertion check pass
            for j, (vid, p0) in enumerate(zip(ids, self.offsets_m, strict=True)):
                api.vehicle.add(
                    vid,
                    self.sumo.route,
                    typeID=self.sumo.vtype,
                    depart="now",
                    departLane=str(self.sumo.depart_lane),
                    departPos=repr(float(front + p0)),
                    departSpeed=repr(float(v0)),
                )
                set_platoon_modes(api, j, vid, self.free_leader, self.native_followers)
            self.warmup.advance()
            api.vehicletype.setTau(self.sumo.vtype, tau)
            if self.baseline_vtype is not None:
                # inserted as `vtype` (whose tau the insertion check used), then switched: the
                # baseline vType's own tau is never touched (CACC's setTau also resets its
                # tauCACCToACC)
                present = set(api.vehicle.getIDList())
                for vid in ids[1:]:
                    if vid in present:
                        api.vehicle.setType(vid, self.baseline_vtype)
        except self.backend.errors as exc:
            raise PlantError(
                f"cannot add the platoon in SUMO ({self.sumocfg}): {one_line(exc)}"
            ) from None
        present = set(api.vehicle.getIDList())
        return [vid for vid in ids if vid not in present]

    def _room(self, lane: str, front: float, back: float, v0: float, cav: dict[str, float]) -> bool:
        """Whether ``[back, front]`` of ``lane`` is clear enough to insert at ``v0`` (module
        doc of :mod:`~perl_sumo.sim.sumo.placement`, "Departure time")."""
        api = self.backend.api
        tau = cav["tau"] if self.free_leader else self.dt_s
        for vid in api.lane.getLastStepVehicleIDs(lane):
            pos, speed = api.vehicle.getLanePosition(vid), api.vehicle.getSpeed(vid)
            rear = pos - api.vehicle.getLength(vid)
            if rear >= front:  # ahead: our leader's secure gap (SUMO's getSecureGap formula)
                decel = cav["decel"]
                lead_decel = max(decel, api.vehicle.getDecel(vid))
                need = v0 * tau + v0 * v0 / (2.0 * decel) - speed * speed / (2.0 * lead_decel)
                if rear - front - cav["minGap"] < max(need, 0.0) + SECURE_GAP_MARGIN_M:
                    return False
            elif pos <= back:  # behind: its own safe gap to our last follower
                need = api.vehicle.getSecureGap(vid, speed, v0, cav["decel"])
                if back - pos - api.vehicle.getMinGap(vid) < need + SECURE_GAP_MARGIN_M:
                    return False
            else:
                return False
        return not self.changing_in(lane, front, back)

    def changing_in(self, lane: str, front: float, back: float) -> bool:
        """Whether a vehicle beside ``[back, front]`` of ``lane`` (on a neighbouring lane,
        within one step's travel) signals a lane change into it: SUMO would then refuse the
        insertion in that step."""
        api = self.backend.api
        edge, index = api.lane.getEdgeID(lane), int(lane.rsplit("_", 1)[1])
        for side, blinker in ((index - 1, BLINKER_LEFT), (index + 1, BLINKER_RIGHT)):
            if not 0 <= side < api.edge.getLaneNumber(edge):
                continue
            for vid in api.lane.getLastStepVehicleIDs(f"{edge}_{side}"):
                if not api.vehicle.getSignals(vid) & blinker:
                    continue
                pos, reach = api.vehicle.getLanePosition(vid), api.vehicle.getSpeed(vid)
                reach = reach * self.dt_s + BLINKER_REACH_M
                if pos > back - reach and pos - api.vehicle.getLength(vid) < front + reach:
                    return True
        return False
