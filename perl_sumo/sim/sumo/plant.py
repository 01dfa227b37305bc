"""SUMO plant: the platoon driven in SUMO, with the point-mass plant's actuator lag (eq. 1).

SUMO moves the vehicles; the actuator lag is the same
:class:`~perl_sumo.control.model.VehicleModel` as in
:class:`~perl_sumo.sim.pointmass.PointMassPlant`. The plant keeps each follower's acceleration
``a_k`` (the one applied over the coming step). ``step(u)`` commands the speed
``v_{k+1} = v_k + a_k dt`` with ``vehicle.setSpeed``, and with SUMO's ballistic update the vehicle
then moves ``p_{k+1} = p_k + (v_k + v_{k+1}) dt / 2 = p_k + v_k dt + a_k dt^2 / 2``, exactly
eq. (1); the new ``a_{k+1} = g (u_k - v_k)`` is computed from the speed SUMO reports.

The leader is either *scripted* (a profile: commanded its profile's speed at ``t_{k+1}``, its
``a`` is the profile's) or *free* (``profile=None``, the scenario's leader profile ``sumo``: not
commanded; it keeps SUMO's speed mode and car-following model and drives in traffic, and its
``a`` is SUMO's measured acceleration).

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
* Insertion (the default): the vehicles are added on lane ``depart_lane`` of the route's first
  edge, the leader at ``leader_depart_pos_m`` and the followers ``spacing`` behind one another,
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
  one behind its own secure gap away. If SUMO still refuses (a vehicle changed lanes into the
  stretch in that step) the platoon is removed and the insertion retried later
  (:attr:`SumoPlant.insert_retries`); with no other vehicle on the edge a refusal is final.
  Waiting ends with :class:`~perl_sumo.errors.PlantError` after ``wait_timeout_s``.
* Take-over (``leader_id`` set): instead of inserting, the plant waits (from ``depart_s``) until
  the leader and the followers (``follower_ids``, or the first I vehicles, in departure order,
  whose id starts with ``follower_prefix`` or whose ``vehicle.getTypeID`` is ``follower_vtype``)
  are all driving, and takes them over: followers get speed mode 96, everyone lane-change mode
  0, and the initial positions are leader 0 and each follower minus its front-to-front distance
  along its route to the leader (``vehicle.getDrivingDistance``). Each vehicle's predecessor
  must be on the lane it will follow without changing lanes (its best lane continuation). The
  followers' initial ``a`` is SUMO's measured acceleration.
* Position: ``p`` is the odometer (``vehicle.getDistance``, the distance driven along the route)
  plus a per-vehicle offset fixed at ``t_0`` (inserted: leader 0, follower ``i`` at
  ``-i spacing``), so it is the same coordinate on any route, across edges and junctions.
* Time: plant time ``t_k = k dt`` counts from the platoon's insertion (or take-over), ``t_0 = 0``
  whatever ``depart_s``. SUMO's outputs (FCD, collisions) stamp the state at ``t_k`` with SUMO
  time :attr:`SumoPlant.t0_sumo_s` ``+ t_k`` (and ``simulation.getTime()`` reads one ``dt``
  more).
* Cut-ins: every step the vehicle directly ahead of each follower in its lane is read
  (subscription ``VAR_LEADER`` with look-ahead ``lookahead_m``). SUMO's gap is from the
  follower's front plus its ``minGap`` to that vehicle's rear, so its front is at
  ``p_i + gap + minGap_i + length``. If it is not the platoon predecessor, row ``i`` of
  :attr:`PlatoonState.ahead` is ``[p front, v, a]`` of it (else NaN); a non-platoon vehicle
  starting to be directly ahead of a follower counts one cut-in (:attr:`SumoPlant.cutins`;
  one already there at a take-over counts at ``t_0``). A platoon vehicle out of order (not the
  predecessor) fills the row too but is not a cut-in.
* Negative speeds: a commanded ``v_{k+1} < 0`` is clipped to 0 (SUMO does not reverse); the
  point-mass plant does not clip, so the two differ only once a vehicle would stop.
* A scripted leader's ``p``, ``v`` are SUMO's, its ``a`` the profile's. For a profile whose speed
  is piecewise linear on the step grid (constant, phases) SUMO's leader position equals the
  profile's; otherwise (sinusoid) it is the trapezoidal integral of the profile's speed, O(dt^2)
  off the closed form. A taken-over scripted leader jumps to the profile's speed at ``t_1``.
* A platoon vehicle that leaves the simulation (removed, arrived at the end of its route,
  teleported) ends the run with :class:`~perl_sumo.errors.PlantError`.
* Car-following baselines (``follower_model``, :mod:`perl_sumo.sim.sumo.baselines`): at ``reset`` an
  additional file defining vType ``perl_<model>`` (a copy of ``vtype``'s attributes from the
  configuration's route/additional files, with the model and ``follower_model_params``) is
  written to a temporary folder and passed with ``--additional-files`` after the
  configuration's own additional files (or appended to an ``--additional-files`` of
  ``extra_args``). Inserted followers are added as ``vtype`` (so the insertion check uses its
  tau trick above) and switched to ``perl_<model>`` with ``vehicle.setType`` right after the
  insertion step, before they move; taken-over followers are switched at the take-over. The
  leader keeps its vType. *Intercepted* followers stay speed-commanded and
  :meth:`SumoPlant.follow_speeds` gives the model's speeds; *native* followers keep SUMO's
  speed mode (and with it SUMO's cooperative speed adjustments for merging vehicles), ``step``
  ignores their commands and their ``a`` is SUMO's measured acceleration.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perl_sumo.control.model import VehicleModel
from perl_sumo.errors import PlantError
from perl_sumo.scenario.profiles import Profile, make_profile
from perl_sumo.scenario.schema import Scenario
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.sim.plant import PlatoonState
from perl_sumo.sim.sumo import baselines
from perl_sumo.sim.sumo.bridge import SumoBackend

SPEED_MODE = 96
"""TraCI speed mode of the commanded vehicles: bits 0-4 off, bit 5 and bit 6 on (module doc)."""
LANE_CHANGE_MODE = 0
"""TraCI lane-change mode of the platoon vehicles: no lane changes."""
LEADER_ID = "leader"
"""SUMO id of an inserted leader; inserted followers are ``f1`` .. ``fI``."""
_EPS_S = 1e-9


@dataclass(frozen=True)
class SumoOptions:
    """How the SUMO plant runs SUMO and places the platoon."""

    route_id: str = "platoon_route"
    """Route (defined in the scenario's route file) the inserted platoon drives."""
    vtype: str = "cav"
    """Vehicle type of the inserted platoon vehicles."""
    depart_s: float = 0.0
    """SUMO time from which the platoon is inserted or taken over [s]."""
    depart_lane: int = 0
    """Lane index (0 = rightmost) of the route's first edge the platoon is inserted on."""
    leader_depart_pos_m: float | None = None
    """Leader's insertion position on that lane [m]; ``None`` leaves room for the followers
    behind: ``I x spacing + 10``."""
    leader_id: str = ""
    """Take over this vehicle of the route files as leader (instead of inserting one)."""
    follower_ids: tuple[str, ...] = ()
    """With ``leader_id``: take over these vehicles as followers, front to back."""
    follower_prefix: str = ""
    """With ``leader_id``: take over the first I vehicles whose id starts with this, in
    departure order."""
    follower_vtype: str = ""
    """With ``leader_id``: take over the first I vehicles of this vType (``getTypeID``, read as
    they depart), in departure order."""
    wait_timeout_s: float = 3600.0
    """Longest SUMO time to wait after ``depart_s`` for room to insert or for the vehicles to
    take over [s]."""
    lookahead_m: float = 200.0
    """How far ahead of each follower the vehicle directly ahead is looked for [m]."""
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
    follower_model: str | None = None
    """Give the followers this SUMO car-following model (a ``carFollowModel`` id or a
    :data:`perl_sumo.sim.sumo.baselines.MODELS` name, e.g. ``IDM``, ``sumo:cacc``): they drive with
    vType ``perl_<model>``, a copy of ``vtype`` (as defined in the configuration's files) with
    that model and ``follower_model_params``. ``None``: the followers keep ``vtype``."""
    follower_model_params: Mapping[str, str] | tuple[tuple[str, str], ...] = ()
    """vType attributes of ``perl_<model>`` on top of the copy (``tau``, gains; see
    :func:`perl_sumo.sim.sumo.baselines.default_params`); stored as ``(key, value)`` string
    pairs."""
    follower_native: bool | None = None
    """With ``follower_model``: ``True`` lets SUMO drive the followers with the model (not
    speed-commanded: no actuation error or lag, ``step`` ignores the commands); ``False`` keeps
    them speed-commanded (see :meth:`SumoPlant.follow_speeds`); ``None``: native unless the
    model is in :data:`perl_sumo.sim.sumo.baselines.INTERCEPTED`."""

    def __post_init__(self) -> None:
        params = self.follower_model_params
        pairs = params.items() if isinstance(params, Mapping) else params
        object.__setattr__(self, "follower_model_params", tuple((str(k), str(v)) for k, v in pairs))
        if self.follower_model is not None:
            object.__setattr__(
                self,
                "follower_model",
                baselines.sumo_model(self.follower_model, "SumoOptions.follower_model"),
            )
        elif self.follower_model_params or self.follower_native:
            raise ValueError("follower_model_params / follower_native need a follower_model")


class SumoPlant:
    """The platoon in SUMO, behind the :class:`~perl_sumo.sim.plant.Plant` interface.

    Inserted, the followers start on their references (``spacing_m`` behind one another, at the
    leader's initial speed and acceleration), like the point-mass plant. ``reset`` starts SUMO
    (closing any simulation this plant had open), runs it to the platoon's departure and returns
    the state at ``t_0``; ``close`` ends it.

    Parameters
    ----------
    sumocfg
        The SUMO configuration (network and route file with ``route_id`` and ``vtype``).
    profile
        Leader reference, the leader is commanded its speed; ``None``: a free leader.
    n_followers
        Number of followers I.
    spacing_m
        Initial front-to-front distance between consecutive inserted vehicles [m].
    dt_s
        Step [s]; SUMO's step length (a whole number of milliseconds).
    dynamics
        The followers' true actuator lag.
    options
        SUMO settings; keyword arguments (fields of :class:`SumoOptions`) override its fields.

    Attributes
    ----------
    ids
        SUMO ids of the platoon, leader first (known after ``reset`` with ``follower_prefix``
        or ``follower_vtype``).
    t0_sumo_s
        SUMO time of the state at ``t_0`` (the time stamp of that state in SUMO's outputs).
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
    timing
        Accumulated wall time [s] of ``sumo_step``, ``read`` (subscription results, checks,
        counters, cut-ins), ``write`` (speed commands) and ``follow`` (:meth:`follow_speeds`),
        the number of ``steps``, and ``reset`` (starting SUMO and running it to ``t_0``).
    """

    def __init__(
        self,
        sumocfg: Path | str,
        profile: Profile | None,
        n_followers: int,
        spacing_m: float,
        dt_s: float,
        dynamics: Dynamics,
        options: SumoOptions | None = None,
        **overrides,
    ):
        self.sumocfg = Path(sumocfg)
        self.profile = profile
        self.n = n_followers
        self.spacing_m = spacing_m
        self.model = VehicleModel(dt_s, dynamics)
        self.options = o = dataclasses.replace(options or SumoOptions(), **overrides)
        if abs(dt_s * 1000.0 - round(dt_s * 1000.0)) > 1e-9 or dt_s <= 0:
            raise ValueError(f"dt_s must be a positive whole number of milliseconds, got {dt_s}")
        if o.follower_ids and len(o.follower_ids) != n_followers:
            raise ValueError(
                f"follower_ids lists {len(o.follower_ids)} vehicles for {n_followers} followers"
            )
        given = sum(map(bool, (o.follower_ids, o.follower_prefix, o.follower_vtype)))
        if given > 1:
            raise ValueError("give one of follower_ids, follower_prefix, follower_vtype")
        if given and not o.leader_id:
            raise ValueError("follower_ids / follower_prefix / follower_vtype need a leader_id")
        if o.leader_id and not given:
            raise ValueError(
                "a taken-over leader needs follower_ids, follower_prefix or follower_vtype"
            )
        self.ids = self._given_ids()
        self.p0 = -spacing_m * np.arange(n_followers + 1)
        """Position offsets (leader first) [m]: ``p = odometer + p0``; set again at ``reset``."""
        depart = o.leader_depart_pos_m
        self.leader_depart_pos_m = n_followers * spacing_m + 10.0 if depart is None else depart
        """Leader's insertion position on the departure lane [m]."""
        if not o.leader_id and self.leader_depart_pos_m + self.p0[-1] < 0:
            raise ValueError(
                f"leader_depart_pos_m = {self.leader_depart_pos_m} m leaves no room "
                f"for {n_followers} followers {spacing_m} m apart behind the leader"
            )
        self.backend = SumoBackend(gui=o.gui)
        self._traffic: bool | None = None
        self._vtype_dir: tempfile.TemporaryDirectory | None = None
        self.vtype_file: Path | None = None
        """The additional file defining the followers' baseline vType (written at ``reset``
        into a temporary folder removed at ``close``), or ``None`` without ``follower_model``."""
        self.t0_sumo_s = float("nan")
        self._k = 0
        self._state: PlatoonState | None = None
        self._reset_counters()

    @property
    def has_traffic(self) -> bool:
        """Whether other vehicles can cut in (so the MPC needs its cut-in rows): a take-over,
        or route/additional files of the configuration that define vehicles, flows or trips."""
        if self._traffic is None:
            self._traffic = bool(self.options.leader_id) or _defines_traffic(self.sumocfg)
        return self._traffic

    @property
    def follower_vtype_id(self) -> str:
        """The followers' vType: ``perl_<model>`` with ``follower_model``, else ``vtype``."""
        model = self.options.follower_model
        return self.options.vtype if model is None else baselines.vtype_id(model)

    @property
    def native_followers(self) -> bool:
        """Whether SUMO drives the followers with their car-following model (not commanded)."""
        o = self.options
        if o.follower_model is None:
            return False
        if o.follower_native is None:
            return o.follower_model not in baselines.INTERCEPTED
        return o.follower_native

    @property
    def free_leader(self) -> bool:
        """Whether the leader drives freely under SUMO's models (no profile)."""
        return self.profile is None

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        base_dir: Path | str = ".",
        options: SumoOptions | None = None,
        *,
        sumocfg: Path | str | None = None,
        **overrides,
    ) -> SumoPlant:
        """The SUMO plant for ``scenario``.

        The scenario's ``sumo`` block gives the configuration (``sumocfg`` relative to
        ``base_dir``, the YAML file's folder), route, vType, departure, take-over ids and
        ``fcd_gzip``; ``sumocfg`` replaces its configuration (and is needed without a block).
        The leader is free for profile ``sumo``, else scripted with the profile the runner
        builds. ``options`` and ``overrides`` (fields of :class:`SumoOptions`) come last.
        """
        block = scenario.sumo
        if sumocfg is None:
            if block is None:
                raise ValueError(f"scenario '{scenario.name}' has no sumo block; give sumocfg")
            sumocfg = Path(base_dir) / block.sumocfg
        fields: dict = {}
        if block is not None:
            fields = dict(
                route_id=block.route,
                vtype=block.vtype,
                depart_s=block.depart_s,
                depart_lane=block.depart_lane,
                leader_depart_pos_m=None if block.depart_pos_m < 0 else block.depart_pos_m,
                leader_id=block.leader,
                follower_ids=tuple(block.followers),
                follower_prefix=block.follower_prefix,
                follower_vtype=block.follower_vtype,
                fcd_gzip=block.fcd_gzip,
            )
        base = dataclasses.replace(options or SumoOptions(), **fields)
        profile = None
        if scenario.leader.profile != "sumo":
            profile = make_profile(
                scenario.leader,
                scenario.duration_s + scenario.dt_s * scenario.mpc.horizon,
                f"scenarios.{scenario.name}.leader",
            )
        return cls(
            sumocfg,
            profile,
            scenario.followers,
            scenario.spacing_m,
            scenario.dt_s,
            scenario.vehicle,
            base,
            **overrides,
        )

    # ------------------------------------------------------------------ lifecycle

    def _given_ids(self) -> list[str]:
        o = self.options
        if not o.leader_id:
            return [LEADER_ID] + [f"f{i}" for i in range(1, self.n + 1)]
        return [o.leader_id, *o.follower_ids]  # prefix or vType followers: found at reset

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

    def sumo_args(self) -> list[str]:
        """SUMO's command line (without the binary); an option in ``extra_args`` replaces ours."""
        o = self.options
        ours = [
            ("-c", str(self.sumocfg)),
            ("--step-length", repr(float(self.model.dt_s))),
            ("--begin", "0"),
            ("--seed", str(o.seed)),
            ("--collision.action", "warn"),
            ("--collision.check-junctions", "true"),
            ("--no-step-log", "true"),
            ("--no-warnings", "true"),
            ("--duration-log.disable", "true"),
        ]
        if o.fcd_output is not None:
            ours += [("--fcd-output", str(self.fcd_path)), ("--fcd-output.acceleration", "true")]
        if o.collision_output is not None:
            ours.append(("--collision-output", str(o.collision_output)))
        extra = list(o.extra_args)
        if self.vtype_file is not None:
            extra, merged = _append_additional(extra, str(self.vtype_file))
            if not merged:  # the configuration's own additional files, then ours
                files = baselines.config_inputs(self.sumocfg, ("additional-files",))
                ours.append(
                    ("--additional-files", ",".join([*map(str, files), str(self.vtype_file)]))
                )
        given = {a.split("=")[0] for a in extra if a.startswith("-")}
        return [a for pair in ours if pair[0] not in given for a in pair] + extra

    @property
    def fcd_path(self) -> Path | None:
        """The FCD file SUMO writes (with ``.gz`` when gzipped), or ``None``."""
        fcd = self.options.fcd_output
        if fcd is None or not self.options.fcd_gzip or str(fcd).endswith(".gz"):
            return fcd
        return Path(f"{fcd}.gz")

    def reset(self) -> PlatoonState:
        """Start SUMO, run it to the platoon's departure, place the platoon, return its state."""
        self.close()
        if not self.sumocfg.is_file():
            raise PlantError(f"SUMO configuration not found: {self.sumocfg}")
        self._reset_counters()
        self.ids = self._given_ids()
        start = time.perf_counter()
        self._write_follower_vtype()
        self.backend.start(self.sumo_args())
        try:
            self._run_until(self.options.depart_s)
            state = self._take_over() if self.options.leader_id else self._insert()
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

    def _write_follower_vtype(self) -> None:
        """Write the additional file with the followers' baseline vType (``follower_model``):
        a copy of ``vtype``'s attributes from the configuration's route/additional files."""
        o = self.options
        if o.follower_model is None:
            return
        base = baselines.read_vtype(self.sumocfg, o.vtype) or {}
        text = baselines.vtype_xml(
            self.follower_vtype_id, base, o.follower_model, dict(o.follower_model_params)
        )
        self._vtype_dir = tempfile.TemporaryDirectory(prefix="perl_sumo_vtype_")
        self.vtype_file = Path(self._vtype_dir.name) / f"{self.follower_vtype_id}.add.xml"
        self.vtype_file.write_text(text)

    def __enter__(self) -> SumoPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.backend.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ placing the platoon

    def _advance(self) -> None:
        """One SUMO step before ``t_0``, remembering the departures (in order) and, with
        ``follower_vtype``, their vTypes."""
        api = self.backend.api
        self.backend.step()
        departed = api.simulation.getDepartedIDList()
        self._departed += departed
        if self.options.follower_vtype:
            for vid in departed:
                try:
                    self._types[vid] = api.vehicle.getTypeID(vid)
                except self.backend.errors:
                    pass  # arrived in the step it departed: never a follower

    def _run_until(self, t_s: float) -> None:
        while self.backend.api.simulation.getTime() < t_s - _EPS_S:
            self._advance()

    def _waiting(self, what: str) -> None:
        """Step once while waiting for ``what``; raise once waiting is hopeless."""
        sim = self.backend.api.simulation
        now, o = sim.getTime(), self.options
        if now > o.depart_s + o.wait_timeout_s + _EPS_S:
            raise PlantError(
                f"gave up waiting for {what} at SUMO time {now:.1f} s "
                f"(wait_timeout_s = {o.wait_timeout_s:g} s after depart_s)"
            )
        if sim.getMinExpectedNumber() == 0 or 0 <= sim.getEndTime() <= now + _EPS_S:
            raise PlantError(f"the SUMO simulation ended at {now:.1f} s while waiting for {what}")
        self._advance()

    def _insert(self) -> PlatoonState:
        api, o = self.backend.api, self.options
        try:
            first_edge = api.route.getEdges(o.route_id)[0]
            lane = f"{first_edge}_{o.depart_lane}"
            lane_speed = api.lane.getMaxSpeed(lane)
            vt = o.vtype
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
                f"cannot add the platoon in SUMO ({self.sumocfg}): {_one_line(exc)}"
            ) from None
        if self.leader_depart_pos_m > api.lane.getLength(lane):
            raise PlantError(
                f"leader_depart_pos_m = {self.leader_depart_pos_m:g} m is beyond "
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
                    f"{front + self.p0[j]:.2f} m on route '{o.route_id}' "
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
        api, o = self.backend.api, self.options
        try:
            api.vehicletype.setTau(o.vtype, self.model.dt_s)  # let the insertion check pass
            for j, (vid, p0) in enumerate(zip(self.ids, self.p0, strict=True)):
                api.vehicle.add(
                    vid,
                    o.route_id,
                    typeID=o.vtype,
                    depart="now",
                    departLane=str(o.depart_lane),
                    departPos=repr(float(front + p0)),
                    departSpeed=repr(float(v0)),
                )
                if (j or not self.free_leader) and not (j and self.native_followers):
                    api.vehicle.setSpeedMode(vid, SPEED_MODE)
                api.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE)
            self._advance()
            api.vehicletype.setTau(o.vtype, tau)
            if o.follower_model is not None:
                # inserted as `vtype` (whose tau the insertion check used), then switched: the
                # baseline vType's own tau is never touched (CACC's setTau also resets its
                # tauCACCToACC)
                present = set(api.vehicle.getIDList())
                for vid in self.ids[1:]:
                    if vid in present:
                        api.vehicle.setType(vid, self.follower_vtype_id)
        except self.backend.errors as exc:
            raise PlantError(
                f"cannot add the platoon in SUMO ({self.sumocfg}): {_one_line(exc)}"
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
        return True

    def _take_over(self) -> PlatoonState:
        api, o = self.backend.api, self.options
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
            if len(wanted) == self.n + 1 and not missing and not self._on_junction(wanted):
                break
            match = (
                f"of vType '{o.follower_vtype}'"
                if o.follower_vtype
                else f"with id prefix '{o.follower_prefix}'"
            )
            what = (
                f"vehicle '{missing[0]}' to depart"
                if missing
                else f"{self.n - len(wanted) + 1} more vehicle(s) {match} to depart"
                if len(wanted) <= self.n
                else "the platoon to leave a junction"
            )
            self._waiting(what)
        self.ids = wanted
        road, pos = api.vehicle.getRoadID(wanted[0]), api.vehicle.getLanePosition(wanted[0])
        gaps = [0.0]
        for j in range(1, self.n + 1):
            vid, pred = wanted[j], wanted[j - 1]
            if not self._follows_lane_of(vid, pred):
                raise PlantError(
                    f"follower '{vid}' (lane '{api.vehicle.getLaneID(vid)}') is not "
                    f"on the lane of its predecessor '{pred}' "
                    f"('{api.vehicle.getLaneID(pred)}'): the platoon must share a "
                    f"lane"
                )
            d = api.vehicle.getDrivingDistance(vid, road, pos, api.vehicle.getLaneIndex(wanted[0]))
            if not gaps[-1] < d < 1e6:
                raise PlantError(
                    f"follower '{vid}' is not behind '{pred}' along its route "
                    f"(distance to the leader {d:.1f} m)"
                )
            gaps.append(d)
        for j, vid in enumerate(wanted):
            if (j or not self.free_leader) and not (j and self.native_followers):
                api.vehicle.setSpeedMode(vid, SPEED_MODE)
            api.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE)
            if j and self.options.follower_model is not None:
                api.vehicle.setType(vid, self.follower_vtype_id)
        self.p0 = np.zeros(self.n + 1)
        self._subscribe()
        odometer, v, a = self._read(0.0)
        self.p0 = -np.asarray(gaps) - odometer
        a_leader = a[0] if self.free_leader else self._leader(0.0)[2]
        return self._start(odometer + self.p0, v, a_leader, a[1:])

    def _takeover_ids(self) -> list[str]:
        o = self.options
        if o.follower_ids:
            return [o.leader_id, *o.follower_ids]
        found = [
            vid
            for vid in self._departed  # follower_prefix "" with a vType
            if vid.startswith(o.follower_prefix)
            and vid != o.leader_id
            and (not o.follower_vtype or self._types.get(vid) == o.follower_vtype)
        ]
        return [o.leader_id, *found[: self.n]]

    def _on_junction(self, ids: list[str]) -> bool:
        return any(self.backend.api.vehicle.getRoadID(vid).startswith(":") for vid in ids)

    def _follows_lane_of(self, vid: str, pred: str) -> bool:
        """Whether ``pred`` is on ``vid``'s lane or on its best continuation (no lane change)."""
        api = self.backend.api
        lane, target = api.vehicle.getLaneID(vid), api.vehicle.getLaneID(pred)
        for entry in api.vehicle.getBestLanes(vid):
            if entry[0] == lane:
                return target == lane or target in entry[5]
        return False

    def _subscribe(self) -> None:
        tc = self.backend.tc
        self._vars = (
            tc.VAR_SPEED,
            tc.VAR_DISTANCE,
            tc.VAR_ROAD_ID,
            tc.VAR_ACCELERATION,
            tc.VAR_LEADER,
        )
        self._estop_var = tc.VAR_EMERGENCYSTOPPING_VEHICLES_IDS
        self._invalid = tc.INVALID_DOUBLE_VALUE
        for j, vid in enumerate(self.ids):
            self.backend.subscribe_vehicle(
                vid,
                self._vars if j else self._vars[:-1],
                leader_dist=self.options.lookahead_m if j else None,
            )
        self.backend.api.simulation.subscribe([self._estop_var])
        api = self.backend.api
        self._min_gap = np.array([api.vehicle.getMinGap(vid) for vid in self.ids])
        self.emergency_decel = np.array([api.vehicle.getEmergencyDecel(vid) for vid in self.ids])
        self._platoon = set(self.ids)

    def _start(self, p: np.ndarray, v: np.ndarray, a_leader: float, a: np.ndarray) -> PlatoonState:
        """Fix ``t_0`` and return the state at it."""
        self._k = 0
        self.t0_sumo_s = round(self.backend.api.simulation.getTime() - self.model.dt_s, 9)
        self._state = PlatoonState(
            0.0,
            np.array([p[0], v[0], a_leader]),
            p[1:],
            v[1:],
            np.asarray(a, dtype=float),
            self._ahead(0.0, p),
        )
        return self._state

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
        ahead = self._ahead(t_next, p)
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
        return self._state

    def follow_speeds(self, state: PlatoonState | None = None) -> np.ndarray | None:
        """The speed [m/s] each follower's SUMO car-following model chooses now, shape (I,);
        ``None`` with :attr:`native_followers` (SUMO applies it itself).

        For follower ``i`` with speed ``state.v[i]`` (``state``: the current state, the
        default; the gaps are always the current step's) and the vehicle directly ahead of it
        in SUMO (its predecessor or a cut-in, from the step's ``VAR_LEADER`` subscription):
        ``vehicle.getFollowSpeed(follower, v, gap, v_ahead, apparentDecel_ahead, id_ahead)``,
        with no vehicle within ``lookahead_m`` a free road (gap 1e6 m). Then SUMO's
        ``moveHelper`` bounds: at most ``min(lane speed limit x speedFactor, maxSpeed,
        v + accel dt)``, at least ``v - emergencyDecel dt`` (and 0). The model is the
        followers' vType's (``follower_model``, else ``vtype``'s own). This is the speed the
        model wants at the next step; :func:`perl_sumo.sim.sumo.baselines.speed_command` makes it a
        command for the lagged vehicle. Stateful models (ACC/CACC control-mode hysteresis)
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
        out = np.empty(self.n)
        try:
            for i in range(self.n):
                vid, v = self.ids[i + 1], max(float(s.v[i]), 0.0)
                leader = self._results[i + 1].get(var)
                if leader and leader[0]:
                    lid, gap = leader
                    speed = api.vehicle.getFollowSpeed(
                        vid,
                        v,
                        gap,
                        api.vehicle.getSpeed(lid),
                        api.vehicle.getApparentDecel(lid),
                        lid,
                    )
                else:
                    speed = api.vehicle.getFollowSpeed(
                        vid,
                        v,
                        _FREE_GAP_M,
                        api.vehicle.getAllowedSpeed(vid),
                        api.vehicle.getDecel(vid),
                        "",
                    )
                v_max = min(
                    api.vehicle.getAllowedSpeed(vid),
                    api.vehicle.getMaxSpeed(vid),
                    v + api.vehicle.getAccel(vid) * dt,
                )
                v_min = min(v - api.vehicle.getEmergencyDecel(vid) * dt, v_max)
                out[i] = max(min(speed, v_max), v_min, 0.0)
        except self.backend.errors as exc:
            raise self._lost(exc, s.time_s) from None
        self.timing["follow"] += time.perf_counter() - start
        return out

    def _read(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, speeds and SUMO's accelerations (leader first); raise if one is gone."""
        results = self.backend.api.vehicle.getAllSubscriptionResults()
        speed, distance, road, accel = self._vars[:4]
        p, v, a = (np.empty(self.n + 1) for _ in range(3))
        self._results = []
        for j, vid in enumerate(self.ids):
            r = results.get(vid)
            if r is None:
                arrived = vid in self.backend.api.simulation.getArrivedIDList()
                raise PlantError(
                    f"vehicle '{vid}' left the simulation at t={t:.2f} s"
                    + (" (arrived at the end of its route)" if arrived else "")
                )
            if not r[road] or r[distance] == self._invalid:
                raise PlantError(f"vehicle '{vid}' left the road (teleported) at t={t:.2f} s")
            p[j] = r[distance] + self.p0[j]
            v[j] = r[speed]
            a[j] = r[accel]
            self._results.append(r)
        return p, v, a

    def _ahead(self, t: float, p: np.ndarray) -> np.ndarray:
        """Rows [p front, v, a] of the vehicle directly ahead of each follower when it is not
        its predecessor (NaN rows otherwise); counts the cut-ins."""
        api, var = self.backend.api, self._vars[4]
        ahead = np.full((self.n, 3), np.nan)
        intrusions = set()
        for i in range(self.n):
            leader = self._results[i + 1].get(var)
            if not leader or not leader[0] or leader[0] == self.ids[i]:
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
        return PlantError(f"SUMO refused a command at t={t:.2f} s: {_one_line(exc)}")


