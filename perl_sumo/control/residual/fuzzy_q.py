"""The ``q`` residual: fuzzy Q-learning (Glorennec and Jouffe, 1997) of an incremental correction.

Per follower the learner keeps a residual ``r`` added to the MPC's command. Its state is the
last measured speed-tracking error ``e = u_mpc - u_realised`` (the MPC's command minus the
realised command, see :mod:`perl_sumo.control.residual.base`), squashed by ``tanh(e / error_scale)``
into [-1, 1]; its magnitude is described by ``labels`` complementary triangular memberships on
[0, 1] (one fuzzy rule each; e and -e share their rules, so the adaptation law is odd in e and
measurement noise cannot bias the learned residual).

An action is an adaptation gain ``k`` from ``{0, gain_step, ..., max_gain}``: the residual moves
by ``k e``, clipped to ``[a_min dt, a_max dt]`` (the speed change the acceleration limits allow
in one step). Each rule picks a gain (greedy with probability ``greedy_prob``; ties go to the
smallest gain, so an untrained learner leaves the MPC's command alone); the applied gain is the
membership-weighted mix. Every gain moves the residual the right way, so exploration is safe;
what is learned is how strongly to adapt at each error level (strongly for large errors, gently
where the error is mostly measurement noise).

The reward is ``-|e_{k+1}|``: higher when the realised speed is closer to the commanded one, so
Q is minus the discounted cumulative speed error. As rewards are negative and the table starts
at zero, an untried gain looks better than a tried one: each label tries its gains from the
smallest up (safe, systematic exploration) besides the random ones. The rule table is shared by
the followers and updated every ``update_every_steps`` from the transitions of the run with the
fuzzy-Q rule

    Q(x, a) = sum_i alpha_i(x) q[i, k_i],   V(x') = sum_i alpha_i(x') max_k q[i, k],
    delta = r + gamma V(x') - Q(x, a),      q[i, k_i] += eta delta alpha_i(x).

Over a real link (late or lost messages, :mod:`perl_sumo.sim.comms`) a vehicle may have acted
on another command than the one the learner sent (an older plan's, or its local fallback's):
the measured realised command is then shifted by the difference, ``u_cmd - executed``, so that
only the actuator's own mismatch is learned (the actuator's slope taken as 1), not the
difference between the two commands. A vehicle whose transition was not measured (a lost
uplink message: the controller's own prediction) gives no transition and no error: its
residual holds until a measured one arrives.
"""

from __future__ import annotations

import functools

import numpy as np

from perl_sumo.control.model import VehicleModel
from perl_sumo.scenario.settings import FuzzyQConfig
from perl_sumo.sim.plant import PlatoonState


def memberships(error: np.ndarray, labels: int, scale: float) -> np.ndarray:
    """Complementary triangular memberships of ``|tanh(error/scale)|``, shape ``error.shape+(L,)``.

    Centres are evenly spaced on [0, 1]; each row sums to 1.
    """
    s = np.abs(np.tanh(np.asarray(error, dtype=float) / scale))
    centres = _centres(labels)
    width = centres[1] - centres[0]
    return np.maximum(0.0, 1.0 - np.abs(s[..., None] - centres) / width)


@functools.lru_cache(maxsize=8)
def _centres(labels: int) -> np.ndarray:
    """The labels' centres on [0, 1] (computed once: memberships are evaluated every step)."""
    out = np.linspace(0.0, 1.0, labels)
    out.flags.writeable = False
    return out


def action_set(max_gain: float, gain_step: float) -> np.ndarray:
    """Adaptation gains 0, gain_step, ..., max_gain."""
    return np.arange(int(np.floor(max_gain / gain_step + 1e-9)) + 1) * gain_step


def fuzzy_q_update(
    q: np.ndarray,
    alpha: np.ndarray,
    chosen: np.ndarray,
    reward: float,
    alpha_next: np.ndarray,
    eta: float,
    gamma: float,
) -> float:
    """Apply one fuzzy-Q update to table ``q`` (rules x actions) in place; return delta.

    ``alpha`` and ``alpha_next`` are the memberships (L,) before and after, ``chosen`` the action
    index (L,) each rule took.
    """
    rules = np.arange(q.shape[0])
    q_sa = float(alpha @ q[rules, chosen])
    v_next = float(alpha_next @ q.max(axis=1))
    delta = reward + gamma * v_next - q_sa
    q[rules, chosen] += eta * delta * alpha
    return delta


