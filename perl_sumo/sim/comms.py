"""The radio link between the vehicles and the central controller: delay, loss, fallback.

Each direction (:class:`LinkConfig`) delays every message by a whole number of steps and loses
it independently (Bernoulli) or in bursts (Gilbert-Elliott, one chain per vehicle). Uplink:
the controller keeps each follower's last received state and predicts it forward to now with
its own model and the commands it sent since (the leader's state reaches it directly).
Downlink: a vehicle keeps the last command (and MPC plan) it received and follows it for
``fallback.hold_s``; after that it drives on its local ACC law
(:func:`perl_sumo.sim.fallback.acc_command`) until a fresh command arrives. Every loss,
stale state and fallback step is logged per vehicle and step in :attr:`Network.log`.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from perl_sumo.platoon.model import PlatoonModel, VehicleModel
from perl_sumo.platoon.state import PlatoonState, gaps
from perl_sumo.scenario.loop_settings import CommsConfig, LinkConfig, VehicleLimits
from perl_sumo.sim.fallback import acc_command

STEP_ROUNDING = 1e-9
"""A hold time that is a whole number of steps counts as that many despite the rounding of
``hold_s / dt`` [steps]."""


class LossProcess:
    """Which of ``n`` parallel messages are lost, step after step."""

    def __init__(self, link: LinkConfig, n: int, rng: np.random.Generator):
        self.link, self.n, self.rng = link, n, rng
        ge = link.burst
        # Start each chain in its stationary distribution.
        self.bad = None if ge is None else rng.random(n) < ge.stationary_bad

    def draw(self) -> np.ndarray:
        """A boolean mask (n,) of this step's lost messages."""
        ge = self.link.burst
        if ge is None:
            if not self.link.loss_prob:
                return np.zeros(self.n, dtype=bool)
            return self.rng.random(self.n) < self.link.loss_prob
        assert self.bad is not None
        lost = self.rng.random(self.n) < np.where(self.bad, ge.loss_bad, ge.loss_good)
        flip = self.rng.random(self.n) < np.where(self.bad, ge.p_bad_to_good, ge.p_good_to_bad)
        self.bad = self.bad ^ flip
        return lost


class DelayLine:
    """Messages of ``n`` vehicles, each arriving ``delay`` steps after it was sent unless lost."""

    def __init__(self, link: LinkConfig, n: int, dt_s: float, rng: np.random.Generator):
        self.delay = link.delay(dt_s)
        self.loss = LossProcess(link, n, rng)
        self._queue: deque[tuple[int, object, np.ndarray]] = deque()

    def send(self, k: int, payload: object) -> np.ndarray:
        """Send ``payload`` at step ``k``; returns the mask of the messages lost."""
        lost = self.loss.draw()
        self._queue.append((k, payload, ~lost))
        return lost

    def receive(self, k: int) -> tuple[int, object, np.ndarray] | None:
        """The messages sent at ``k - delay`` (sent step, payload, delivered mask), if any."""
        if self._queue and self._queue[0][0] <= k - self.delay:
            return self._queue.popleft()
        return None


