"""One platoon's control in the run loop: what it sees, its controller (the MPC or a SUMO
car-following baseline), its residual learner, its link and actuation error, its step log.

:class:`ControlledPlatoon` keeps everything that belongs to one platoon apart from the loop
(:mod:`perl_sumo.experiments.loop`), which calls its phases in order every step for each of its
platoons: :meth:`~ControlledPlatoon.prepare` (references and predictions),
:meth:`~ControlledPlatoon.solve` (the controller's command), :meth:`~ControlledPlatoon.correct`
(the residual), :meth:`~ControlledPlatoon.actuate` (the downlink and the injected error),
:meth:`~ControlledPlatoon.record` (the step log), then, after the plant's step,
:meth:`~ControlledPlatoon.learn`. The MPC and the learners see what the controller receives
(measured, then sent over the uplink); the log and the metrics keep the true states.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
import pandas as pd

from perl_sumo.control.mpc import MPCStep, PlatoonMPC
from perl_sumo.control.reference import predict_ahead
from perl_sumo.control.residual import Residual
from perl_sumo.experiments.step_log import LoggedReference, StepLog
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.sim.actuation import ActuationError
from perl_sumo.sim.comms import Network
from perl_sumo.sim.sensing import Sensor
from perl_sumo.sim.sumo.baselines import speed_command


class HorizonReference(LoggedReference, Protocol):
    """A platoon's reference as the MPC reads it (:mod:`perl_sumo.control.reference`)."""

    def horizon(self, k: int, state: PlatoonState) -> tuple[np.ndarray, np.ndarray]:
        """The followers' stacked references (3I N,) and the leader's positions (N,) over the
        horizon from step ``k``."""
        ...


class Controller(Protocol):
    """What chooses a platoon's followers' commands before the residual: the MPC
    (:class:`MPCController`) or SUMO's car-following models (:class:`CarFollowingController`)."""

    def start(self, state: PlatoonState) -> None:
        """Begin a run at the platoon's initial ``state``."""
        ...

    def prepare(self, k: int, view: PlatoonState) -> None:
        """The references and predictions of step ``k`` from what the controller sees."""
        ...

    def solve(self, view: PlatoonState) -> MPCStep:
        """The followers' commands [m/s] for the step."""
        ...

    def plan(self, u_cmd: np.ndarray) -> np.ndarray | None:
        """The commands (N, I) planned from now on, the residual kept, for a downlink that can
        carry a plan; ``None``: no plan."""
        ...


class MPCController:
    """The centralised MPC of one platoon, with its reference.

    ``gain`` is the MPC's lag model's ``g`` (``a+ = g (u - v)``, one or one per follower).
    """

    def __init__(
        self, mpc: PlatoonMPC, reference: HorizonReference, dt_s: float, gain: float | np.ndarray
    ):
        self.mpc = mpc
        self.reference = reference
        self.dt_s = dt_s
        self.gain = gain
        self._ref_h = self._lead_h = np.zeros(0)
        self._ahead: np.ndarray | None = None

    def start(self, state: PlatoonState) -> None:
        """U_{-1} is the command that explains the measured ``a_0``."""
        self.mpc.reset(state.v + state.a / self.gain)

    def prepare(self, k: int, view: PlatoonState) -> None:
        """The references over the horizon and the cut-ins' predicted fronts."""
        self._ref_h, self._lead_h = self.reference.horizon(k, view)
        self._ahead = predict_ahead(view, self.dt_s, self.mpc.N)

    def solve(self, view: PlatoonState) -> MPCStep:
        """One MPC step from the seen state."""
        return self.mpc.step(view.x, self._ref_h, self._lead_h, self._ahead)

    def plan(self, u_cmd: np.ndarray) -> np.ndarray | None:
        """``u_cmd`` plus the MPC's planned command changes after the first step, (N, I)."""
        mpc, n = self.mpc, self.mpc.n
        if mpc.plan is None:
            return None
        dU = np.asarray(mpc.plan[: mpc.N * n]).reshape(mpc.N, n).copy()
        dU[0] = 0.0
        return u_cmd + np.cumsum(dU, axis=0)


