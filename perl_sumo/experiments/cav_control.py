"""The per-step control of CAV traffic (:mod:`perl_sumo.experiments.cav_traffic`, whose module
doc describes it): :class:`CavTraffic`, each platoon under its own MPC and each CAV's own
learner and actuation error (:class:`~perl_sumo.experiments.cav_view.VehicleControl`), stepped
once per SUMO step: every platoon viewed, all references at once, each platoon's MPC and its
followers' learners, the lag model once for every follower, the commands."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pandas as pd

from perl_sumo.analysis.safety import NEAR_MISS_GAP_M
from perl_sumo.control.mpc import FALLBACK
from perl_sumo.control.reference import predict_ahead
from perl_sumo.control.residual import make_residual
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.cav_log import CavStepLog, FixedRoles
from perl_sumo.experiments.cav_platoons import CATCH_UP_MPS, PlatoonMPCs
from perl_sumo.experiments.cav_simpla import SimplaPlatoons
from perl_sumo.experiments.cav_view import PlatoonView, VehicleControl
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.platoons.draw import CavDraw, cav_rng
from perl_sumo.platoons.manager import Event, PlatoonManager
from perl_sumo.scenario.controllers import check_controller
from perl_sumo.scenario.schema import ErrorModel, Scenario
from perl_sumo.scenario.sumo_block import CavConfig
from perl_sumo.sim.actuation import ActuationError
from perl_sumo.sim.sumo.baselines import (
    is_baseline,
    sumo_model,
    vtype_id,
)
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.cavs import CavFleet, CavReading
from perl_sumo.sim.sumo.simpla import ORIGINAL, SIMPLA, Simpla

MODE_OF = {"follower": "controlled", "joining": "controlled", "leaving": "free"}
"""A CAV's SUMO modes (:meth:`~perl_sumo.sim.sumo.cavs.CavFleet.set_modes`) by its role (any
other role: the role's name)."""


