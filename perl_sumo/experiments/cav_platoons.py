"""Each CAV platoon's centralised MPC in CAV traffic (:mod:`perl_sumo.experiments.cav_traffic`):
chosen for its members, pooled, and its references with a joiner's catch-up.

A platoon keeps its MPC while its members and joiners stay the same; when they change it takes
another from the pool (by number of followers and spacing bound), reset at the measured state:
building an MPC costs milliseconds, resetting one does not (and the MPCs of one size and bound
share one QP, its matrices built once: most of a build). While a member joins, the MPC's
``d_max_m`` is raised to the platoon's widest spacing (in steps of :data:`D_MAX_STEP_M`) and
the joiner's desired spacing over the horizon is its spacing now closing at
:data:`CATCH_UP_MPS` to the spacing policy's (its speed reference the leader's plus that).
A follower opening the gap for a middle join (:mod:`~perl_sumo.platoons.joins`) has its desired
spacing raised by the gap it opens, growing at :data:`~perl_sumo.platoons.joins.OPEN_MPS` from
its spacing now (its speed reference the leader's less that), and ``d_max_m`` raised to hold it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from perl_sumo.control.mpc import PlatoonMPC
from perl_sumo.control.qp import PlatoonQP
from perl_sumo.control.reference import constant_acceleration, followers_behind
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.platoons.joins import OPEN_MPS
from perl_sumo.scenario.schema import Scenario

CATCH_UP_MPS = 2.0
"""How fast a joiner's desired spacing closes to the platoon's [m/s]."""
D_MAX_STEP_M = 10.0
"""A joining platoon's raised ``d_max_m`` is a multiple of this, so that MPCs are reused [m]."""

NOBODY: frozenset[str] = frozenset()
"""No joiner (the usual step: no frozenset built)."""


@dataclass
class PlatoonControl:
    """One platoon's MPC for its current members (rebuilt when they or its joiners change)."""

    key: tuple[tuple[str, ...], frozenset[str], tuple[tuple[str, float], ...]]
    """Its members, leader first, its joiners, and its followers opening a gap with the extra
    spacing they open [m]."""
    mpc: PlatoonMPC
    bucket: tuple[int, float]
    """The MPC's followers and ``d_max_m`` [m] (its key in :attr:`PlatoonMPCs.pool`)."""
    joiners: list[int] = field(init=False)
    """The joiners' indices among the followers (0: the first)."""
    openers: list[int] = field(init=False)
    """The indices of the followers opening a gap (not joining themselves)."""
    gaps: np.ndarray = field(init=False)
    """The extra spacing each of :attr:`openers` opens [m]."""

    def __post_init__(self) -> None:
        followers, joining, extra = self.key[0][1:], self.key[1], dict(self.key[2])
        self.joiners = [i for i, x in enumerate(followers) if x in joining]
        self.openers = [i for i, x in enumerate(followers) if x in extra and x not in joining]
        self.gaps = np.array([extra[followers[i]] for i in self.openers])


