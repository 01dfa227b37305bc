"""CAV traffic: every platoon the CAVs of the background demand form, each under PERL, in one
SUMO run.

:func:`run_cav_traffic` starts SUMO with the scenario's configuration and, every step: tags the
departing CAVs (:class:`~perl_sumo.sim.sumo.cavs.CavFleet`, the ``sumo.cavs`` share or vTypes),
lets the platoon manager form and maintain platoons from what is observed
(:class:`~perl_sumo.platoons.manager.PlatoonManager`), and gives each platoon's followers their
commands from the platoon's own centralised MPC (the paper's, :class:`~perl_sumo.control.mpc.
PlatoonMPC`), each vehicle's own residual learner and its own injected actuation error, through
the MPC's lag model (eq. 1) as in the SUMO plant. Platoon leaders and free CAVs are driven by
SUMO. It runs SUMO from its begin for ``sumo.depart_s + duration_s``; the scenario's own
platoon keys (``leader``, ``followers``, ``route``) are not used: the platoons are the CAVs'.

* Coordinates: a platoon's positions are odometers plus a per-vehicle offset fixed when the
  vehicle joins (the gap SUMO reports then, plus its predecessor's length), so that a platoon's
  spacings are SUMO's at the join and the odometers' afterwards (also across a foreign vehicle
  that cuts in, which the MPC then sees as an ``ahead`` row).
* A join's catch-up is a reference change: over the horizon, the joiner's desired spacing is
  its spacing now closing at :data:`CATCH_UP_MPS` to the platoon's spacing policy (its speed
  reference the leader's plus that), so it closes at that speed whatever it lost before; its
  platoon's MPC allows spacings up to the widest at the join (``d_max_m`` raised while someone
  joins, in steps of :data:`D_MAX_STEP_M`). MPCs are pooled by size and bound and reset when a
  platoon takes one.
* Learners are keyed by vehicle id: each controlled CAV's residual learner (one follower's) and
  actuation error (its own noise stream, in the order CAVs are first controlled) keep their
  state when it moves between platoons or is free for a while.
* Baseline ``sumo:<model>`` (e.g. ``sumo:cacc``, ``sumo:acc``): the CAVs at the same share and
  seed, each switched to a vType with SUMO's model (``cavs.vtype``'s attributes, its parameters
  matched to the spacing policy as the one-platoon baselines') and driven by SUMO, without a
  manager: what a user gets from plain per-vehicle ACC/CACC.
* Step log: one row per CAV in the simulation and step (``platoon_id``, ``role``); events: the
  manager's, one row each (``events.parquet``).
* Speed: a follower's commanded speed is capped at what its lane allows (SUMO's
  ``getAllowedSpeed``: the limit times its speed factor), a joiner's at that plus
  :data:`CATCH_UP_MPS` (as simpla's catch-up vType drives faster), counted in
  ``speed_capped_steps``.
* Status: ``collision`` when SUMO reports a CAV in a collision, else ``ok``; every CAV
  collision is counted (``cav_collisions``), and gaps below ``NEAR_MISS_GAP_M`` between a
  controlled CAV and the vehicle ahead are counted as near misses (steps).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from perl_sumo.control.mpc import FALLBACK, PlatoonMPC
from perl_sumo.control.reference import constant_acceleration, predict_ahead
from perl_sumo.control.residual import Residual, make_residual
from perl_sumo.errors import ConfigError, PlantError
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.platoons.draw import CavDraw, cav_rng
from perl_sumo.platoons.manager import PlatoonManager
from perl_sumo.records import status as run_status
from perl_sumo.scenario.controllers import check_controller
from perl_sumo.scenario.schema import ErrorModel, Scenario
from perl_sumo.scenario.sumo_block import CavConfig
from perl_sumo.sim.actuation import ActuationError
from perl_sumo.sim.sumo.baselines import (
    default_params,
    is_baseline,
    sumo_model,
    vtype_id,
    vtype_xml,
)
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.cavs import CavFleet, CavReading
from perl_sumo.sim.sumo.command import SumoRun, sumo_args
from perl_sumo.sim.sumo.files import find_vtype, read_sumocfg

CATCH_UP_MPS = 2.0
"""How fast a joiner's desired spacing closes to the platoon's [m/s]."""
D_MAX_STEP_M = 10.0
"""A joining platoon's raised ``d_max_m`` is a multiple of this, so that MPCs are reused [m]."""
NEAR_MISS_GAP_M = 2.0
"""A controlled CAV's bumper gap below this counts as a near miss [m]."""
STEP_COLUMNS = (
    "time_s",
    "vehicle_id",
    "platoon_id",
    "role",
    "lane",
    "p_m",
    "v_mps",
    "a_mps2",
    "gap_m",
    "u_mpc_mps",
    "u_cmd_mps",
    "u_applied_mps",
)
"""The step log's columns (``p_m``: the platoon's coordinate, a free CAV's odometer)."""
EVENT_COLUMNS = ("time_s", "vehicle", "platoon", "kind", "reason")
"""``events.parquet``'s columns."""