_FREE_GAP_M = 1.0e6
"""Gap given to ``getFollowSpeed`` when no vehicle is ahead within the look-ahead [m]."""

_TRAFFIC_TAGS = {"vehicle", "flow", "trip", "person", "personFlow", "container", "containerFlow"}


def _defines_traffic(sumocfg: Path) -> bool:
    """Whether the route or additional files of ``sumocfg`` define any traffic (True when a
    file cannot be read: better an unneeded constraint row than a missed cut-in)."""
    try:
        inputs = ET.parse(sumocfg).getroot().find("input")
        values = (
            []
            if inputs is None
            else [
                node.get("value", "")
                for tag in ("route-files", "additional-files")
                for node in inputs.iter(tag)
            ]
        )
        names = " ".join(values).replace(",", " ").split()
        for name in names:
            for _, node in ET.iterparse(sumocfg.parent / name):
                if node.tag in _TRAFFIC_TAGS:
                    return True
                node.clear()
    except (OSError, ET.ParseError):
        return True
    return False


def _append_additional(args: list[str], path: str) -> tuple[list[str], bool]:
    """Append ``path`` to an ``--additional-files`` / ``-a`` option in ``args``; whether
    there was one."""
    out = list(args)
    for j, arg in enumerate(out):
        if arg in ("-a", "--additional-files") and j + 1 < len(out):
            out[j + 1] = f"{out[j + 1]},{path}"
            return out, True
        if arg.startswith("--additional-files="):
            out[j] = f"{arg},{path}"
            return out, True
    return out, False


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())
