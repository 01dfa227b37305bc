"""Centralised platoon MPC: each step's command from the QP of :mod:`perl_sumo.control.qp`.

Indexing (NOTES item 6): the cost weighs the predicted states X_{k+1..k+N} with Q and the
changes dU_{k..k+N-1} with q4; the constraints (20)-(22) hold on X_{k+1..k+N}. The spacing
constraint covers every follower, the first against the leader's predicted positions (NOTES
item 4). The applied command is U_{k-1} + dU*_{k|k} (NOTES item 5).

Each step, in order (:meth:`PlatoonMPC.step`):

1. the vectors: the step's QP (:class:`~perl_sumo.control.step_qp.StepQP`), its pieces built
   as the later steps ask for them;
2. the shortcut (``mpc.shortcut``, :mod:`perl_sumo.control.shortcut`): an exact minimiser
   without the solver, the unconstrained one (with DAQP) or the last active set moved a step
   (with OSQP);
3. the hard QP through the step's solver (``mpc.solver``, :mod:`perl_sumo.control.solvers`):
   DAQP on the condensed QP for small platoons (in z = dU - dU_unc, the changes less the
   unconstrained minimiser: :mod:`perl_sumo.control.daqp_solver`), OSQP on the
   ``formulation``'s QP for large ones;
   if the last step that needed the solver ended at the soft QP's own limits (a soft row
   violated, or braking held at the emergency deceleration: :meth:`QPRows.at_soft_limit`), it
   goes straight to 4 (the QP is likely infeasible again; steps the shortcut solved in between
   do not count). This is a hysteresis, not only a saving: the soft QP lets braking reach the
   emergency deceleration unpenalised, so a step that goes straight to it may brake beyond
   a_min (status ``soft``) where the hard QP would have been feasible (24 of the 199 soft steps
   of the corridor, affine, M, seed 0). Trying the hard QP first on every step was measured
   less safe: under a leader's emergency braking with 0.1 / 0.2 s link delays, the least
   spacing fell to 14.1 / 12.9 m (d_min 15 m) against 17.7 / 16.5 m with the hysteresis;
4. if the hard QP is infeasible: the soft QP (spacing, speed and cut-in rows relaxed by slacks
   s >= 0 with the exact penalty rho s + rho s^2, rho = ``slack_weight``; acceleration rows
   hard, braking allowed down to ``a_emergency_mps2``), by the shortcut, then the solver, solved
   to optimality (status ``soft`` when it leaves the hard QP: a soft row violated or braking
   beyond ``a_min_mps2``, :meth:`QPRows.leaves_hard`; else ``solved``);
5. if that fails too, or the data are not finite, the previous plan shifted by one step
   (status ``fallback``), and with no previous plan the previous command held.

Only converged solutions are used: no unconverged iterate is ever accepted.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from perl_sumo.control.qp import INF, PlatoonQP, choose_formulation  # noqa: F401 (re-exported)
from perl_sumo.control.shortcut import make_shortcut
from perl_sumo.control.solver import Solution
from perl_sumo.control.solvers import DAQP_MAX_VARIABLES, choose_solver, make_solver  # noqa: F401
from perl_sumo.control.step_qp import StepQP
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.mpc_bounds import FollowerBounds
from perl_sumo.scenario.settings import Dynamics, MPCConfig

SOLVED, SOFT, FALLBACK = "solved", "soft", "fallback"
"""The statuses of a step (:attr:`MPCStep.status`; ``soft``: the soft QP's solution leaves the
hard QP, :meth:`QPRows.leaves_hard`)."""


@dataclass(slots=True)
class MPCStep:
    """One MPC solve (made every step: not frozen, whose assignments are slower)."""

    u: np.ndarray
    """Speed command of each follower, U_{k-1} + dU*_{k|k} [m/s], shape ``(I,)``."""
    status: str
    """``solved``, ``soft`` or ``fallback``."""
    solve_time_s: float
    """Wall time of the whole step: QP vectors, shortcut, solves, command [s]."""
    qp_time_s: float = float("nan")
    """The solver's own reported time of the step's solve(s) [s] (0: the shortcut)."""
    iterations: int = 0
    """Solver iterations of the step (hard and soft QP together; 0: the shortcut)."""


@dataclass(frozen=True)
class RecordedQP:
    """One step's QP as the MPC met it (:class:`~perl_sumo.control.step_qp.StepQP`: its inputs,
    and its condensed vectors, Hessian ``qp.H`` and rows ``qp.A_dU`` of the MPC's
    :class:`~perl_sumo.control.qp.PlatoonQP`), with the MPC's answer."""

    step: StepQP
    """The step's QP: inputs (:meth:`StepQP.inputs`, ``u_prev``), condensed q, lo, hi,
    lo_soft."""
    status: str
    """The MPC's status of the step."""
    du: np.ndarray
    """The MPC's plan dU_{k..k+N-1} (its first I entries are the applied move) [m/s]."""
    solve_time_s: float
    """The MPC's wall time of the step, in the closed loop [s]."""
    cpu_time_s: float = float("nan")
    """The CPU time this thread spent in the step [s]: below ``solve_time_s`` by the time the
    process waited for a core (a shared machine's load), which no solver can shorten."""

    @property
    def q(self) -> np.ndarray:
        """Linear term of 1/2 dU' 2H dU + q' dU."""
        return self.step.q

    @property
    def lo(self) -> np.ndarray:
        """Lower bounds of the hard QP's rows A_dU dU."""
        return self.step.lo

    @property
    def hi(self) -> np.ndarray:
        """Upper bounds of the rows (hard and soft QP)."""
        return self.step.hi

    @property
    def lo_soft(self) -> np.ndarray:
        """Lower bounds of the soft QP's rows (emergency braking allowed)."""
        return self.step.lo_soft


