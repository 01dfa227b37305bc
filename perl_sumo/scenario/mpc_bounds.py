"""The MPC's per-follower bounds on a plant with vehicle limits: acceleration from the vehicles,
and a braking margin on the spacing.

The paper's constraints (20)-(22) are one set of bounds for every follower (``mpc.limits``). On
a plant that bounds each vehicle's acceleration (``vehicle_limits.enabled``, e.g. the corridor
scenarios) the MPC must plan within what each vehicle can do, and keep a spacing it can hold
when its predecessor brakes as hard as it physically can. :func:`mpc_bounds` gives, per
follower i (its own limits in a heterogeneous platoon, ``vehicles``):

* **Acceleration** (per key, unless the user set it: a value other than its default in
  ``mpc.limits``): ``a_max_mps2`` = the vehicle's ``a_max_mps2`` (SUMO ``accel``), ``a_min_mps2``
  (the hard QP's strongest braking) = -``decel_mps2`` (SUMO ``decel``, comfortable), and
  ``a_emergency_mps2`` (the soft QP's) = -``emergency_decel_mps2`` (SUMO ``emergencyDecel``).
  A value the user set is kept within the vehicle's physics: never above its ``a_max_mps2``,
  never below minus its ``emergency_decel_mps2`` (the plant could not follow such a plan).
* **Braking margin** (``mpc.limits.braking_margin``, on by default; it needs the limits): the
  lower spacing bound of follower i at horizon step n is ``d_min + m_i(v)`` instead of the
  paper's ``d_min`` (20), with ``v`` the follower's reference speed at that step (the leader's,
  reference or prediction) and

      m_i(v) = v t_r + v^2 / 2 * max(0, 1/b_i - 1/b_{i-1})

  where b_i is follower i's emergency deceleration, b_{i-1} its predecessor's (the leader's is
  ``vehicle_limits.emergency_decel_mps2``) and t_r = dt (1 + sensing delay + uplink and
  downlink delays, in steps) the time before the follower's braking answers what it sees.
  Derivation: at equal speeds v, if the predecessor brakes at b_{i-1} from now it stops within
  v^2 / (2 b_{i-1}); the follower, braking at b_i after t_r, within v t_r + v^2 / (2 b_i); the
  spacing stays at least d_min when it starts at d_min plus the difference, m_i(v). (With a
  scripted leader the MPC foresees its braking over the horizon, and it commands every
  follower at once; the v t_r term is then a cushion for what it does not foresee: the
  actuation error, the noise and the delays. Measured on the ``hard-braking`` scenario with
  the quadratic error, M+Q's least spacing over seeds 0-4 is 13.2 m with the paper's bounds,
  13.7 m with the vehicles' bounds but no v t_r term, and 15.4 m with it.)
  The bound is on the reference (data, not a decision variable), so the rows and the QP's
  structure are the paper's; only their bounds move, as the first follower's already do with
  the leader's position. Two safe fallbacks keep the QP sound: the bound never rises above
  the follower's reference spacing at that step (nor below ``d_min``): a spacing policy
  closer than the braking margin is held at its own spacing, as without the margin, rather
  than opened by emergency braking from a steady state; and where the bound exceeds ``d_max``
  the upper bound rises to it (lo > hi would leave no QP). A follower predicted faster than
  its predecessor is held by the spacing rows over the horizon themselves. Cut-in rows keep
  ``d_min`` (the intruder's braking is not known).

Where these bounds make the hard QP infeasible (a predecessor braking harder than the follower
can, or a spacing already below the margin), the MPC solves its soft QP, braking down to the
emergency deceleration: the step's status is ``soft`` (``fallback`` if that fails too), in the
step log (``solver_status``) and counted in the record (``soft_steps``, ``fallback_steps``).

With ``vehicle_limits`` off (the paper's ideal plant, every Table 1 scenario) there are no such
bounds: the MPC is the paper's, (20)-(22) exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perl_sumo.scenario.schema import Scenario
from perl_sumo.scenario.settings import Limits


@dataclass(frozen=True)
class FollowerBounds:
    """Per-follower bounds of the MPC's rows (I each, follower 1 first)."""

    a_min_mps2: np.ndarray
    """The hard QP's strongest braking (negative) [m/s^2]."""
    a_max_mps2: np.ndarray
    """Strongest acceleration [m/s^2]."""
    a_emergency_mps2: np.ndarray
    """The soft QP's strongest braking (negative) [m/s^2]."""
    reaction_s: float
    """t_r of the braking margin (0: none) [s]."""
    braking_s2pm: np.ndarray
    """max(0, 1/b_i - 1/b_{i-1}) / 2 of the braking margin [s^2/m]."""

    def margin_m(self, v_mps: np.ndarray, follower: np.ndarray) -> np.ndarray:
        """m_i(v) [m] at reference speeds ``v_mps`` of the followers ``follower`` (0-based
        indices, broadcast with ``v_mps``): v t_r + c_i v^2 (a speed below 0 counts as 0)."""
        return braking_margin(v_mps, self.braking_s2pm.take(follower), self.reaction_s)

    def as_record(self) -> dict[str, list[float] | float]:
        """The bounds as a run's record states them (``mpc_bounds``): lists, follower 1
        first."""
        return {
            "a_max_mps2": self.a_max_mps2.tolist(),
            "a_min_mps2": self.a_min_mps2.tolist(),
            "a_emergency_mps2": self.a_emergency_mps2.tolist(),
            "reaction_s": self.reaction_s,
            "braking_s2pm": self.braking_s2pm.tolist(),
        }

    @property
    def has_margin(self) -> bool:
        """Whether the spacing rows' lower bounds move with the reference speed."""
        return self.reaction_s > 0 or bool(np.any(self.braking_s2pm > 0))


