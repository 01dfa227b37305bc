"""The spacing policy: the desired spacing of each follower (its configuration block:
``settings.SpacingPolicy``).

``constant`` (the paper's): every follower keeps ``spacing_m`` (front to front) to its
predecessor. ``time_gap``: the desired front-to-front spacing is ``s0 + L + h v`` with the
standstill gap ``s0_m``, the time gap ``time_gap_s`` and the predecessor's length ``L``; which
speed ``v`` is meant depends on the user: the MPC's references use the leader's reference speed
(:mod:`perl_sumo.control.reference`), the metrics the follower's measured speed
(:mod:`perl_sumo.analysis.spacing`), the SUMO baselines the leader's cruising speed
(:mod:`perl_sumo.sim.sumo.baselines`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from perl_sumo.errors import show

KINDS = ("constant", "time_gap")
"""The spacing policies."""


def check_policy(kind: str, s0_m: float, time_gap_s: float) -> None:
    """ValueError naming the first bad value of a spacing policy."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}; got {show(kind)}")
    if not s0_m >= 0:
        raise ValueError(f"s0_m must be >= 0, got {s0_m}")
    if not time_gap_s > 0:
        raise ValueError(f"time_gap_s must be > 0, got {time_gap_s}")


SUMO_MIN_GAP_M = 2.5
"""SUMO's default ``minGap`` (a vType's standstill gap) [m]."""


@dataclass(frozen=True)
class SpacingRule:
    """A spacing policy with everything its desired spacing needs: the one object the MPC's
    references, the SUMO baselines' vType parameters, the scenario's checks and the policy
    metrics ask (built by ``SpacingPolicy.rule``, or by hand, e.g. to score a run against any
    policy).

    The desired front-to-front spacing of follower i to its predecessor at speed v is
    ``spacing_m`` (constant) or ``s0 + L_{i-1} + h v`` (time gap) with ``L_{i-1}`` the
    predecessor's length: :meth:`desired_m`. Follower i's distance behind the leader when the
    platoon drives at the leader's speed is the sum of the desired spacings ahead of it:
    :meth:`offsets_m`.
    """

    kind: str
    """``constant`` or ``time_gap``."""
    spacing_m: float
    """``constant``: the front-to-front spacing [m]."""
    s0_m: float = 2.5
    """``time_gap``: standstill gap, bumper to bumper [m]."""
    time_gap_s: float = 1.0
    """``time_gap``: time gap h [s]."""
    vehicle_length_m: float = 5.0
    """The length of every vehicle without one in ``lengths_m`` [m]."""
    lengths_m: tuple[float, ...] = ()
    """Each platoon vehicle's length, leader first (empty: every vehicle ``vehicle_length_m``)
    [m]."""

    def __post_init__(self) -> None:
        check_policy(self.kind, self.s0_m, self.time_gap_s)
        if not self.vehicle_length_m > 0:
            raise ValueError(f"vehicle_length_m must be > 0, got {self.vehicle_length_m}")
        if not all(length > 0 for length in self.lengths_m):
            raise ValueError(f"lengths_m must be > 0, got {show(self.lengths_m)}")

    @property
    def constant(self) -> bool:
        """Whether the desired spacing is ``spacing_m`` at every speed."""
        return self.kind == "constant"

    def with_kind(self, kind: str) -> SpacingRule:
        """The same rule under policy ``kind`` (to score a run against both policies)."""
        return dataclasses.replace(self, kind=kind)

    def predecessor_lengths_m(self, n: int) -> np.ndarray:
        """The length of each of followers 1..n's predecessor (the leader's first) [m], (n,)."""
        if not self.lengths_m:
            return np.full(n, self.vehicle_length_m)
        if len(self.lengths_m) < n:
            raise ValueError(f"lengths_m gives {len(self.lengths_m)} vehicles, {n + 1} needed")
        return np.asarray(self.lengths_m[:n], dtype=float)

    def desired_m(
        self, speed_mps: float | np.ndarray, predecessor_length_m: float | np.ndarray | None = None
    ) -> np.ndarray:
        """The desired front-to-front spacing [m] at ``speed_mps`` behind a predecessor of
        ``predecessor_length_m`` (default: the leader's, :meth:`predecessor_lengths_m`'s
        first): ``spacing_m``, or ``s0 + L + h v``; broadcast over both."""
        v = np.asarray(speed_mps, dtype=float)
        if self.constant:
            return self.spacing_m + 0.0 * v
        if predecessor_length_m is None:
            predecessor_length_m = self.predecessor_lengths_m(1)[0]
        return self.s0_m + np.asarray(predecessor_length_m, dtype=float) + self.time_gap_s * v

    def offsets_m(self, n: int, leader_speed_mps: float | np.ndarray) -> np.ndarray:
        """Followers 1..n's distances behind the leader [m] when every vehicle drives at
        ``leader_speed_mps`` (shape ``(...,)``): shape ``(..., n)``, follower i's the sum of
        the desired spacings of followers 1..i."""
        i = np.arange(1, n + 1)
        v = np.asarray(leader_speed_mps, dtype=float)[..., None]
        if self.constant:
            return self.spacing_m * i + 0.0 * v
        standstill = np.cumsum(self.s0_m + self.predecessor_lengths_m(n))
        return standstill + i * self.time_gap_s * v