class PlatoonMPC:
    """Centralised MPC for ``n_followers`` vehicles; see the module docstring. Its QP (rows,
    formulation) is :attr:`qp`, its solver adapter :attr:`solver`, its shortcut
    :attr:`shortcut`. With ``record`` (a list), every step's QP is appended to it as a
    :class:`RecordedQP` (for the benchmark; off by default).

    ``dynamics`` (one per follower, e.g. ``Scenario.mpc_dynamics()``) is the MPC's model of each
    follower; by default every follower is ``cfg.model`` (the homogeneous platoon, unchanged).
    ``per_vehicle`` forces the per-vehicle prediction even for equal models (tests, benchmarks).
    ``qp``: the :attr:`qp` of an MPC built with the same arguments, shared instead of built
    again (its matrices are read only after construction; building them is most of an MPC's
    cost). Each MPC keeps its own solver, shortcut and plan.
    ``bounds`` (e.g. ``mpc_bounds(scenario)``): each follower's acceleration bounds and the
    spacing's braking margin on a plant with vehicle limits
    (:mod:`perl_sumo.scenario.mpc_bounds`); None: ``cfg.limits`` for all, the paper's.
    """

    def __init__(
        self,
        cfg: MPCConfig,
        dt_s: float,
        n_followers: int,
        cutin_rows: bool = False,
        formulation: str | None = None,
        record: list | None = None,
        dynamics: Sequence[Dynamics] | None = None,
        per_vehicle: bool | None = None,
        qp: PlatoonQP | None = None,
        bounds: FollowerBounds | None = None,
    ):
        self.cfg = cfg
        self.n = n_followers
        self.N = cfg.horizon
        self.model = VehicleModel(dt_s, cfg.model)
        models = None if dynamics is None else [VehicleModel(dt_s, d) for d in dynamics]
        if qp is None:
            qp = PlatoonQP(
                cfg, self.model, n_followers, cutin_rows, formulation, models, per_vehicle, bounds
            )
        elif (qp.cfg, qp.n, qp.model) != (cfg, n_followers, self.model) or qp.bounds is not bounds:
            raise ValueError("qp: built for other settings, followers, step or bounds")
        self.qp = qp
        self.formulation = self.qp.formulation
        self.solver_name = (
            choose_solver(n_followers, cfg.horizon) if cfg.solver == "auto" else cfg.solver
        )
        """The step's solver (``mpc.solver``, ``auto`` resolved)."""
        self.solver = make_solver(self.solver_name, self.qp)
        self.shortcut = make_shortcut(self.qp, cfg.shortcut, self.solver.own_active_set)
        self.record = record
        self.u_prev = np.zeros(n_followers)
        self.plan: np.ndarray | None = None
        self._last_soft = False
        """Whether the last step that went to the solver ended at the soft QP's own limits
        (:meth:`QPRows.at_soft_limit`): the next one then tries the soft QP directly (steps the
        shortcut solves in between leave it as it is)."""
        self._time, self._iterations = 0.0, 0

    def reset(self, u_prev: np.ndarray) -> None:
        """Start a run with U_{-1} = ``u_prev`` and no previous plan."""
        self.u_prev = np.asarray(u_prev, dtype=float).copy()
        self.plan = None
        self._last_soft = False
        self.solver.reset()
        self.shortcut.reset()

    def qp_vectors(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        leader_p: np.ndarray,
        ahead_p: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of the formulation's QP at state ``x`` (3I,), references ``ref`` (N, 3I) of
        X_{k+1..k+N} and leader positions ``leader_p`` (N,) at t_{k+1..k+N}.

        ``ahead_p`` (N, I), NaN where none: predicted front positions of vehicles that cut in
        ahead of a follower (needs ``cutin_rows``). Such a vehicle becomes the follower's
        predecessor in the spacing constraint: d_min to it holds, and d_max to the platoon
        predecessor is lifted while it is there.
        """
        return StepQP(self.qp, x, self.u_prev, ref, leader_p, ahead_p).vectors()

    def step(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        leader_p: np.ndarray,
        ahead_p: np.ndarray | None = None,
    ) -> MPCStep:
        """Solve at measured state ``x`` and return the command; updates U_{k-1}. The inputs
        are :meth:`qp_vectors`'; the order of the paths is the module docstring's."""
        t0 = time.perf_counter()
        c0 = time.thread_time() if self.record is not None else 0.0
        step = StepQP(self.qp, x, self.u_prev, ref, leader_p, ahead_p, self.plan)
        self._time, self._iterations = 0.0, 0
        found = self._solve(step) if step.finite else None
        dU, status = found if found is not None else (self._fallback(), FALLBACK)
        self.plan = dU
        u = self.u_prev + dU[: self.n]
        wall = time.perf_counter() - t0
        if self.record is not None:
            cpu = time.thread_time() - c0
            self._record(step, status, dU, wall, cpu)
        self.u_prev = u
        return MPCStep(u, status, wall, self._time, self._iterations)

    def _solve(self, step: StepQP) -> tuple[np.ndarray, str] | None:
        """Shortcut, hard QP, soft QP (module docstring, 2-4): (dU, status) or None."""
        dU = self.shortcut.hard(step)
        if dU is not None:  # (whether the last solver step ended soft is kept)
            return dU, SOLVED
        if not self._last_soft:
            dU = self._use(self.solver.hard(step))
            if dU is not None:
                self.shortcut.solved(step, dU, soft=False)
                return dU, SOLVED
        return self._solve_soft(step)

    def _solve_soft(self, step: StepQP) -> tuple[np.ndarray, str] | None:
        found = self.shortcut.soft(step)
        if found is not None:
            dU, active = found
            self._last_soft = self.qp.active_at_soft_limit(active)
            leaves = step.leaves_hard(dU)
        else:
            solved = self._use(self.solver.soft(step))
            if solved is None:
                self._last_soft = False
                return None
            dU = solved
            self.shortcut.solved(step, dU, soft=True)
            leaves, self._last_soft = step.soft_outcome(dU)
        return dU, SOFT if leaves else SOLVED

    def _use(self, solution: Solution) -> np.ndarray | None:
        """A solver's answer: its time and iterations counted into the step's."""
        self._time += solution.time_s
        self._iterations += solution.iterations
        return solution.du

    def _fallback(self) -> np.ndarray:
        """The previous plan shifted by one step (none: zeros, the command held)."""
        self.shortcut.reset()
        n = self.n
        if self.plan is None:
            return np.zeros(n * self.N)
        return np.concatenate([self.plan[n:], np.zeros(n)])

    def _record(self, step: StepQP, status: str, dU: np.ndarray, wall: float, cpu: float) -> None:
        if step.finite and self.record is not None:
            step.lo_soft  # noqa: B018 (the condensed vectors computed now, outside the timing)
            if step.ahead_p is not None:
                step.ahead_p = step.ahead_p.copy()  # the caller's array
            self.record.append(RecordedQP(step, status, dU.copy(), wall, cpu))