class CarFollowingController:
    """A SUMO car-following baseline: each follower's model chooses the speed it wants at the
    next step, made a command for the lagged vehicle
    (:func:`~perl_sumo.sim.sumo.baselines.speed_command`, with the MPC's lag model's ``gain``);
    where the plant drives the followers itself (``follow`` gives ``None``) the command is the
    seen speed (ignored by the plant)."""

    def __init__(
        self,
        follow: Callable[[PlatoonState], np.ndarray | None],
        dt_s: float,
        gain: float | np.ndarray,
    ):
        self.follow = follow
        self.dt_s = dt_s
        self.gain = gain

    def start(self, state: PlatoonState) -> None:
        """Nothing to set up."""

    def prepare(self, k: int, view: PlatoonState) -> None:
        """No references: the models read SUMO's gaps."""

    def solve(self, view: PlatoonState) -> MPCStep:
        """The models' speeds as commands (no solver: status empty, no solve time)."""
        follow = self.follow(view)
        u = view.v.copy() if follow is None else speed_command(follow, view.v, self.dt_s, self.gain)
        return MPCStep(u=u, status="", solve_time_s=np.nan)

    def plan(self, u_cmd: np.ndarray) -> np.ndarray | None:
        """No plan."""
        return None


class ControlledPlatoon:
    """One platoon under its controller, residual learner, link and actuation error.

    Parameters
    ----------
    controller
        Chooses the followers' commands.
    reference
        The platoon's reference (logged beside the states).
    residual
        The residual learner (``none``: the controller's command as it is).
    actuator
        The injected actuation error.
    log
        The platoon's step log.
    sensor
        Measurement noise and delay, or ``None`` (the controller sees the true state).
    network
        The radio link (uplink, downlink, fallback), or ``None`` (an ideal link).
    limited
        Whether the plant bounds the followers' accelerations (then logged and learnt with).
    """

    def __init__(
        self,
        controller: Controller,
        reference: LoggedReference,
        residual: Residual,
        actuator: ActuationError,
        log: StepLog,
        sensor: Sensor | None = None,
        network: Network | None = None,
        limited: bool = False,
    ):
        self.controller = controller
        self.reference = reference
        self.residual = residual
        self.actuator = actuator
        self.log = log
        self.sensor = sensor
        self.network = network
        self.limited = limited
        self.indirect = not (sensor is None and network is None)
        """Whether the controller sees other states than the true ones."""
        self.late_by = 0 if network is None else network.up.delay
        """How many steps late the learners learn (the uplink's delay)."""
        steps = log.block.shape[0] - 1
        self.executed = np.full((steps + 1, log.n), np.nan)
        """The command each vehicle acted on, per step [m/s] (over a link)."""
        self.state: PlatoonState | None = None
        """The true state at the current step."""
        self.view: PlatoonState | None = None
        """What the controller sees of it."""
        self._last_fresh: PlatoonState | None = None
        self._step = MPCStep(u=np.zeros(log.n), status="", solve_time_s=np.nan)
        self.u_cmd = self.u_vehicle = self.u_applied = np.zeros(log.n)
        """The step's commands [m/s]: sent, acted on (after the downlink), applied (after the
        injected error)."""

    @property
    def u_mpc(self) -> np.ndarray:
        """The controller's command of the current step [m/s], before the residual (I,)."""
        return self._step.u

    def see(self, k: int, state: PlatoonState) -> PlatoonState:
        """What the controller knows at step ``k``: measured, then sent over the uplink."""
        if not self.indirect:
            return state
        seen = state if self.sensor is None else self.sensor.measure(state)
        return seen if self.network is None else self.network.uplink(k, seen)

    def start(self, state: PlatoonState) -> None:
        """Begin at the plant's initial ``state``."""
        self.state, self.view = state, self.see(0, state)
        self.controller.start(state)

    def prepare(self, k: int) -> None:
        """References and predictions of step ``k``."""
        assert self.view is not None, "start the platoon first"
        self.controller.prepare(k, self.view)

    def solve(self) -> None:
        """The controller's command."""
        assert self.view is not None, "start the platoon first"
        self._step = self.controller.solve(self.view)

    def correct(self) -> None:
        """The residual's command."""
        assert self.view is not None, "start the platoon first"
        self.u_cmd = self.residual.command(self._step.u, self.view)

    def actuate(self, k: int) -> None:
        """The commands through the downlink (the vehicles' fallback where it failed) and the
        injected actuation error."""
        assert self.state is not None, "start the platoon first"
        u = self.u_cmd
        if self.network is not None:
            u = self.network.downlink(k, u, self.controller.plan(u), self.state)
        self.u_vehicle = u
        self.u_applied = self.actuator.apply(u, self.state.time_s)

    def record(self, k: int) -> None:
        """The step's commands and solver figures into the step log."""
        self.log.commands(k, self._step, self.u_cmd, self.u_applied)

    def learn(
        self,
        k: int,
        state: PlatoonState,
        a_demanded: np.ndarray | None = None,
        limited: np.ndarray | None = None,
    ) -> None:
        """The plant moved the platoon to ``state`` (t_{k+1}), its accelerations asked for
        ``a_demanded`` [m/s^2] and bound where ``limited`` (both ``None`` without limits): log
        the limits, see the new state and let the residual learn from the newest measured
        transition."""
        if self.limited and a_demanded is not None and limited is not None:
            self.log.limits(k + 1, a_demanded, limited)
        view = self.see(k + 1, state)
        assert self.view is not None, "start the platoon first"
        clipped = self.log.limited[k + 1] if self.limited else None
        if self.network is None:
            if clipped is not None and clipped.any():  # accelerations clipped by the limits
                self.residual.observe(self.view, self._step.u, self.u_cmd, view, limited=clipped)
            else:
                self.residual.observe(self.view, self._step.u, self.u_cmd, view)
        else:
            self._learn_late(k, view)
        self.state, self.view = state, view

    def _learn_late(self, k: int, view: PlatoonState) -> None:
        """Over a link: learn from the newest measured transition, ``late_by`` steps old."""
        network, late_by, log = self.network, self.late_by, self.log
        assert network is not None and self.view is not None
        self.executed[k] = self.u_vehicle  # each vehicle reports the command it acted on
        fresh, j = (network.fresh, k - late_by) if late_by else (view, k)
        before = self.view if late_by == 0 else self._last_fresh
        if j >= 0 and fresh is not None and before is not None:
            age = network.log["state_age_steps"]  # <= late_by: measured, not predicted
            self.residual.observe(
                before,
                log.log["u_mpc"][j, 1:],
                log.log["u_cmd"][j, 1:],
                fresh,
                executed=self.executed[j],
                measured=(age[k] <= late_by) & (age[k + 1] <= late_by),
                limited=log.limited[j + 1] if self.limited else None,
            )
        self._last_fresh = fresh

    def finish(
        self, rows: int, dt: float, ids: list[str], t0_sumo_s: float, road_offset_m: float
    ) -> tuple[pd.DataFrame, dict[str, float]]:
        """The first ``rows`` logged times as the step table (references and spacings
        derived), and the platoon's own metrics: ``limited_steps`` and the link's counts."""
        log = self.log
        log.derive(self.reference)
        per_follower = {} if self.network is None else self.network.log
        table = log.table(rows, dt, per_follower, ids, t0_sumo_s, road_offset_m)
        metrics: dict[str, float] = {"limited_steps": int(log.limited[:rows].sum())}
        if self.network is not None:
            metrics.update(self.network.counts(rows))
        return table, metrics
