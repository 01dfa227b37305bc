"""Reference forms of the residual learners, for the tests only: the rules as written in the
papers, in plain NumPy (the MLP's products through BLAS), without any of the library's
bookkeeping. The library's learners are compared with them to rounding, never bit for bit."""

import numpy as np


def memberships(error: np.ndarray, labels: int, scale: float) -> np.ndarray:
    """Complementary triangular memberships of ``|tanh(error/scale)|``, shape
    ``error.shape + (labels,)``: centres evenly spaced on [0, 1], each row summing to 1."""
    s = np.abs(np.tanh(np.asarray(error, dtype=float) / scale))
    centres = np.linspace(0.0, 1.0, labels)
    width = centres[1] - centres[0]
    return np.maximum(0.0, 1.0 - np.abs(s[..., None] - centres) / width)


def fuzzy_q_update(q, alpha, chosen, reward, alpha_next, eta, gamma) -> float:
    """One fuzzy-Q update of table ``q`` (rules x actions) in place; returns delta.

    Q(x, a) = sum_i alpha_i q[i, k_i], V(x') = sum_i alpha'_i max_k q[i, k],
    delta = r + gamma V(x') - Q(x, a), q[i, k_i] += eta delta alpha_i; the sums over the rules
    whose membership is not 0 (a rule with membership 0 adds nothing, even where its entries
    are NaN).
    """
    on, on_next = alpha != 0.0, alpha_next != 0.0
    rules = np.flatnonzero(on)
    q_sa = float(alpha[on] @ q[rules, chosen[on]])
    v_next = float(alpha_next[on_next] @ q[on_next].max(axis=1))
    delta = reward + gamma * v_next - q_sa
    q[rules, chosen[on]] += eta * delta * alpha[on]
    return delta


class VectorisedFuzzyQ:
    """The ``q`` learner's command/observe/update in NumPy arrays (memberships dense, the rule
    applied transition by transition), drawing its exploration as the library does: per step
    one uniform per follower and rule, then one gain per exploring rule."""

    def __init__(self, cfg, n, model, actions, a_min, a_max, every, rng):
        self.cfg, self.model, self.rng, self.every = cfg, model, rng, every
        self.actions = actions
        self.bounds = (a_min * model.dt_s, a_max * model.dt_s)
        self.q = np.zeros((cfg.labels, actions.size))
        self.tie = -1e-9 * actions
        self.greedy = np.argmax(self.q + self.tie, axis=1)
        self.residual, self.error = np.zeros(n), np.zeros(n)
        self.stale, self.pending, self.batch, self.steps = None, None, [], 0

    def alpha(self, e):
        return memberships(e, self.cfg.labels, self.cfg.error_scale_mps)

    def command(self, u_mpc):
        alpha = self.alpha(self.error)
        chosen = np.repeat(self.greedy[None, :], self.error.size, axis=0)
        explore = self.rng.random(chosen.shape) >= self.cfg.greedy_prob
        if explore.any():
            chosen[explore] = self.rng.integers(0, self.actions.size, size=int(explore.sum()))
        gain = (alpha * self.actions[chosen]).sum(axis=1)
        lo, hi = self.bounds
        inc = np.minimum(np.maximum(gain * self.error, lo), hi)
        if self.stale is not None:
            inc = np.where(self.stale, 0.0, inc)
        b = self.cfg.max_residual_mps
        new = np.minimum(np.maximum(self.residual + inc, -b), b)
        floor = (np.asarray(u_mpc, dtype=float) + new < 0.0) & (inc < 0.0)  # no wind-up at 0
        self.residual = np.where(floor, self.residual, new)
        self.pending = (alpha, chosen, self.stale)
        return np.maximum(np.asarray(u_mpc, dtype=float) + self.residual, 0.0)

    def observe(self, state, u_mpc, u_cmd, next_state, executed=None, measured=None, limited=None):
        realised = self.model.realised_command(state.v, next_state.a)
        alpha, chosen, stale = self.pending
        if executed is not None:
            realised = realised + (u_cmd - executed)
        error = u_mpc - realised
        fresh = np.ones(error.shape, bool) if measured is None else measured
        held = (u_cmd <= 0.0) & (error < 0.0)  # below a command at the speed floor
        fresh = fresh & ~held
        keep = fresh if stale is None else fresh & ~stale
        self.batch.append(
            (alpha[keep], chosen[keep], -np.abs(error[keep]), self.alpha(error[keep]))
        )
        self.error = np.where(fresh, error, self.error)
        self.stale = None if fresh.all() else ~fresh
        self.pending = None
        self.steps += 1
        if self.steps % self.every == 0:
            for alpha, chosen, reward, alpha_next in self.batch:
                for a, c, r, a_next in zip(alpha, chosen, reward, alpha_next, strict=True):
                    fuzzy_q_update(
                        self.q, a, c, float(r), a_next, self.cfg.learning_rate, self.cfg.discount
                    )
            self.greedy = np.argmax(self.q + self.tie, axis=1)
            self.batch.clear()


def mlp_loss_and_grad(params, x, y):
    """0.5 mean((f(x) - y)^2) of the ReLU MLP with ``params`` [W1, b1, W2, b2, ...] and its
    gradient, by BLAS products (``@``): the textbook backward pass."""
    acts = [x[:, None]]
    layers = len(params) // 2
    for j in range(layers):
        z = acts[-1] @ params[2 * j] + params[2 * j + 1]
        acts.append(np.maximum(z, 0.0) if j < layers - 1 else z)
    diff = acts[-1][:, 0] - y
    grads = [np.empty(0)] * len(params)
    g = (diff / x.size)[:, None]
    for j in reversed(range(layers)):
        grads[2 * j] = acts[j].T @ g
        grads[2 * j + 1] = g.sum(axis=0)
        if j > 0:
            g = (g @ params[2 * j].T) * (acts[j] > 0)
    return 0.5 * float(np.mean(diff * diff)), grads


def textbook_adam(params, x, y, iterations, lr, state=None):
    """Full-batch Adam (0.9, 0.999, 1e-8) on :func:`mlp_loss_and_grad`, one parameter array at
    a time; ``params`` updated in place. ``state`` ([m..., v..., t]) carries over between calls;
    returns (the last loss computed, state)."""
    b1, b2, eps = 0.9, 0.999, 1e-8
    if state is None:
        state = [[np.zeros_like(p) for p in params], [np.zeros_like(p) for p in params], 0]
    m, v, t = state
    loss = np.nan
    for _ in range(iterations):
        loss, grads = mlp_loss_and_grad(params, x, y)
        t += 1
        for p, g, mj, vj in zip(params, grads, m, v, strict=True):
            mj[...] = b1 * mj + (1 - b1) * g
            vj[...] = b2 * vj + (1 - b2) * g * g
            p -= lr * (mj / (1 - b1**t)) / (np.sqrt(vj / (1 - b2**t)) + eps)
    return loss, [m, v, t]