class PlatoonMPCs:
    """The MPCs of every platoon of a run (module doc).

    Parameters
    ----------
    scenario
        The MPC's settings and the spacing policy.
    dt_s
        The step [s].
    gain
        The MPC's lag model's ``g`` (to reset an MPC at the measured state).
    """

    def __init__(self, scenario: Scenario, dt_s: float, gain: float):
        self.scenario = scenario
        self.rule = scenario.spacing_rule  # (a property that builds it: once)
        self.dt_s = dt_s
        self.gain = gain
        self.platoons: dict[str, PlatoonControl] = {}
        """Platoon id -> its MPC for its current members."""
        self.pool: dict[tuple[int, float], list[PlatoonMPC]] = {}
        """Idle MPCs by their number of followers and ``d_max_m``."""
        self.built = 0
        """MPCs built so far (the others were reused)."""
        self._qps: dict[tuple[int, float], PlatoonQP] = {}  # each bucket's QP, shared by its MPCs
        self._t = dt_s * np.arange(1, scenario.mpc.horizon + 1)
        self._t2 = self._t * self._t
        self._offsets: dict[int, np.ndarray] = {}  # a constant policy's (N, I) offsets by I
        self._spacings: dict[int, np.ndarray] = {}  # and its (I,) spacings

    def keep(self, live: set[str]) -> None:
        """Release the MPCs of platoons not in ``live`` into the pool."""
        for pid in [pid for pid in self.platoons if pid not in live]:
            self.release(self.platoons.pop(pid))

    def take(
        self,
        pid: str,
        members: list[str],
        joining_now: set[str],
        p: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
        opening: Mapping[str, float] | None = None,
    ) -> PlatoonControl:
        """The platoon's MPC, chosen again (and reset at the measured state) when its members
        or joiners changed: one of :attr:`pool` for its size and spacing bound (``d_max_m``
        raised to the widest spacing while someone of ``joining_now`` joins, in steps of
        :data:`D_MAX_STEP_M`; and to hold the gaps of ``opening``: follower -> the extra
        spacing it opens [m]), built when none is free."""
        joining = frozenset(x for x in members[1:] if x in joining_now) if joining_now else NOBODY
        opens = tuple((x, opening[x]) for x in members[1:] if x in opening) if opening else ()
        key = (tuple(members), joining, opens)
        control = self.platoons.get(pid)
        if control is not None and control.key == key:
            return control
        if control is not None:
            self.release(control)
        n, limits = len(members) - 1, self.scenario.mpc.limits
        d_max = limits.d_max_m
        if joining or opens:
            widest = float(np.max(p[:-1] - p[1:]))
            if opens:  # the policy's spacing plus the gap opened, and a step to spare
                desired = self._desired(n, float(v[0]))
                extra = dict(opens)
                wider = [desired[i] + extra[x] for i, x in enumerate(members[1:]) if x in extra]
                widest = max(widest, *wider) + D_MAX_STEP_M
            d_max = max(d_max, D_MAX_STEP_M * math.ceil(widest / D_MAX_STEP_M + 1e-9))
        idle = self.pool.setdefault((n, d_max), [])
        if idle:
            mpc = idle.pop()
        else:
            cfg = self.scenario.mpc
            if d_max != limits.d_max_m:
                cfg = dataclasses.replace(cfg, limits=dataclasses.replace(limits, d_max_m=d_max))
            shared = self._qps.get((n, d_max))
            mpc = PlatoonMPC(cfg, self.dt_s, n, cutin_rows=True, qp=shared)
            self._qps.setdefault((n, d_max), mpc.qp)
            self.built += 1
        mpc.reset(v[1:] + a[1:] / self.gain)
        control = PlatoonControl(key, mpc, (n, d_max))
        self.platoons[pid] = control
        return control

    def release(self, control: PlatoonControl) -> None:
        """``control``'s MPC back into :attr:`pool`."""
        self.pool.setdefault(control.bucket, []).append(control.mpc)

    def references(
        self, batch: list[tuple[PlatoonControl, list[str], PlatoonState]]
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each platoon's X*_{k+1..k+N} (N, 3I) from its leader's state at constant acceleration,
        and its leader's positions (N,), for the (control, members, state) of every platoon of
        ``batch`` at once (one array operation per platoon size, not per platoon); a joiner's
        desired spacing is its spacing now, closing at :data:`CATCH_UP_MPS` to the policy's, an
        opening follower's its spacing now, growing at
        :data:`~perl_sumo.platoons.joins.OPEN_MPS` to the policy's plus its gap (module doc)."""
        if not batch:
            return []
        t = self._t
        lead = np.array([state.leader for _, _, state in batch])  # (M, 3)
        p0, v0, a0 = lead[:, 0:1], lead[:, 1:2], lead[:, 2:3]
        lp, lv = p0 + v0 * t + 0.5 * a0 * self._t2, v0 + a0 * t  # (M, N)
        la = np.repeat(a0, t.size, axis=1)
        stops = (a0[:, 0] < 0.0) & (v0[:, 0] + a0[:, 0] * t[-1] < 0.0)
        for m in np.flatnonzero(stops).tolist():  # it stops within the horizon
            p, v, a = lead[m, :, None]
            lp[m], lv[m], la[m] = (x[:, 0] for x in constant_acceleration(p, v, a, t))
        out: list = [None] * len(batch)
        plain: dict[int, list[int]] = {}  # the platoons without joiners or openers, by size
        for m, (control, members, state) in enumerate(batch):
            if control.key[1] or control.key[2]:
                out[m] = self._adjusted(control, members, state, lp[m], lv[m], la[m]), lp[m]
            else:
                plain.setdefault(len(members) - 1, []).append(m)
        for n, at in plain.items():
            ref = followers_behind(self.rule, n, lp[at], lv[at], la[at])  # (len(at), N, 3n)
            for j, m in enumerate(at):
                out[m] = ref[j], lp[m]
        return out

    def _policy(self, n: int, lv: np.ndarray) -> np.ndarray:
        """The spacing policy's offsets (..., N, n) at the leader's speeds ``lv`` (..., N) (a
        constant policy's (N, n) for any speeds, made once per size)."""
        if not self.rule.constant:
            return self.rule.offsets_m(n, lv)
        offsets = self._offsets.get(n)
        if offsets is None:
            offsets = self._offsets[n] = self.rule.offsets_m(n, np.zeros(self._t.size))
        return offsets

    def _desired(self, n: int, v0: float) -> np.ndarray:
        """The policy's spacings (n,) of followers 1..n at the leader's speed ``v0`` (a constant
        policy's made once per size)."""
        if not self.rule.constant:
            return np.diff(self.rule.offsets_m(n, v0), prepend=0.0)
        desired = self._spacings.get(n)
        if desired is None:
            desired = self._spacings[n] = np.diff(self.rule.offsets_m(n, 0.0), prepend=0.0)
        return desired

    def _adjusted(
        self,
        control: PlatoonControl,
        members: list[str],
        state: PlatoonState,
        lp: np.ndarray,
        lv: np.ndarray,
        la: np.ndarray,
    ) -> np.ndarray:
        """:meth:`references`' X* of a platoon with a joiner or an opening follower."""
        N, n, t = control.mpc.N, len(members) - 1, self._t[:, None]
        more, faster = np.zeros((N, n)), np.zeros((N, n))
        gap = state.spacing - self._desired(n, float(state.leader[1]))  # beyond the policy's
        if control.joiners:  # closing at CATCH_UP_MPS
            left = gap[control.joiners] - CATCH_UP_MPS * t
            more[:, control.joiners] = np.maximum(left, 0.0)
            faster[:, control.joiners] = np.where(left > 0.0, CATCH_UP_MPS, 0.0)
        if control.openers:  # the gap it opens, growing from its spacing now
            wide = np.maximum(gap[control.openers], 0.0) + OPEN_MPS * t
            more[:, control.openers] = np.minimum(wide, control.gaps)
            faster[:, control.openers] = np.where(wide < control.gaps, -OPEN_MPS, 0.0)
        extra, closing = np.cumsum(more, axis=1), np.cumsum(faster, axis=1)
        ref = np.empty((N, 3 * n))
        np.subtract(lp[:, None], self._policy(n, lv), out=ref[:, :n])
        ref[:, :n] -= extra
        np.add(lv[:, None], closing, out=ref[:, n : 2 * n])
        ref[:, 2 * n :] = la[:, None]
        return ref
