"""The desired spacing of a spacing policy (its configuration block: ``settings.SpacingPolicy``).

``constant`` (the paper's): every follower keeps ``spacing_m`` (front to front) to its
predecessor. ``time_gap``: the desired front-to-front spacing is ``s0 + L + h v`` with the
standstill gap ``s0_m``, the time gap ``time_gap_s`` and the vehicle length ``L``
(``vehicle_length_m``); which speed ``v`` is meant depends on the user: the MPC's references use
the predecessor's reference speed (:mod:`perl_sumo.control.reference`), the metrics the
follower's measured speed (:mod:`perl_sumo.analysis.spacing`).
"""

from __future__ import annotations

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


@dataclass(frozen=True)
class SpacingRule:
    """A spacing policy with everything its desired spacing needs (not a configuration block:
    built by ``SpacingPolicy.rule`` or by hand, e.g. to score a run against any policy)."""

    kind: str
    """``constant`` or ``time_gap``."""
    spacing_m: float
    """``constant``: the front-to-front spacing [m]."""
    s0_m: float = 2.5
    """``time_gap``: standstill gap, bumper to bumper [m]."""
    time_gap_s: float = 1.0
    """``time_gap``: time gap h [s]."""
    vehicle_length_m: float = 5.0
    """``time_gap``: the predecessor's length L [m]."""

    def __post_init__(self) -> None:
        check_policy(self.kind, self.s0_m, self.time_gap_s)
        if not self.vehicle_length_m > 0:
            raise ValueError(f"vehicle_length_m must be > 0, got {self.vehicle_length_m}")

    @property
    def constant(self) -> bool:
        """Whether the desired spacing is ``spacing_m`` at every speed."""
        return self.kind == "constant"

    def desired_m(self, speed_mps: float | np.ndarray) -> float | np.ndarray:
        """The desired front-to-front spacing at ``speed_mps`` [m]: ``spacing_m``, or
        ``s0 + L + h v``."""
        if self.constant:
            return self.spacing_m + 0.0 * np.asarray(speed_mps, dtype=float)
        return self.s0_m + self.vehicle_length_m + self.time_gap_s * np.asarray(speed_mps, float)
