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
from dataclasses import dataclass

import numpy as np

from perl_sumo.control.mpc import PlatoonMPC
from perl_sumo.control.qp import PlatoonQP
from perl_sumo.control.reference import constant_acceleration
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
                desired = np.diff(self.rule.offsets_m(n, float(v[0])), prepend=0.0)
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

    def reference(
        self, control: PlatoonControl, members: list[str], state: PlatoonState
    ) -> tuple[np.ndarray, np.ndarray]:
        """X*_{k+1..k+N} (N, 3I) from the leader's state at constant acceleration, and its
        positions (N,); a joiner's desired spacing is its spacing now, closing at
        :data:`CATCH_UP_MPS` to the policy's, an opening follower's its spacing now, growing at
        :data:`~perl_sumo.platoons.joins.OPEN_MPS` to the policy's plus its gap (module
        doc)."""
        N, n = control.mpc.N, len(members) - 1
        t = self._t
        p0, v0, a0 = state.leader.tolist()
        if a0 < 0.0 and v0 + a0 * t[-1] < 0.0:  # it stops within the horizon
            lead = state.leader[:, None]
            lp, lv, la = constant_acceleration(lead[0], lead[1], lead[2], t)
            lp, lv, la = lp[:, 0], lv[:, 0], la[:, 0]
        else:
            lp, lv, la = p0 + v0 * t + 0.5 * a0 * self._t2, v0 + a0 * t, np.full(N, a0)
        rule = self.rule
        if rule.constant:
            offsets = self._offsets.get(n)
            if offsets is None:
                offsets = self._offsets[n] = rule.offsets_m(n, lv)
        else:
            offsets = rule.offsets_m(n, lv)  # (N, I)
        extra: np.ndarray | float = 0.0  # (no joiner: nothing added, elementwise as zeros)
        closing: np.ndarray | float = 0.0
        adjusted = bool(control.key[1] or control.key[2])
        if adjusted:
            more, faster = np.zeros((N, n)), np.zeros((N, n))
            desired = np.diff(rule.offsets_m(n, float(v0)), prepend=0.0)
            spacing, opens = state.spacing, dict(control.key[2])
            for i, vid in enumerate(members[1:]):
                if vid in control.key[1]:
                    left = spacing[i] - desired[i] - CATCH_UP_MPS * t
                    more[:, i] = np.maximum(left, 0.0)
                    faster[:, i] = np.where(left > 0.0, CATCH_UP_MPS, 0.0)
                elif vid in opens:  # the gap it opens, growing from its spacing now
                    wide = max(spacing[i] - desired[i], 0.0) + OPEN_MPS * t
                    more[:, i] = np.minimum(wide, opens[vid])
                    faster[:, i] = np.where(wide < opens[vid], -OPEN_MPS, 0.0)
            extra, closing = np.cumsum(more, axis=1), np.cumsum(faster, axis=1)
        ref = np.empty((N, 3 * n))  # (each block written in place: a few small arrays less)
        np.subtract(lp[:, None], offsets, out=ref[:, :n])
        if adjusted:
            ref[:, :n] -= extra  # (p - offsets - extra; none without joiners or openers)
        np.add(lv[:, None], closing, out=ref[:, n : 2 * n])  # (lv * 1 + closing)
        ref[:, 2 * n :] = la[:, None]
        return ref, lp