def check_cav_run(scenario: Scenario, controller: str, error: ErrorModel) -> CavConfig:
    """The scenario's CAV block, or ConfigError naming why it cannot run as CAV traffic."""
    where = f"scenarios.{scenario.name}"
    if scenario.sumo is None or scenario.sumo.cavs is None:
        raise ConfigError(f"{where}: CAV traffic needs a sumo block with cavs")
    learner = "none" if controller == SIMPLA else check_controller(controller)
    if learner == "oracle":
        raise ConfigError(
            f"{where}: CAV traffic runs mpc, mpc+q, mpc+nn, sumo:<model> or simpla, "
            f"not {controller!r}"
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
        self.learner = "none" if controller == SIMPLA else check_controller(controller)
        self.baseline = sumo_model(controller) if is_baseline(controller) else None
        """SUMO's car-following model of a ``sumo:<model>`` baseline: every CAV of that model
        (vType :func:`~perl_sumo.sim.sumo.baselines.vtype_id`), no manager, no MPC."""
        self.dt_s = dt = scenario.dt_s
        self.model = VehicleModel(dt, scenario.mpc.model)
        assert scenario.sumo is not None  # (checked)
        lookahead = max(cfg.catchup_dist_m, scenario.sumo.lookahead_m)
        draw = CavDraw(cfg, cav_rng(seed))
        self.simpla: SimplaPlatoons | None = None  # (it tags departures inside SUMO's step)
        if controller == SIMPLA:
            self.fleet = CavFleet(backend, draw, lookahead, ORIGINAL, True)
            self.simpla = SimplaPlatoons(Simpla(self.fleet.update), backend)
        elif self.baseline is None:
            self.fleet = CavFleet(backend, draw, lookahead)
        else:
            self.fleet = CavFleet(backend, draw, lookahead, vtype_id(self.baseline), True)
        rule, d_min = scenario.spacing_rule, scenario.mpc.limits.d_min_m
        self.manager = PlatoonManager(cfg, dt, lambda v: float(rule.offsets_m(1, v)[0]), d_min)
        noise, learn = np.random.SeedSequence(seed).spawn(2)
        self._noise_seq, self._learn_seq = noise, learn
        bare = dataclasses.replace(
            scenario.sumo, leader="", followers=(), follower_prefix="", follower_vtype=""
        )
        self._one = dataclasses.replace(scenario, followers=1, vehicles=(), sumo=bare)
        self._commanded: set[str] = set()  # the CAVs commanded at the last step
        self._nan_ahead: dict[tuple[int, int], np.ndarray] = {}  # (_no_cut_in)
        self.vehicles: dict[str, VehicleControl] = {}
        self.mpcs = PlatoonMPCs(scenario, dt, self.model.gain)
        """Every platoon's MPC (:mod:`~perl_sumo.experiments.cav_platoons`)."""
        self.log = CavStepLog()
        self.offset: dict[str, float] = {}
        """Each platoon member's position offset [m]: ``p = odometer + offset``."""
        self.home: dict[str, str] = {}
        """The platoon each member's offset is in."""
        self.counts = dict.fromkeys(
            (
                "cav_collisions",
                "near_miss_steps",
                "controlled_steps",
                "mpc_fallbacks",
                "speed_capped_steps",
            ),
            0,
        )
        self.sizes: list[int] = []
        self.max_size = 0
        self.collided: set[str] = set()
        """The CAVs that were in a collision (``cav_collisions`` counts the collisions)."""
        self._colliding: set[tuple[str, str]] = set()  # the pairs SUMO reported last step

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
        if self.simpla is None:  # (simpla's are tagged inside SUMO's step)
            fleet.update()
        readings = fleet.read()
        self.count_collisions()
        if self.simpla is not None:  # SUMO and simpla drive and platoon the CAVs
            roles, sizes = self.simpla.step(time_s, readings)
            self.sizes += sizes
            self.max_size = max([self.max_size, *sizes])
            self.log.add(time_s, readings, roles, {}, {}, {})
            return
        if self.baseline is not None:  # SUMO drives every CAV with the baseline's model
            self.log.add(time_s, readings, self.manager, {}, {}, {})
            return
        seen = {vid: r.seen for vid, r in readings.items()}
        targets = manager.lane_targets(seen)
        free = fleet.target_gaps_free(targets, manager.claims) if targets else {}
        manager.update(time_s, seen, free)
        self._fix_offsets(readings)
        logged: dict[str, tuple[float, float, float]] = {}
        views = [
            self._view(time_s, pid, members, readings) for pid, members in manager.platoons.items()
        ]
        refs = self.mpcs.references([(view.control, view.members, view.state) for view in views])
        applied = [
            self._control(time_s, view, ref, lead_p)
            for view, (ref, lead_p) in zip(views, refs, strict=True)
        ]
        commands = self._commands(views, applied, logged)
        self.mpcs.keep(set(manager.platoons))
        role_of = {vid: manager.role(vid) for vid in readings}  # (once: the modes and the log)
        vehicles, merging = self.vehicles, manager.side.merging
        for vid, role in role_of.items():
            if role not in ("follower", "joining") and vid in vehicles:
                vehicles[vid].pending = None  # no transition to learn from
        fleet.set_modes(
            (vid, "merging" if vid in merging else MODE_OF.get(role, role))
            for vid, role in role_of.items()
        )
        fleet.command(commands)
        fleet.command(manager.side.speeds(seen))  # side joiners: SUMO's safe speed checks on
        fleet.change_lanes(manager.lane_commands)
        self._commanded = {vid for vid, _ in commands}
        accelerations = {vid: vehicles[vid].a_mps2 for vid in logged}
        self.log.add(
            time_s,
            readings,
            FixedRoles(manager.claims, role_of),
            self.offset,
            accelerations,
            logged,
        )

    def count_collisions(self) -> None:
        """Count the new collisions of SUMO's last step that have a CAV in them
        (``cav_collisions``) and keep their CAVs (:attr:`collided`). SUMO reports a pair at
        every step its vehicles overlap; its collision output (and this count) has the pair
        once, when they meet."""
        now = set(self.fleet.collisions())
        for pair in sorted(now - self._colliding):
            self.counts["cav_collisions"] += 1
            self.collided.update(v for v in pair if v in self.fleet.mode)
        self._colliding = now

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

    def _view(
        self, time_s: float, pid: str, members: list[str], readings: dict[str, CavReading]
    ) -> PlatoonView:
        """Platoon ``pid`` as its MPC and learners see it this step (its followers' own parts
        made the first time they are controlled)."""
        offset = self.offset
        followers = members[1:]
        rows = [readings[x] for x in members]
        own = [self._vehicle(x) for x in followers]
        commanded = self._commanded
        for vid, o, r in zip(followers, own, rows[1:], strict=True):
            if vid not in commanded:  # newly controlled: SUMO's acceleration
                o.a_mps2, o.pending = r.a_mps2, None
        pva = np.array(  # (3, 1 + I): p, v, a of the leader and the followers
            [
                [r.odometer_m + offset[x] for x, r in zip(members, rows, strict=True)],
                [r.seen.speed_mps for r in rows],
                [rows[0].a_mps2] + [o.a_mps2 for o in own],
            ]
        )
        p, v, a = pva
        control = self.mpcs.take(
            pid, members, self.manager.joining, p, v, a, self.manager.side.opening
        )
        ahead, cut_in = self._ahead(followers, members, p, readings)
        state = PlatoonState(time_s, pva[:, 0].copy(), p[1:], v[1:], a[1:], ahead)
        return PlatoonView(members, rows, own, pva, control, state, cut_in)

    def _control(
        self, time_s: float, platoon: PlatoonView, ref: np.ndarray, lead_p: np.ndarray
    ) -> tuple[np.ndarray, list[tuple[float, float]]]:
        """The MPC step of ``platoon`` from its references ``ref`` and its leader's predicted
        positions ``lead_p``, each follower's learner and actuation error: the commands its
        followers' actuators apply [m/s] and their (u_mpc, u_cmd) [m/s]."""
        members, _, own, pva, control, state, cut_in = platoon
        n = len(members) - 1
        p, v, a = pva
        leader = state.leader
        N = control.mpc.N
        ahead_p = predict_ahead(state, self.dt_s, N) if cut_in else self._no_cut_in(N, n)
        step = control.mpc.step(pva[:, 1:].reshape(-1), ref, lead_p, ahead_p)
        self.counts["mpc_fallbacks"] += step.status == FALLBACK
        sent, u_applied = [], np.empty(n)  # each follower's (u_mpc, u_cmd), applied [m/s]
        for i, o in enumerate(own):  # its own learner and actuation error
            j = slice(i + 1, i + 2)
            view = PlatoonState(time_s, leader, p[j], v[j], a[j])
            if o.pending is not None:
                before, u_mpc, u_cmd = o.pending
                o.residual.observe(before, u_mpc, u_cmd, view)
            u_mpc = step.u[i : i + 1]
            u_cmd = o.residual.command(u_mpc, view)
            u_applied[i] = o.actuator.apply(u_cmd, time_s)[0]
            o.pending = (view, u_mpc, u_cmd)
            sent.append((float(u_mpc[0]), float(u_cmd[0])))
        self.counts["controlled_steps"] += n
        self.sizes.append(len(members))
        self.max_size = max(self.max_size, len(members))
        return u_applied, sent

    def _commands(
        self,
        platoons: list[PlatoonView],
        applied: list[tuple[np.ndarray, list[tuple[float, float]]]],
        logged: dict[str, tuple[float, float, float]],
    ) -> list[tuple[str, float]]:
        """Every follower's speed command for the coming step: the lag model's speed under the
        command its actuator applies (``applied``: :meth:`_control`'s of each of ``platoons``),
        one step of it for all followers at once, capped at what its lane allows; its lag
        acceleration kept, its commands into ``logged`` (MPC, sent, applied) [m/s]."""
        if not platoons:
            return []
        p, v, a = np.concatenate([platoon.pva[:, 1:] for platoon in platoons], axis=1)
        u = np.concatenate([u for u, _ in applied])
        _, v_next, a_next = self.model.step(p, v, a, u)
        speeds, accelerations, u_applied = v_next.tolist(), a_next.tolist(), u.tolist()
        out, counts, k = [], self.counts, 0
        for platoon, (_, sent) in zip(platoons, applied, strict=True):
            joining = platoon.control.key[1]
            followers = zip(platoon.members[1:], platoon.own, platoon.rows[1:], sent, strict=True)
            for vid, o, r, commands in followers:
                o.a_mps2 = accelerations[k]
                speed = max(speeds[k], 0.0)
                allowed = r.allowed_mps
                if vid in joining:  # a joiner may catch up (simpla's catch-up speed factor)
                    allowed += CATCH_UP_MPS
                if speed > allowed:  # no CAV faster than its lane allows (counted)
                    speed = allowed
                    counts["speed_capped_steps"] += 1
                out.append((vid, speed))
                logged[vid] = (*commands, u_applied[k])
                counts["near_miss_steps"] += r.seen.gap_m < NEAR_MISS_GAP_M
                k += 1
        return out

    def _ahead(
        self, followers: list[str], members: list[str], p: np.ndarray, readings: dict
    ) -> tuple[np.ndarray, bool]:
        """Rows [p front, v, a] of foreign vehicles directly ahead of a follower (NaN: its
        predecessor is ahead), and whether there is one."""
        rows = np.full((len(followers), 3), np.nan)
        found = False
        for i, vid in enumerate(followers):
            seen = readings[vid].seen
            if seen.ahead and seen.ahead != members[i] and math.isfinite(seen.gap_m):
                v, a, length = self.fleet.front(seen.ahead)
                rows[i] = (p[i + 1] + seen.gap_m + length, v, a)
                found = True
        return rows, found

    def _no_cut_in(self, horizon: int, n: int) -> np.ndarray:
        """:func:`~perl_sumo.control.reference.predict_ahead` of no cut-in: NaN (N, I), made
        once per size (read only)."""
        nan = self._nan_ahead.get((horizon, n))
        if nan is None:
            nan = self._nan_ahead[(horizon, n)] = np.full((horizon, n), np.nan)
            nan.flags.writeable = False
        return nan

    # ------------------------------------------------------------------ results

    def tables(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The step log and the events."""
        return self.log.tables(self.events)

    def metrics(self) -> dict[str, float]:
        fleet = self.fleet
        drawn = fleet.draw.drawn
        formed = sum(e.kind in ("form", "split") and bool(e.platoon) for e in self.events)
        return {
            "cavs": float(len(self.vehicles_seen)),
            "departed": float(fleet.departed),
            "drawn_share": len(fleet.drawn_ids) / drawn if drawn else 0.0,
            **{k: float(v) for k, v in self.counts.items()},
            "cav_collided_vehicles": float(len(self.collided)),
            "mpc_built": float(self.mpcs.built),
            "platoons_formed": float(formed),
            "mean_platoon_size": float(np.mean(self.sizes)) if self.sizes else 0.0,
            "max_platoon_size": float(self.max_size),
        }

    @property
    def events(self) -> list[Event]:
        """The manoeuvres so far (the manager's, or simpla's)."""
        return (self.simpla or self.manager).events

    @property
    def vehicles_seen(self) -> set[str]:
        """The CAVs logged so far."""
        return self.log.vehicles
