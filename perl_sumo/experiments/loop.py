"""The run loop as an object: a plant and the platoons it moves, stepped together from t_0 to t_K.

Every :meth:`RunLoop.step` takes each platoon (:class:`~perl_sumo.experiments.platoon_control.
ControlledPlatoon`) through the phases of a control step in turn (references, controller,
residual, actuation, log), steps the plant once with every platoon's commands, and lets each
platoon learn from its new state; it keeps one tuple of clock stamps per step, between the
phases (:mod:`perl_sumo.experiments.step_timing`). The platoons' state lives in them, not in
the loop, so that a loop can hold several whose membership changes between steps; the plants
move one platoon today, so a loop holds exactly one (:meth:`RunLoop.plant_commands`,
:meth:`RunLoop.platoon_states` are where a plant of several would split and join them).

A run ends before t_K normally (status ``ok``, :attr:`RunLoop.ended` saying why) when the plant
raises :class:`~perl_sumo.errors.RouteEnd` (the leader arrived at the end of its route). It
ends early (status ``aborted: ...``, the log kept up to that step) when the plant raises
another :class:`~perl_sumo.errors.PlantError` or a follower's speed exceeds
:data:`DIVERGED_FACTOR` x ``v_max`` (the platoon diverged); a collision (a gap to the
predecessor's rear below 0) ends it with status ``collision``, the colliding state logged.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from perl_sumo.errors import PlantError, RouteEnd
from perl_sumo.experiments.platoon_control import ControlledPlatoon
from perl_sumo.experiments.step_timing import Stamps
from perl_sumo.platoon.plant import Plant
from perl_sumo.platoon.state import Collision, PlatoonState
from perl_sumo.records import status as run_status

DIVERGED_FACTOR = 3.0
"""A follower faster than this many times the MPC's ``v_max_mps`` has diverged: the run ends."""


