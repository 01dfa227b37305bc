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
import math

import numpy as np

from perl_sumo.platoon.model import PlatoonModel, VehicleModel
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.settings import FuzzyQConfig


def sparse_memberships(error: np.ndarray, labels: int, scale: float) -> list[Memberships]:
    """The fuzzy memberships of each element of ``error`` (a 1-D array [m/s]): complementary
    triangular memberships of ``s = |tanh(error/scale)|`` with ``labels`` centres evenly spaced
    on [0, 1], ``max(0, 1 - |s - c_j| / width)``, as the nonzero ``(label, weight)`` pairs in
    label order (each element's weights sum to 1).

    Only the (at most two) labels next to ``s`` can be nonzero; a NaN error has every label NaN
    (it propagates into the learner's state instead of vanishing).
    """
    centres = _centres(labels).tolist()
    return _rows(np.tanh(error / scale).tolist(), centres, centres[1] - centres[0])


Memberships = tuple[tuple[int, float], ...]
"""One error's nonzero memberships: ``(label, weight)`` pairs in label order."""


def _rows(squashed: list[float], centres: list[float], width: float) -> list[Memberships]:
    """The nonzero memberships of each ``tanh(error/scale)`` of ``squashed`` (see above)."""
    labels, out = len(centres), list[Memberships]()
    for s in squashed:
        s = abs(s)
        t = s / width
        j = int(t) if t == t else -1
        frac = t - j
        if CENTRE_TOL < frac < 1.0 - CENTRE_TOL:  # between centres j and j+1, not at one
            m0 = 1.0 - abs(s - centres[j]) / width
            m1 = 1.0 - abs(s - centres[j + 1]) / width
            if m0 > 0.0 and m1 > 0.0:  # (max(0, m) is 0 otherwise)
                out.append(((j, m0), (j + 1, m1)))
                continue
        if j < 0:  # NaN: every label NaN
            out.append(tuple((i, s) for i in range(labels)))
            continue
        row = []  # near a centre a third label may be active: look one further either way
        for i in range(max(j - 1, 0), min(j + 3, labels)):
            m = 1.0 - abs(s - centres[i]) / width
            if m > 0.0:
                row.append((i, m))
        out.append(tuple(row))
    return out


@functools.lru_cache(maxsize=8)
def _centres(labels: int) -> np.ndarray:
    """The labels' centres on [0, 1] (computed once: memberships are evaluated every step)."""
    out = np.linspace(0.0, 1.0, labels)
    out.flags.writeable = False
    return out


CENTRE_TOL = 1e-9
"""A squashed error within this of a membership centre (in units of the centres' spacing) is
treated as at the centre: up to three labels may then be nonzero by rounding [-]."""
TIE_BREAK = 1e-9
"""Each gain's penalty per unit of gain when the greedy gain is chosen, so that ties go to the
smallest gain (an untrained learner leaves the MPC's command alone) [-]."""
EXPLORE_BLOCK = 128
"""Steps whose exploration draws are made at once (:meth:`FuzzyQResidual._explorations`):
the draws do not depend on the learner's state, and one block's draws cost less than the same
draws spread over the run loop (``benchmarks/run.py``, section ``step``)."""


def action_set(max_gain: float, gain_step: float) -> np.ndarray:
    """Adaptation gains 0, gain_step, ..., max_gain (the last one included despite the rounding
    of ``max_gain / gain_step``, within :data:`CENTRE_TOL` of a whole number)."""
    return np.arange(int(np.floor(max_gain / gain_step + CENTRE_TOL)) + 1) * gain_step


def _row_max(row: list[float]) -> float:
    """The largest entry of ``row``; NaN if any entry is NaN (as NumPy's ``max``)."""
    return math.nan if any(x != x for x in row) else max(row)