class FuzzyQResidual:
    """See the module docstring."""

    def __init__(
        self,
        cfg: FuzzyQConfig,
        n_followers: int,
        model: VehicleModel,
        a_min_mps2: float,
        a_max_mps2: float,
        update_every_steps: int,
        rng: np.random.Generator,
    ):
        self.cfg = cfg
        self.model = model
        self.rng = rng
        self.update_every = update_every_steps
        self.actions = action_set(cfg.max_gain, cfg.gain_step)
        self._step_bounds = (a_min_mps2 * model.dt_s, a_max_mps2 * model.dt_s)
        self.q = np.zeros((cfg.labels, self.actions.size))
        self._tie = -1e-9 * self.actions  # ties go to the smallest gain
        self._greedy = np.argmax(self.q + self._tie, axis=1)  # recomputed after each update
        self.residual = np.zeros(n_followers)
        self.error = np.zeros(n_followers)
        self._stale: np.ndarray | None = None  # (I,) True: no measured error since last step
        self._pending: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None
        self._batch: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._steps = 0
        # Per-step constants, looked up once (the same arithmetic as memberships()).
        self._centres = _centres(cfg.labels)
        self._width = float(self._centres[1] - self._centres[0])
        self._scale_mps = cfg.error_scale_mps
        self._shape = (n_followers, cfg.labels)
        self._n_actions = int(self.actions.size)

    def _alpha(self, error: np.ndarray) -> np.ndarray:
        """:func:`memberships` of ``error`` (a float array), with the constants looked up once."""
        s = np.abs(np.tanh(error / self._scale_mps))
        return np.maximum(0.0, 1.0 - np.abs(s[..., None] - self._centres) / self._width)

    def command(self, u_mpc: np.ndarray, state: PlatoonState) -> np.ndarray:
        alpha = self._alpha(self.error)  # (I, L)
        rng = self.rng
        chosen = np.repeat(self._greedy[None, :], self._shape[0], axis=0)
        explore = rng.random(self._shape) >= self.cfg.greedy_prob
        if explore.any():  # (an empty draw leaves the generator's state as it is)
            chosen[explore] = rng.integers(0, self._n_actions, size=int(explore.sum()))
        gain = (alpha * self.actions[chosen]).sum(axis=1)
        lo, hi = self._step_bounds
        increment = np.minimum(np.maximum(gain * self.error, lo), hi)
        if self._stale is not None:  # no measured error since the last step: hold
            increment = np.where(self._stale, 0.0, increment)
        bound = self.cfg.max_residual_mps
        self.residual = np.minimum(np.maximum(self.residual + increment, -bound), bound)
        self._pending = (alpha, chosen, self._stale)
        return np.maximum(np.asarray(u_mpc, dtype=float) + self.residual, 0.0)

    def observe(
        self,
        state: PlatoonState,
        u_mpc: np.ndarray,
        u_cmd: np.ndarray,
        next_state: PlatoonState,
        executed: np.ndarray | None = None,
        measured: np.ndarray | None = None,
        limited: np.ndarray | None = None,
    ) -> None:
        if self._pending is None:
            return
        realised = self.model.realised_command(state.v, next_state.a)
        alpha, chosen, stale = self._pending
        if executed is None and measured is None:  # the ideal loop
            error = np.asarray(u_mpc, dtype=float) - realised
            self._batch.append((alpha, chosen, -np.abs(error), self._alpha(error)))
        else:
            if executed is not None:  # what u_cmd would have realised, the slope taken as 1
                realised = realised + (np.asarray(u_cmd, float) - np.asarray(executed, float))
            error = np.asarray(u_mpc, dtype=float) - realised
            fresh = np.ones(error.shape, bool) if measured is None else np.asarray(measured, bool)
            keep = fresh if stale is None else fresh & ~stale
            self._batch.append(
                (alpha[keep], chosen[keep], -np.abs(error[keep]), self._alpha(error[keep]))
            )
            error = np.where(fresh, error, self.error)
            self._stale = None if fresh.all() else ~fresh
        self.error = error
        self._pending = None
        self._steps += 1
        if self._steps % self.update_every == 0:
            self.update()

    def update(self) -> None:
        """Learn from the transitions collected since the last update, in time order.

        The same rule as :func:`fuzzy_q_update`, on the (at most two) rules each state
        activates, in Python floats: the table is tiny and the updates are sequential (equal
        to it up to rounding: NumPy's dot may fuse multiply and add).
        """
        eta, gamma = self.cfg.learning_rate, self.cfg.discount
        q = self.q.tolist()
        best = [max(row) for row in q]
        for alpha, chosen, reward, alpha_next in self._batch:
            for a, c, r, a_next in zip(
                alpha.tolist(), chosen.tolist(), reward.tolist(), alpha_next.tolist(), strict=True
            ):
                active = [j for j, w in enumerate(a) if w != 0.0]
                q_sa = 0.0
                for j in active:
                    q_sa += a[j] * q[j][c[j]]
                v_next = 0.0
                for j, w in enumerate(a_next):
                    if w != 0.0:
                        v_next += w * best[j]
                delta = r + gamma * v_next - q_sa
                for j in active:
                    row = q[j]
                    row[c[j]] += eta * delta * a[j]
                    best[j] = max(row)
        self.q = np.array(q)
        self._greedy = np.argmax(self.q + self._tie, axis=1)
        self._batch.clear()