def braking_margin(
    v_mps: np.ndarray,
    braking_s2pm: np.ndarray,
    reaction_s: float | np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """The braking margin v t_r + c v^2 [m] at speeds ``v_mps`` (below 0 counting as 0) with
    c = ``braking_s2pm`` and t_r = ``reaction_s`` (both broadcast with them); into ``out`` if
    given (the module docstring; :meth:`FollowerBounds.margin_m`)."""
    v = np.maximum(v_mps, 0.0)
    m = np.multiply(braking_s2pm, v, out=out)  # (in place from here: a step's hot path)
    m += reaction_s
    m *= v
    return m


def _delay_steps(scenario: Scenario) -> int:
    """The steps between a predecessor's braking and the follower's command answering it,
    beyond the command's own step: the sensing delay and both links' delays."""
    dt = scenario.dt_s
    up, down = scenario.comms.uplink, scenario.comms.downlink
    return scenario.sensing.delay_steps + up.delay(dt) + down.delay(dt)


def mpc_bounds(scenario: Scenario) -> FollowerBounds | None:
    """The MPC's per-follower bounds of ``scenario`` (the module docstring), or None when its
    plant has no vehicle limits: the paper's (20)-(22), one set for all."""
    if not scenario.vehicle_limits.enabled:
        return None
    lim, default = scenario.mpc.limits, Limits()
    each = scenario.follower_limits()

    def own(key: str, values: list[float]) -> np.ndarray:
        given = getattr(lim, key)
        return np.full(len(each), given) if given != getattr(default, key) else np.array(values)

    top = np.array([v.a_max_mps2 for v in each])
    floor = -np.array([v.emergency_decel_mps2 for v in each])  # physics: never planned beyond
    a_max = np.minimum(own("a_max_mps2", list(top)), top)
    a_min = np.maximum(own("a_min_mps2", [-v.decel_mps2 for v in each]), floor)
    a_em = np.minimum(np.maximum(own("a_emergency_mps2", list(floor)), floor), a_min)
    b = np.concatenate(([scenario.vehicle_limits.emergency_decel_mps2], -floor))
    reaction, c = 0.0, np.zeros(len(each))
    if lim.braking_margin:
        reaction = scenario.dt_s * (1 + _delay_steps(scenario))
        c = 0.5 * np.maximum(0.0, 1.0 / b[1:] - 1.0 / b[:-1])
    return FollowerBounds(a_min, a_max, a_em, reaction, c)