@dataclass
class CavTrafficResult:
    """What a CAV-traffic run leaves."""

    scenario: str
    controller: str
    error: str
    seed: int
    status: str
    """``ok``, ``collision`` or ``aborted: <reason>``."""
    steps: pd.DataFrame
    """One row per CAV and step (:data:`STEP_COLUMNS`)."""
    events: pd.DataFrame
    """One row per manoeuvre (:data:`EVENT_COLUMNS`)."""
    metrics: dict[str, float] = field(default_factory=dict)
    """``cavs``, ``departed``, ``drawn_share``, ``cav_collisions``, ``near_miss_steps``,
    ``platoons_formed``, ``mean_platoon_size`` (over the steps and platoons), ``max_platoon_size``,
    ``controlled_steps``, ``mpc_fallbacks``, ``mpc_built`` (MPCs built; the others reused),
    ``speed_capped_steps`` (a follower's command above its lane's allowed speed, capped)."""
    message: str = ""

    def write(self, folder: Path | str) -> None:
        """``steps.parquet`` and ``events.parquet`` into ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.steps.to_parquet(folder / "steps.parquet", index=False)
        self.events.to_parquet(folder / "events.parquet", index=False)


@dataclass
class VehicleControl:
    """One CAV's own controller parts, kept while it is in the simulation (keyed by its id)."""

    residual: Residual
    actuator: ActuationError
    a_mps2: float = 0.0
    """Its lag's acceleration, applied over the coming step [m/s^2]."""
    pending: tuple[PlatoonState, np.ndarray, np.ndarray] | None = None
    """The last step's view, MPC and sent commands, to learn from once the step is seen."""


@dataclass
class PlatoonControl:
    """One platoon's MPC for its current members (rebuilt when they or its joiners change)."""

    key: tuple[tuple[str, ...], frozenset[str]]
    """Its members, leader first, and its joiners."""
    mpc: PlatoonMPC
    bucket: tuple[int, float]
    """The MPC's followers and ``d_max_m`` [m] (its key in :attr:`CavTraffic.pool`)."""


def check_cav_run(scenario: Scenario, controller: str, error: ErrorModel) -> CavConfig:
    """The scenario's CAV block, or ConfigError naming why it cannot run as CAV traffic."""
    where = f"scenarios.{scenario.name}"
    if scenario.sumo is None or scenario.sumo.cavs is None:
        raise ConfigError(f"{where}: CAV traffic needs a sumo block with cavs")
    learner = check_controller(controller)
    if learner == "oracle":
        raise ConfigError(
            f"{where}: CAV traffic runs mpc, mpc+q, mpc+nn or sumo:<model>, not {controller!r}"
        )
    if not error.constant:
        raise ConfigError(
            f"{where}: CAV traffic takes a constant error (no per_vehicle, schedule or drift)"
        )
    return scenario.sumo.cavs