class FuzzyQResidual:
    """See the module docstring.

    The per-step work is in Python floats on the (at most two) active rules of each follower:
    for a few followers that is cheaper than NumPy's per-call cost, and Python's float
    arithmetic is the same IEEE arithmetic on every CPU (``tests/test_learners.py`` checks it
    against the rule written with NumPy, to rounding). A NaN error propagates into the residual
    instead of being clipped away.
    """

    def __init__(
        self,
        cfg: FuzzyQConfig,
        n_followers: int,
        model: VehicleModel | PlatoonModel,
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
        self._tie = -TIE_BREAK * self.actions  # ties go to the smallest gain
        self._greedy = np.argmax(self.q + self._tie, axis=1).tolist()  # each rule's greedy gain
        # (recomputed after each update)
        self.residual = [0.0] * n_followers
        """The residual of each follower [m/s] (Python floats)."""
        self.error = [0.0] * n_followers
        """The last measured speed-tracking error of each follower [m/s] (Python floats)."""
        self._mem = sparse_memberships(np.zeros(n_followers), cfg.labels, cfg.error_scale_mps)
        # (always the memberships of self.error)
        self._stale: list[bool] | None = None  # True: no measured error since last step
        self._pending: tuple[list, list, list[bool] | None] | None = None
        self._batch: list[tuple[list, list, list, list]] = []
        self._steps = 0
        self._n = n_followers
        self._labels = cfg.labels
        self._draws = n_followers * cfg.labels  # one exploration draw per follower and rule
        self._ahead: list[tuple[tuple[int, int], ...]] = []  # drawn, next step's last
        self._n_actions = int(self.actions.size)
        self._gains = self.actions.tolist()
        self._centres_list = _centres(cfg.labels).tolist()
        self._width = self._centres_list[1] - self._centres_list[0]

    def command(self, u_mpc: np.ndarray, state: PlatoonState) -> np.ndarray:
        labels, greedy = self._labels, self._greedy
        chosen = [greedy] * self._n  # (read only: a follower that explores gets its own copy)
        for f, pick in self._explorations():
            i = f // labels
            if chosen[i] is greedy:
                chosen[i] = greedy.copy()
            chosen[i][f % labels] = pick
        gains, mem, error, stale = self._gains, self._mem, self.error, self._stale
        lo, hi = self._step_bounds
        bound = self.cfg.max_residual_mps
        residual = self.residual
        out = u_mpc.tolist()
        for i, c in enumerate(chosen):
            if stale is not None and stale[i]:  # no measured error since the last step: hold
                x = 0.0
            else:
                gain = 0.0
                for j, w in mem[i]:
                    gain += w * gains[c[j]]
                x = gain * error[i]
                x = x if x > lo or x != x else lo  # np.maximum(x, lo), NaN kept
                x = x if x < hi or x != x else hi  # np.minimum(x, hi)
            r = residual[i] + x
            r = r if r > -bound or r != r else -bound
            r = r if r < bound or r != r else bound
            y = out[i] + r
            if y < 0.0 and x < 0.0:  # at the speed floor: no wind-up further below it
                r = residual[i]
                y = out[i] + r
            residual[i] = r
            out[i] = y if y > 0.0 or y != y else 0.0  # np.maximum(y, 0.0)
        self._pending = (mem, chosen, stale)
        return np.array(out)

    def _explorations(self) -> tuple[tuple[int, int], ...]:
        """This step's exploring rules and the gains they drew: ``(follower * labels + rule,
        gain index)`` pairs, row-major. A rule explores where its uniform draw is >=
        ``greedy_prob``, and then draws its gain uniformly.

        What is drawn depends on the generator alone, never on the learner's state, so the
        draws of the next :data:`EXPLORE_BLOCK` steps are made at once, in step order (one
        step's uniforms, then its gains, then the next step's uniforms...).
        """
        if not self._ahead:
            rng, p, draws, n_actions = self.rng, self.cfg.greedy_prob, self._draws, self._n_actions
            block: list[tuple[tuple[int, int], ...]] = []
            for _ in range(EXPLORE_BLOCK):
                at = [f for f, x in enumerate(rng.random(draws).tolist()) if x >= p]
                picks = rng.integers(0, n_actions, size=len(at)).tolist() if at else []
                block.append(tuple(zip(at, picks, strict=True)))
            block.reverse()  # (popped from the end, in step order)
            self._ahead = block
        return self._ahead.pop()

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
        mem, chosen, stale = self._pending
        centres, width, scale = self._centres_list, self._width, self.cfg.error_scale_mps
        if executed is not None:  # what u_cmd would have realised, the slope taken as 1
            realised = realised + (np.asarray(u_cmd, float) - np.asarray(executed, float))
        err = np.asarray(u_mpc, dtype=float) - realised
        # Not the actuator's doing, so neither learned nor integrated: an error below a command
        # held at the speed floor (no vehicle realises a speed below 0; an error above it still
        # lifts the command). Steps the vehicle's limits clipped (``limited``) are learned: the
        # clip is most often the actuation error's own doing (holding them cost the corridor's
        # affine runs 24-80% of CAE_p), unlike the MLP, which leaves them out of its regression.
        held = (np.asarray(u_cmd, dtype=float) <= 0.0) & (err < 0.0)
        if held.any():
            fresh_in = np.ones(held.size, bool) if measured is None else np.asarray(measured, bool)
            measured = fresh_in & ~held
        if executed is None and measured is None and stale is None:  # the ideal loop
            error = err.tolist()
            mem_next = _rows(np.tanh(err / scale).tolist(), centres, width)
            self._batch.append((mem, chosen, [-abs(e) for e in error], mem_next))
            self._mem = mem_next
        else:
            new = err.tolist()
            mem_new = _rows(np.tanh(err / scale).tolist(), centres, width)
            fresh = [True] * len(new) if measured is None else np.asarray(measured, bool).tolist()
            keep = (
                fresh if stale is None else [f and not s for f, s in zip(fresh, stale, strict=True)]
            )
            kept = [i for i, k in enumerate(keep) if k]
            self._batch.append(
                (
                    [mem[i] for i in kept],
                    [chosen[i] for i in kept],
                    [-abs(new[i]) for i in kept],
                    [mem_new[i] for i in kept],
                )
            )
            error = [e if f else old for e, f, old in zip(new, fresh, self.error, strict=True)]
            self._mem = [
                m if f else old for m, f, old in zip(mem_new, fresh, self._mem, strict=True)
            ]
            self._stale = None if all(fresh) else [not f for f in fresh]
        self.error = error
        self._pending = None
        self._steps += 1
        if self._steps % self.update_every == 0:
            self.update()

    def update(self) -> None:
        """Learn from the transitions collected since the last update, in time order, by the
        fuzzy-Q rule of the module docstring on the (at most two) rules each state activates,
        in Python floats (the table is tiny and the updates are sequential). Each row's maximum
        is kept up to date and looked for again only when its maximum decreased (or a NaN came
        in).
        """
        eta, gamma = self.cfg.learning_rate, self.cfg.discount
        q = self.q.tolist()
        best = [_row_max(row) for row in q]
        for mem, chosen, reward, mem_next in self._batch:
            for a, c, r, a_next in zip(mem, chosen, reward, mem_next, strict=True):
                q_sa = 0.0
                for j, w in a:
                    q_sa += w * q[j][c[j]]
                v_next = 0.0
                for j, w in a_next:
                    v_next += w * best[j]
                delta = r + gamma * v_next - q_sa
                step = eta * delta  # (eta * delta * w, evaluated left to right)
                for j, w in a:
                    row, k = q[j], c[j]
                    old, b = row[k], best[j]
                    row[k] = new = old + step * w
                    if new >= b:  # the row's maximum is the new value
                        best[j] = new
                    elif old == b or new != new or b != b:  # it was, or NaN: look again
                        best[j] = _row_max(row)
        self.q = np.array(q)
        self._greedy = np.argmax(self.q + self._tie, axis=1).tolist()
        self._batch.clear()