class Network:
    """The controller's and the vehicles' ends of the link for one run of ``steps`` steps."""

    def __init__(
        self,
        cfg: CommsConfig,
        n: int,
        steps: int,
        model: VehicleModel | PlatoonModel,
        limits: VehicleLimits,
        lengths_m: np.ndarray,
        rngs: tuple[np.random.Generator, np.random.Generator, np.random.Generator],
    ):
        self.cfg, self.n, self.model, self.limits = cfg, n, model, limits
        self.lengths_m = lengths_m
        dt = model.dt_s
        self.up = DelayLine(cfg.uplink, n, dt, rngs[0])
        self.down = DelayLine(cfg.downlink, n, dt, rngs[1])
        self.radar_rng = rngs[2]
        self.hold_steps = int(np.floor(cfg.fallback.hold_s / dt + STEP_ROUNDING))
        shape = (steps + 1, n)
        self.log = {
            "uplink_lost": np.zeros(shape, dtype=bool),
            "state_age_steps": np.zeros(shape, dtype=int),
            "downlink_lost": np.zeros(shape, dtype=bool),
            "fallback": np.zeros(shape, dtype=bool),
        }
        """Per step and follower: uplink message lost, age of the state the controller used
        [steps], downlink message lost, local fallback in control."""
        self._sent_u = np.zeros(shape)  # the commands the controller sent, for its prediction
        self._known: np.ndarray | None = None  # (3, n) last received p, v, a
        self._known_k = np.zeros(n, dtype=int)  # the step each was measured at
        self._plan: np.ndarray | None = None  # (H, n) last received plan of each vehicle
        self._plan_k = np.zeros(n, dtype=int)  # the step each vehicle's plan was sent at
        self.fresh: PlatoonState | None = None
        """With an uplink delay d: the platoon at step k - d as received (predicted only where
        that message was lost), set by :meth:`uplink`."""

    def uplink(self, k: int, measured: PlatoonState) -> PlatoonState:
        """Send the vehicles' ``measured`` states at step ``k``; the controller's estimate."""
        x = np.vstack([measured.p, measured.v, measured.a])
        if self._known is None:  # the platoon's initial state is known to the controller
            self._known = x.copy()
        else:
            self.log["uplink_lost"][k] = self.up.send(k, x)
            got = self.up.receive(k)
            if got is not None:
                sent_k, payload, ok = got
                self._known[:, ok] = np.asarray(payload)[:, ok]  # the (3, n) states sent
                self._known_k[ok] = sent_k
        age = k - self._known_k
        self.log["state_age_steps"][k] = age
        if self.up.delay:
            # The newest measured state the link can have brought (step k - delay), predicted
            # only where that message was lost: what the learners learn from.
            p, v, a = self._predict(k - self.up.delay)
            when = max(k - self.up.delay, 0)
            self.fresh = PlatoonState(when * self.model.dt_s, measured.leader, p, v, a)
        if not np.any(age):
            return measured
        p, v, a = self._predict(k)
        return PlatoonState(measured.time_s, measured.leader, p, v, a, measured.ahead)

    def _predict(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each follower's last received state, predicted forward to step ``k`` with the
        controller's model and the commands it sent since."""
        assert self._known is not None
        age = np.maximum(k - self._known_k, 0)
        p, v, a = (row.copy() for row in self._known)
        for j in range(int(age.max()), 0, -1):
            late = age >= j  # vehicles still j steps behind step k
            p1, v1, a1 = self.model.step(p, v, a, self._sent_u[k - j])
            p, v, a = np.where(late, p1, p), np.where(late, v1, v), np.where(late, a1, a)
        return p, v, a

    def downlink(
        self, k: int, u_cmd: np.ndarray, plan: np.ndarray | None, true: PlatoonState
    ) -> np.ndarray:
        """Send ``u_cmd`` (and the ``plan`` (H, n) of commands from step k on) at step ``k``;
        the command each vehicle acts on [m/s] (``true`` gives its radar its readings)."""
        self._sent_u[k] = u_cmd
        full = np.asarray(u_cmd, dtype=float)[None, :] if plan is None else plan
        if self.cfg.fallback.hold_mode == "hold":
            full = full[:1]
        if self._plan is None:  # until a first command arrives, a vehicle holds its speed
            self._plan = true.v[None, :].copy()
        self.log["downlink_lost"][k] = self.down.send(k, full)
        got = self.down.receive(k)
        if got is not None:
            sent_k, payload, ok = got
            payload = np.asarray(payload)
            if payload.shape[0] != self._plan.shape[0]:
                # Re-shape the plans kept, holding each one's last command.
                idx = np.minimum(np.arange(payload.shape[0]), self._plan.shape[0] - 1)
                self._plan = self._plan[idx]
            self._plan[:, ok] = payload[:, ok]
            self._plan_k[ok] = sent_k
        age = k - self._plan_k
        idx = np.minimum(age, self._plan.shape[0] - 1)
        u = self._plan[idx, np.arange(self.n)]
        local = age > self.hold_steps
        self.log["fallback"][k] = local
        if np.any(local):
            u = np.where(local, self._acc(true), u)
        return u

    def _acc(self, true: PlatoonState) -> np.ndarray:
        fb = self.cfg.fallback
        gap = gaps(true.spacing, self.lengths_m)
        v_pred = np.concatenate([[true.leader[1]], true.v[:-1]])
        if fb.radar_gap_std_m:
            gap = gap + self.radar_rng.normal(0.0, fb.radar_gap_std_m, self.n)
        if fb.radar_speed_std_mps:
            v_pred = v_pred + self.radar_rng.normal(0.0, fb.radar_speed_std_mps, self.n)
        return acc_command(gap, v_pred, true.v, fb, self.limits, self.model.gain)

    def counts(self, rows: int) -> dict[str, int]:
        """Per-run totals over the first ``rows`` steps (vehicle-steps)."""
        lg = {key: value[:rows] for key, value in self.log.items()}
        return {
            "uplink_losses": int(lg["uplink_lost"].sum()),
            "downlink_losses": int(lg["downlink_lost"].sum()),
            "stale_state_steps": int((lg["state_age_steps"] > 0).sum()),
            "local_fallback_steps": int(lg["fallback"].sum()),
        }