class CavTraffic:
    """The run of :func:`run_cav_traffic` (module doc), stepped by :meth:`step`."""

    def __init__(
        self,
        scenario: Scenario,
        controller: str,
        error: ErrorModel,
        seed: int,
        backend: SumoBackend,
    ):
        cfg = check_cav_run(scenario, controller, error)
        self.scenario, self.cfg, self.error = scenario, cfg, error
        self.learner = check_controller(controller)
        self.baseline = sumo_model(controller) if is_baseline(controller) else None
        """SUMO's car-following model of a ``sumo:<model>`` baseline: every CAV of that model
        (vType :func:`~perl_sumo.sim.sumo.baselines.vtype_id`), no manager, no MPC."""
        self.dt_s = dt = scenario.dt_s
        self.model = VehicleModel(dt, scenario.mpc.model)
        assert scenario.sumo is not None  # (checked)
        lookahead = max(cfg.catchup_dist_m, scenario.sumo.lookahead_m)
        draw = CavDraw(cfg, cav_rng(seed))
        if self.baseline is None:
            self.fleet = CavFleet(backend, draw, lookahead)
        else:
            self.fleet = CavFleet(backend, draw, lookahead, vtype_id(self.baseline), True)
        self.manager = PlatoonManager(cfg, dt)
        noise, learn = np.random.SeedSequence(seed).spawn(2)
        self._noise_seq, self._learn_seq = noise, learn
        bare = dataclasses.replace(
            scenario.sumo, leader="", followers=(), follower_prefix="", follower_vtype=""
        )
        self._one = dataclasses.replace(scenario, followers=1, vehicles=(), sumo=bare)
        self._commanded: set[str] = set()  # the CAVs commanded at the last step
        self.vehicles: dict[str, VehicleControl] = {}
        self.platoons: dict[str, PlatoonControl] = {}
        self.offset: dict[str, float] = {}
        """Each platoon member's position offset [m]: ``p = odometer + offset``."""
        self.home: dict[str, str] = {}
        """The platoon each member's offset is in."""
        self.rows: dict[str, list] = {c: [] for c in STEP_COLUMNS}
        self.counts = dict.fromkeys(
            (
                "cav_collisions",
                "near_miss_steps",
                "controlled_steps",
                "mpc_fallbacks",
                "mpc_built",
                "speed_capped_steps",
            ),
            0,
        )
        self._t = dt * np.arange(1, scenario.mpc.horizon + 1)
        self._t2 = self._t * self._t
        self._offsets: dict[int, np.ndarray] = {}  # a constant policy's (N, I) offsets by I
        self.pool: dict[tuple[int, float], list[PlatoonMPC]] = {}
        """Idle MPCs by their number of followers and ``d_max_m``, reused (reset) by the next
        platoon of that size: building one costs milliseconds."""
        self.sizes: list[int] = []
        self.max_size = 0

    # ------------------------------------------------------------------ per vehicle

    def _vehicle(self, vid: str) -> VehicleControl:
        """``vid``'s own parts, made the first time it is controlled."""
        own = self.vehicles.get(vid)
        if own is None:
            noise = np.random.default_rng(self._noise_seq.spawn(1)[0])
            learn = np.random.default_rng(self._learn_seq.spawn(1)[0])
            actuator = ActuationError(self.error, noise)
            own = VehicleControl(make_residual(self.learner, self._one, actuator, learn), actuator)
            self.vehicles[vid] = own
        return own

    # ------------------------------------------------------------------ the step

    def step(self, time_s: float) -> None:
        """One control step at SUMO time ``time_s`` (the state after the last SUMO step)."""
        fleet, manager = self.fleet, self.manager
        fleet.update()
        readings = fleet.read()
        self.counts["cav_collisions"] += len(fleet.colliding())
        if self.baseline is not None:  # SUMO drives every CAV with the baseline's model
            self._log(time_s, readings, {})
            return
        manager.update(time_s, {vid: r.seen for vid, r in readings.items()})
        self._fix_offsets(readings)
        commands: list[tuple[str, float]] = []
        logged: dict[str, tuple[float, float, float]] = {}
        for pid, members in manager.platoons.items():
            commands += self._control(time_s, pid, members, readings, logged)
        for pid in [pid for pid in self.platoons if pid not in manager.platoons]:
            self._release(self.platoons.pop(pid))
        modes = []
        for vid in readings:
            role = manager.role(vid)
            modes.append((vid, {"follower": "controlled", "joining": "controlled"}.get(role, role)))
            if role not in ("follower", "joining") and vid in self.vehicles:
                self.vehicles[vid].pending = None  # no transition to learn from
        fleet.set_modes((vid, "free" if m == "leaving" else m) for vid, m in modes)
        fleet.command(commands)
        self._commanded = {vid for vid, _ in commands}
        self._log(time_s, readings, logged)

    def _fix_offsets(self, readings: dict[str, CavReading]) -> None:
        """Offsets of the platoons' members: a leader's ``p`` is its odometer plus its offset
        (0 when it first leads), a member's fixed when it comes into its platoon from SUMO's
        gap to its predecessor then (module doc), or, not seen behind it, moved with the
        member ahead of it that came in with it (a platoon joining at a tail)."""
        offset, home, manager = self.offset, self.home, self.manager
        for pid, members in manager.platoons.items():
            lead = members[0]
            if lead not in offset:
                offset[lead], home[lead] = 0.0, pid
            home[lead] = pid  # (a leader keeps its coordinate)
            shift = None
            for ahead, vid in itertools.pairwise(members):
                if home.get(vid) == pid:
                    shift = None
                    continue
                r, front = readings[vid], readings[ahead]
                p_front = front.odometer_m + offset[ahead]
                if r.seen.ahead == ahead and math.isfinite(r.seen.gap_m):
                    new = p_front - (r.seen.gap_m + front.length_m) - r.odometer_m
                elif shift is not None and vid in offset:
                    new = offset[vid] + shift
                else:  # not seen behind it: the odometers' spacing
                    new = offset[ahead]
                shift = new - offset[vid] if vid in offset else None
                offset[vid], home[vid] = new, pid
        members_now = set(manager.of)
        for vid in [v for v in offset if v not in members_now]:
            del offset[vid]  # free again: a new offset at its next join
            home.pop(vid, None)

    def _control(
        self,
        time_s: float,
        pid: str,
        members: list[str],
        readings: dict[str, CavReading],
        logged: dict[str, tuple[float, float, float]],
    ) -> list[tuple[str, float]]:
        """The followers' speed commands of platoon ``pid`` for the coming step."""
        dt, offset, model = self.dt_s, self.offset, self.model
        followers = members[1:]
        n = len(followers)
        p = np.array([readings[v].odometer_m + offset[v] for v in members])
        v = np.array([readings[x].seen.speed_mps for x in members])
        own = [self._vehicle(x) for x in followers]
        for vid, o in zip(followers, own, strict=True):
            if vid not in self._commanded:  # newly controlled: SUMO's acceleration
                o.a_mps2, o.pending = readings[vid].a_mps2, None
        a = np.array([readings[members[0]].a_mps2] + [o.a_mps2 for o in own])
        control = self._platoon_control(pid, members, p, v, a)
        state = PlatoonState(time_s, np.array([p[0], v[0], a[0]]), p[1:], v[1:], a[1:])
        state = dataclasses.replace(state, ahead=self._ahead(followers, members, p, readings))
        ref, lead_p = self._reference(control, members, state)
        step = control.mpc.step(state.x, ref, lead_p, predict_ahead(state, dt, control.mpc.N))
        self.counts["mpc_fallbacks"] += step.status == FALLBACK
        out = []
        for i, (vid, o) in enumerate(zip(followers, own, strict=True)):
            j = slice(i + 1, i + 2)
            view = PlatoonState(time_s, state.leader, p[j], v[j], a[j])
            if o.pending is not None:
                before, u_mpc, u_cmd = o.pending
                o.residual.observe(before, u_mpc, u_cmd, view)
            u_mpc = step.u[i : i + 1]
            u_cmd = o.residual.command(u_mpc, view)
            u_applied = o.actuator.apply(u_cmd, time_s)
            _, v_next, a_next = model.step(p[i + 1 : i + 2], view.v, view.a, u_applied)
            o.a_mps2 = float(a_next[0])
            o.pending = (view, u_mpc, u_cmd)
            speed = max(float(v_next[0]), 0.0)
            allowed = readings[vid].allowed_mps
            if vid in control.key[1]:  # a joiner may catch up (simpla's catch-up speed factor)
                allowed += CATCH_UP_MPS
            if speed > allowed:  # no CAV faster than its lane allows (counted)
                speed = allowed
                self.counts["speed_capped_steps"] += 1
            out.append((vid, speed))
            logged[vid] = (float(u_mpc[0]), float(u_cmd[0]), float(u_applied[0]))
            gap = readings[vid].seen.gap_m
            self.counts["near_miss_steps"] += gap < NEAR_MISS_GAP_M
        self.counts["controlled_steps"] += n
        self.sizes.append(len(members))
        self.max_size = max(self.max_size, len(members))
        return out

    def _platoon_control(
        self,
        pid: str,
        members: list[str],
        p: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
    ) -> PlatoonControl:
        """The platoon's MPC, chosen again (and reset at the measured state) when its members
        or joiners changed: one of :attr:`pool` for its size and spacing bound (``d_max_m``
        raised to the widest spacing while someone joins, in steps of
        :data:`D_MAX_STEP_M`), built when none is free."""
        joining = frozenset(x for x in members[1:] if x in self.manager.joining)
        key = (tuple(members), joining)
        control = self.platoons.get(pid)
        if control is not None and control.key == key:
            return control
        if control is not None:
            self._release(control)
        n, limits = len(members) - 1, self.scenario.mpc.limits
        d_max = limits.d_max_m
        if joining:
            widest = float(np.max(p[:-1] - p[1:]))
            d_max = max(d_max, D_MAX_STEP_M * math.ceil(widest / D_MAX_STEP_M + 1e-9))
        idle = self.pool.setdefault((n, d_max), [])
        if idle:
            mpc = idle.pop()
        else:
            cfg = self.scenario.mpc
            if d_max != limits.d_max_m:
                cfg = dataclasses.replace(cfg, limits=dataclasses.replace(limits, d_max_m=d_max))
            mpc = PlatoonMPC(cfg, self.dt_s, n, cutin_rows=True)
            self.counts["mpc_built"] += 1
        mpc.reset(v[1:] + a[1:] / self.model.gain)
        control = PlatoonControl(key, mpc, (n, d_max))
        self.platoons[pid] = control
        return control

    def _release(self, control: PlatoonControl) -> None:
        """``control``'s MPC back into :attr:`pool`."""
        self.pool.setdefault(control.bucket, []).append(control.mpc)

    def _reference(
        self, control: PlatoonControl, members: list[str], state: PlatoonState
    ) -> tuple[np.ndarray, np.ndarray]:
        """X*_{k+1..k+N} (N, 3I) from the leader's state at constant acceleration, and its
        positions (N,); a joiner's desired spacing is its spacing now, closing at
        :data:`CATCH_UP_MPS` to the policy's (module doc)."""
        N, n = control.mpc.N, len(members) - 1
        t = self._t
        p0, v0, a0 = (float(x) for x in state.leader)
        if a0 < 0.0 and v0 + a0 * t[-1] < 0.0:  # it stops within the horizon
            lead = state.leader[:, None]
            lp, lv, la = constant_acceleration(lead[0], lead[1], lead[2], t)
            lp, lv, la = lp[:, 0], lv[:, 0], la[:, 0]
        else:
            lp, lv, la = p0 + v0 * t + 0.5 * a0 * self._t2, v0 + a0 * t, np.full(N, a0)
        rule = self.scenario.spacing_rule
        if rule.constant:
            offsets = self._offsets.get(n)
            if offsets is None:
                offsets = self._offsets[n] = rule.offsets_m(n, lv)
        else:
            offsets = rule.offsets_m(n, lv)  # (N, I)
        extra = np.zeros((N, n))
        closing = np.zeros((N, n))
        if control.key[1]:
            desired = np.diff(rule.offsets_m(n, float(v0)), prepend=0.0)
            spacing = state.spacing
            for i, vid in enumerate(members[1:]):
                if vid in control.key[1]:
                    left = spacing[i] - desired[i] - CATCH_UP_MPS * t
                    extra[:, i] = np.maximum(left, 0.0)
                    closing[:, i] = np.where(left > 0.0, CATCH_UP_MPS, 0.0)
            extra, closing = np.cumsum(extra, axis=1), np.cumsum(closing, axis=1)
        ones = np.ones(n)
        ref = np.concatenate(
            [lp[:, None] - offsets - extra, lv[:, None] * ones + closing, la[:, None] * ones], 1
        )
        return ref, lp

    def _ahead(
        self, followers: list[str], members: list[str], p: np.ndarray, readings: dict
    ) -> np.ndarray:
        """Rows [p front, v, a] of foreign vehicles directly ahead of a follower (NaN: its
        predecessor is ahead)."""
        rows = np.full((len(followers), 3), np.nan)
        for i, vid in enumerate(followers):
            seen = readings[vid].seen
            if seen.ahead and seen.ahead != members[i] and math.isfinite(seen.gap_m):
                v, a, length = self.fleet.front(seen.ahead)
                rows[i] = (p[i + 1] + seen.gap_m + length, v, a)
        return rows

    def _log(
        self,
        time_s: float,
        readings: dict[str, CavReading],
        logged: dict[str, tuple[float, float, float]],
    ) -> None:
        rows, manager, offset = self.rows, self.manager, self.offset
        nan3 = (math.nan, math.nan, math.nan)
        for vid, r in readings.items():
            u = logged.get(vid, nan3)
            own = self.vehicles.get(vid)
            a = own.a_mps2 if vid in logged and own is not None else r.a_mps2
            values = (
                time_s,
                vid,
                manager.of.get(vid, ""),
                manager.role(vid),
                r.seen.lane,
                r.odometer_m + offset.get(vid, 0.0),
                r.seen.speed_mps,
                a,
                r.seen.gap_m,
                *u,
            )
            for column, value in zip(STEP_COLUMNS, values, strict=True):
                rows[column].append(value)

    # ------------------------------------------------------------------ results

    def tables(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The step log and the events."""
        steps = pd.DataFrame(self.rows)
        events = pd.DataFrame(
            [dataclasses.astuple(e) for e in self.manager.events], columns=list(EVENT_COLUMNS)
        )
        return steps, events

    def metrics(self) -> dict[str, float]:
        fleet = self.fleet
        drawn = fleet.draw.drawn
        formed = sum(e.kind in ("form", "split") and bool(e.platoon) for e in self.manager.events)
        return {
            "cavs": float(len(self.vehicles_seen)),
            "departed": float(fleet.departed),
            "drawn_share": len(fleet.drawn_ids) / drawn if drawn else 0.0,
            **{k: float(v) for k, v in self.counts.items()},
            "platoons_formed": float(formed),
            "mean_platoon_size": float(np.mean(self.sizes)) if self.sizes else 0.0,
            "max_platoon_size": float(self.max_size),
        }

    @property
    def vehicles_seen(self) -> set[str]:
        return set(self.rows["vehicle_id"])


def baseline_vtype_file(scenario: Scenario, model: str, sumocfg: Path, folder: Path) -> Path:
    """The additional file defining the baseline's vType: ``cavs.vtype``'s attributes from the
    configuration's files with ``model`` as car-following model, its parameters matched to the
    scenario's spacing policy at the leader's ``speed_mps`` (as the one-platoon baselines')."""
    assert scenario.sumo is not None and scenario.sumo.cavs is not None
    base = find_vtype(read_sumocfg(sumocfg), scenario.sumo.cavs.vtype) or {}
    params = default_params(model, scenario.spacing_rule, scenario.leader.speed_mps)
    path = folder / f"{vtype_id(model)}.add.xml"
    path.write_text(vtype_xml(vtype_id(model), base, model, params))
    return path


def run_cav_traffic(
    scenario: Scenario,
    controller: str,
    error: ErrorModel,
    seed: int = 0,
    error_name: str = "custom",
    base_dir: Path | str = ".",
    run: SumoRun | None = None,
    fcd_path: Path | None = None,
) -> CavTrafficResult:
    """Run ``scenario``'s CAV traffic (module doc) with ``controller`` under ``error``;
    ``sumo.sumocfg`` is relative to ``base_dir``, ``run`` has SUMO's settings (its seed; default
    ``seed``), ``fcd_path`` an FCD output of every vehicle (none by default)."""
    check_cav_run(scenario, controller, error)
    assert scenario.sumo is not None
    run = run or SumoRun(seed=seed)
    sumocfg = Path(base_dir) / scenario.sumo.sumocfg
    if not sumocfg.is_file():
        raise ConfigError(f"scenarios.{scenario.name}.sumo.sumocfg: not found: {sumocfg}")
    backend = SumoBackend()
    steps = round((scenario.sumo.depart_s + scenario.duration_s) / scenario.dt_s)
    status, message = run_status.OK, ""
    cav = CavTraffic(scenario, controller, error, seed, backend)
    folder = tempfile.TemporaryDirectory(prefix="perl_sumo_cavs_")
    vtype_file = None
    if cav.baseline is not None:
        vtype_file = baseline_vtype_file(scenario, cav.baseline, sumocfg, Path(folder.name))
    try:
        backend.start(sumo_args(sumocfg, scenario.dt_s, run, fcd_path, vtype_file))
        for k in range(steps):
            cav.step(round(k * scenario.dt_s, 9))
            backend.step()
        if cav.counts["cav_collisions"]:
            status = run_status.COLLISION
            message = f"collision: {cav.counts['cav_collisions']} CAV collisions"
    except backend.errors as exc:
        status = message = f"aborted: SUMO refused a command ({' '.join(str(exc).split())})"
    except PlantError as exc:
        status = message = f"aborted: {exc}"
    finally:
        backend.close()
        folder.cleanup()
    steps_table, events = cav.tables()
    return CavTrafficResult(
        scenario.name,
        controller,
        error_name,
        seed,
        status,
        steps_table,
        events,
        cav.metrics(),
        message,
    )