class RunLoop:
    """A plant and its platoons stepped for ``steps`` steps of ``dt_s``.

    Parameters
    ----------
    plant
        What moves the platoons (reset by :meth:`run`, closed at its end).
    platoons
        The controlled platoons (one: the plants move one platoon).
    steps
        K: the run goes from t_0 to t_K.
    dt_s
        Step [s].
    v_max_mps
        The MPC's speed limit [m/s]; :data:`DIVERGED_FACTOR` times it ends the run.
    """

    def __init__(
        self,
        plant: Plant,
        platoons: Sequence[ControlledPlatoon],
        steps: int,
        dt_s: float,
        v_max_mps: float,
    ):
        if len(platoons) != 1:
            raise ValueError(f"the plants move one platoon; got {len(platoons)}")
        self.plant = plant
        self.platoons = list(platoons)
        self.steps = steps
        self.dt_s = dt_s
        self.speed_bound_mps = DIVERGED_FACTOR * v_max_mps
        self.limited = plant.capabilities.vehicle_limits
        """Whether the plant reports the followers' limits each step."""
        self.k = 0
        """The current step: the platoons' states are at t_k."""
        self.status = run_status.OK
        """``ok``, or the loop's words for what ended the run early."""
        self.ended = ""
        """Why an ``ok`` run ended before t_K (the plant's :class:`RouteEnd`); empty if not."""
        self.stamps: list[Stamps] = []
        """The clock stamps of each completed control step."""
        self.started_s = self.closed_s = 0.0
        """Clock times [s] at which the loop started (before ``plant.reset``) and the plant was
        about to be closed."""
        self._state: PlatoonState | None = None
        self._decided = (-1, 0.0, 0.0, 0.0)  # the step decided, and its first clock stamps

    @property
    def rows(self) -> int:
        """The logged times t_0..t_k of the run so far (the step log's rows)."""
        return self.k + 1

    def run(self) -> None:
        """Reset the plant, step until t_K or until the run ends early; close the plant."""
        clock = time.perf_counter
        self.started_s = clock()
        try:
            if self.guarded(self.start):
                while self.k < self.steps and self.guarded(self.step):
                    pass
        finally:
            self.closed_s = clock()
            self.plant.close()

    def guarded(self, phase: Callable[[], None]) -> bool:
        """Run ``phase`` (:meth:`start`, :meth:`step`, :meth:`decide` or :meth:`advance`);
        ``False`` if the run ended in it: a collision (:attr:`status` ``collision: ...``, the
        state that collided logged) or the plant's :class:`PlantError` (``aborted: ...``), or
        the leader's route ended (:class:`RouteEnd`: status ``ok``, :attr:`ended` says so)."""
        try:
            phase()
        except RouteEnd as exc:
            self.ended = str(exc)
            return False
        except Collision as exc:
            self.status = str(exc)  # "collision: follower i ... at t=..."
            if exc.state is not None:  # log the state that collided
                self.k += 1
                self._log_state(exc.state)
                self._log_limits()
            return False
        except PlantError as exc:
            self.status = f"aborted: {exc}"
            return False
        return True

    def start(self) -> None:
        """Place the platoons at t_0 and log their states."""
        self.k = 0
        state = self.plant.reset()
        for platoon, own in zip(self.platoons, self.platoon_states(state), strict=True):
            platoon.start(own)
        self._state = state
        self._log_state(state)

    def step(self) -> None:
        """One control step of every platoon, one plant step, t_k -> t_{k+1}:
        :meth:`decide`, then :meth:`advance`.

        Raises
        ------
        Collision, PlantError
            From the plant, or the platoon diverged.
        """
        self.decide()
        self.advance()

    def decide(self) -> None:
        """The first phases of step k: every platoon's references and predictions, and its
        controller's command (:attr:`ControlledPlatoon.u_mpc`), the residual not yet added."""
        clock, k, platoons = time.perf_counter, self.k, self.platoons
        t0 = clock()
        for platoon in platoons:
            platoon.prepare(k)
        t1 = clock()
        for platoon in platoons:
            platoon.solve()
        self._decided = (k, t0, t1, clock())

    def advance(self) -> None:
        """The rest of step k after :meth:`decide`: the residual, the actuation, the log, one
        plant step and the learners' update, t_k -> t_{k+1}."""
        k, t0, t1, t2 = self._decided
        if k != self.k:
            raise RuntimeError(f"advance of step {self.k} without its decide")
        clock, platoons = time.perf_counter, self.platoons
        for platoon in platoons:
            platoon.correct()
        t3 = clock()
        for platoon in platoons:
            platoon.actuate(k)
        t4 = clock()
        for platoon in platoons:
            platoon.record(k)
        t5 = clock()
        self._decided = (-1, 0.0, 0.0, 0.0)
        state = self.plant.step(self.plant_commands())
        t6 = clock()
        plant = self.plant
        a_demanded, limited = (plant.a_demanded, plant.limited) if self.limited else (None, None)
        for platoon, own in zip(platoons, self.platoon_states(state), strict=True):
            platoon.learn(k, own, a_demanded, limited)
        self.stamps.append((t0, t1, t2, t3, t4, t5, t6, clock()))
        self.k = k + 1
        self._state = state
        self._check_speeds(state)
        self._log_state(state)

    def plant_commands(self) -> np.ndarray:
        """The actuated commands of every platoon's followers, as the plant takes them [m/s]."""
        (platoon,) = self.platoons
        return platoon.u_applied

    def platoon_states(self, state: PlatoonState) -> tuple[PlatoonState, ...]:
        """The plant's ``state`` as each platoon's own."""
        return (state,)

    def _check_speeds(self, state: PlatoonState) -> None:
        """End the run if a follower is faster than the bound (or not a number)."""
        fastest = float(state.v.max())
        if not fastest <= self.speed_bound_mps:  # also catches NaN
            i = int(np.nanargmax(state.v)) + 1 if np.isfinite(fastest) else 1
            raise PlantError(
                f"the platoon diverged: follower {i} at {fastest:.0f} m/s "
                f"(> {DIVERGED_FACTOR:g} x v_max) at t={state.time_s:.1f} s"
            )

    def _log_state(self, state: PlatoonState) -> None:
        """Every platoon's state at t_k (and the vehicles' lanes) into its step log."""
        lanes = self.plant.lanes
        for platoon, own in zip(self.platoons, self.platoon_states(state), strict=True):
            platoon.log.state(self.k, own, lanes)

    def _log_limits(self) -> None:
        """The plant's last accelerations asked for and bounds into the logs at t_k."""
        if not self.limited:
            return
        for platoon in self.platoons:
            platoon.log.limits(self.k, self.plant.a_demanded, self.plant.limited)
