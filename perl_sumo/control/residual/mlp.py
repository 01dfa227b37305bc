"""The ``nn`` residual baseline: a ReLU MLP in plain numpy, pre-trained to the identity.

The network maps the speed the MPC wants realised to the command to send. It learns that
inverse from measured pairs (realised command -> command sent), pooled over the followers and
refitted with full-batch Adam every ``update_every_steps`` on everything collected in the run,
up to ``max_pairs`` pairs; beyond, on a uniform random sample of them all (reservoir sampling).
Inputs and outputs are scaled by the speed limits to about [-1, 1]. Over a real link the pairs
are (realised command -> the command the vehicle acted on), and only measured transitions count
(see :meth:`perl_sumo.control.residual.base.Residual.observe`); steps whose acceleration the
vehicle's limits clipped are left out (the pair would teach it the limit as the actuator's
inverse: on 30 s of the sinusoidal leader with the affine error it drove one seed's CAE_p from
about 300 to 77712).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from perl_sumo.platoon.model import VehicleModel
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.settings import MLPConfig


class MLP:
    """Fully connected 1 -> hidden... -> 1 network with ReLU and a linear output."""

    def __init__(self, hidden: tuple[int, ...], rng: np.random.Generator):
        sizes = (1, *hidden, 1)
        drawn: list[np.ndarray] = []
        for fan_in, fan_out in itertools.pairwise(sizes):
            drawn.append(rng.normal(0.0, np.sqrt(2.0 / fan_in), (fan_in, fan_out)))
            drawn.append(np.zeros(fan_out))
        # Every parameter is a view into one flat vector, so Adam updates them all in one
        # vectorised pass (element by element the same arithmetic as one array at a time).
        self._flat = np.concatenate([p.ravel() for p in drawn])
        self.params: list[np.ndarray] = []
        start = 0
        for p in drawn:
            self.params.append(self._flat[start : start + p.size].reshape(p.shape))
            start += p.size
        self._mv = np.zeros((2, self._flat.size))  # Adam's first and second moments
        self._m, self._v = self._mv
        self._t = 0

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Outputs for inputs ``x`` of shape ``(n,)``; shape ``(n,)``."""
        h = x[:, None]
        layers = len(self.params) // 2
        for j in range(layers):
            h = h @ self.params[2 * j] + self.params[2 * j + 1]
            if j < layers - 1:
                h = np.maximum(h, 0.0)
        return h[:, 0]

    def loss_and_grad(self, x: np.ndarray, y: np.ndarray) -> tuple[float, list[np.ndarray]]:
        """Mean squared error 0.5 mean((f(x) - y)^2) and its gradient w.r.t. every parameter."""
        diff, grads = self._residual_and_grad(x, y)
        return 0.5 * float(np.mean(diff * diff)), grads

    def _residual_and_grad(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, list]:
        """f(x) - y and the loss's gradient w.r.t. every parameter."""
        acts = [x[:, None]]
        layers = len(self.params) // 2
        for j in range(layers):
            z = acts[-1] @ self.params[2 * j] + self.params[2 * j + 1]
            acts.append(np.maximum(z, 0.0) if j < layers - 1 else z)
        diff = acts[-1][:, 0] - y
        grads: list[np.ndarray] = [np.empty(0)] * len(self.params)
        g = (diff / x.size)[:, None]
        for j in reversed(range(layers)):
            grads[2 * j] = acts[j].T @ g
            grads[2 * j + 1] = g.sum(axis=0)
            if j > 0:
                g = (g @ self.params[2 * j].T) * (acts[j] > 0)
        return diff, grads

    def fit(self, x: np.ndarray, y: np.ndarray, iterations: int, lr: float) -> float:
        """Full-batch Adam for ``iterations`` steps; returns the final loss.

        The arithmetic of :meth:`loss_and_grad` and Adam, bit for bit. The gradient comes the
        fast way (:meth:`_fast_gradient`) if its first one equals the plain one, else as
        :meth:`loss_and_grad` computes it (:meth:`_buffered_gradient`): the fast way
        rounds as the plain one only where BLAS adds each inner product's terms one after
        another, and which kernel BLAS takes depends on the machine and the shapes (OpenBLAS
        0.3.31's AVX-512 kernels do for the paper's 16-wide layers from 2 to 3676 pairs, its
        Haswell kernels beyond 2 pairs do not). Only the zeros' signs may differ, and they reach
        no parameter: a product with a zero is a zero, a sum with a nonzero term ignores them,
        and Adam's moments, from +0, never hold a -0. A one-wide layer makes products
        matrix-vector ones, which round otherwise, and below 64 pairs a sum in another order
        often rounds alike, so that one gradient need not show another kernel (some fits of
        8- and 9-wide layers on 3 to 22 pairs passed the check and differed later): those run
        the buffered way.
        """
        if iterations < 1:
            return float("nan")  # no step: no loss measured, as before
        wide = min((w.shape[1] for w in self.params[0:-2:2]), default=0) > 1
        fast = x.size >= 64 and wide
        if fast:
            g, diff, gradient = self._fast_gradient(x, y)
            gradient()
            plain = np.concatenate([q.ravel() for q in self._residual_and_grad(x, y)[1]])
            fast = np.array_equal(g, plain)
        if not fast:
            g, diff, gradient = self._buffered_gradient(x, y)
            gradient()
        return self._adam(g, diff, gradient, iterations, lr)

    def _adam(
        self,
        g: np.ndarray,
        diff: np.ndarray,
        gradient: Callable[[], None],
        iterations: int,
        lr: float,
    ) -> float:
        """Adam's steps on the gradient ``gradient()`` writes into ``g`` (already there for the
        first), its two moments as the two rows of one array, each row its own coefficients:
        textbook Adam's arithmetic, element by element, without allocating."""
        b1, b2, eps = 0.9, 0.999, 1e-8
        p, mv = self._flat, self._mv
        coef, decay = np.array([[1 - b1], [1 - b2]]), np.array([[b1], [b2]])
        step = np.empty_like(mv)
        step_m, step_v = step
        for k in range(iterations):
            if k:
                gradient()
            self._t += 1
            # m = b1 m + (1 - b1) g and v = b2 v + ((1 - b2) g) g, both rows at once
            np.multiply(coef, g, out=step)
            step_v *= g
            mv *= decay
            mv += step
            # p -= lr (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)
            np.divide(mv, np.array([[1 - b1**self._t], [1 - b2**self._t]]), out=step)
            step_m *= lr
            np.sqrt(step_v, out=step_v)
            step_v += eps
            step_m /= step_v
            p -= step_m
        return 0.5 * float(np.mean(diff * diff))  # the loss before the last step, as before

    def _fast_gradient(
        self, x: np.ndarray, y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, Callable[[], None]]:
        """The loss's gradient at the current parameters, laid out as they are, and ``f(x) - y``,
        written by the function returned beside them into buffers allocated here once: the
        arithmetic of :meth:`loss_and_grad` in fewer and cheaper numpy calls.

        Each layer's weights and bias lie one after the other in the flat parameter vector, so
        they are one ``(fan_in + 1, fan_out)`` matrix ``[W; b]`` (as are their gradients), and
        each layer's input carries a column of ones. Then one matmul gives ``h @ W + b`` and
        one gives ``[h 1].T @ g``, the weights' gradient and the bias's, ``sum(g, axis=0)``:
        a BLAS kernel that adds the products in order, by fused multiply-adds, adds the bias
        (``fma(1, b, s) = s + b``) after the products and sums the bias gradient row after
        row, as numpy's sum over axis 0 does. These replace broadcasting ops that ran one
        inner loop per pair, and ReLU takes an array of zeros (a scalar 0 runs numpy's slow
        loop). Kept as in the plain way: the output layer's products on a contiguous input and
        its bias added after (a matrix-vector kernel sums in another order), the pairwise sum
        of its bias gradient, and the first layer's weights' gradient, a vector-matrix product
        there.
        """
        p, n = self._flat, x.size
        g = np.empty_like(p)
        wb, g_wb, start = [], [], 0  # each layer's [W; b], in p and in g
        for w in self.params[0::2]:
            shape, stop = (w.shape[0] + 1, w.shape[1]), start + w.size + w.shape[1]
            wb.append(p[start:stop].reshape(shape))
            g_wb.append(g[start:stop].reshape(shape))
            start = stop
        # Each fused layer's input with its ones column: [x 1], [h_1 1], ...; the last hidden
        # layer's output without, as the output layer's products take it.
        ins = [np.ones((n, m.shape[0])) for m in wb[:-1]]
        ins[0][:, 0] = x
        outs = [*ins[1:], np.empty((n, wb[-1].shape[0] - 1))]
        acts = [o[:, : m.shape[1]] for o, m in zip(outs, wb, strict=False)]
        zeros = [np.zeros_like(o) for o in outs]
        masks = [np.empty(o.shape, bool) for o in outs]
        grads = [np.zeros(o.shape) for o in outs]  # [dloss/dh 0]: ReLU's mask keeps the 0s
        g_acts = [d[:, : m.shape[1]] for d, m in zip(grads, wb, strict=False)]
        w_out, b_out, g_out = wb[-1][:-1], wb[-1][-1], g_wb[-1]
        out, diff, grad = np.empty((n, 1)), np.empty(n), np.empty((n, 1))
        # [grad 0] @ [W_out.T; 0]: the outer product grad W_out.T, each entry fma(0, 0, g w)
        grad_0, w_out_0 = np.zeros((n, 2)), np.zeros((2, w_out.shape[0]))
        x_t = x[:, None].T

        def gradient() -> None:
            for j, o in enumerate(outs):  # [h 1] @ [W; b], then ReLU (the ones stay)
                np.matmul(ins[j], wb[j], out=acts[j])
                np.maximum(o, zeros[j], out=o)
            np.matmul(acts[-1], w_out, out=out)
            np.add(out, b_out, out=out)
            np.subtract(out[:, 0], y, out=diff)
            np.divide(diff, n, out=grad[:, 0])  # as (diff / n)[:, None]
            np.matmul(acts[-1].T, grad, out=g_out[:-1])
            np.add.reduce(grad, axis=0, out=g_out[-1])
            grad_0[:, 0] = grad[:, 0]
            w_out_0[0] = w_out[:, 0]
            np.matmul(grad_0, w_out_0, out=g_acts[-1])
            for j in reversed(range(len(outs))):  # ReLU's mask, [h 1].T @ g, then g @ W.T
                np.greater(outs[j], 0, out=masks[j])
                np.multiply(grads[j], masks[j], out=grads[j])
                np.matmul(ins[j].T, g_acts[j], out=g_wb[j])
                if j:
                    np.matmul(g_acts[j], wb[j][:-1].T, out=g_acts[j - 1])
            np.matmul(x_t, g_acts[0], out=g_wb[0][:1])  # a vector-matrix product, as the plain way

        return g, diff, gradient

    def _buffered_gradient(
        self, x: np.ndarray, y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, Callable[[], None]]:
        """As :meth:`_fast_gradient`, with :meth:`loss_and_grad`'s operations one by one, on
        its layouts (the products BLAS rounds alike on any machine), into buffers allocated
        here once: the gradient straight into one flat vector laid out as the parameters."""
        n = x.size
        g = np.empty_like(self._flat)
        g_parts, start = [], 0
        for q in self.params:
            g_parts.append(g[start : start + q.size].reshape(q.shape))
            start += q.size
        weights, biases = self.params[0::2], self.params[1::2]
        layers = len(weights)
        acts = [x[:, None], *(np.empty((n, w.shape[1])) for w in weights)]
        # Per layer: input, weights, bias, output, whether 1-wide in (an outer product: each
        # entry one product, exactly as the matmul's) and whether ReLU follows.
        forward = [
            (acts[j], w, biases[j], acts[j + 1], w.shape[0] == 1, j < layers - 1)
            for j, w in enumerate(weights)
        ]
        # Backward, last layer first: input, the gradient's parts, and (but for the first
        # layer) the weights' transpose, whether 1-wide out, buffers for the gradient at the
        # input and for ReLU's mask.
        backward = [
            (
                acts[j],
                g_parts[2 * j],
                g_parts[2 * j + 1],
                weights[j].T,
                weights[j].shape[1] == 1,
                np.empty((n, weights[j].shape[0])) if j else None,
                np.empty((n, weights[j].shape[0]), bool) if j else None,
            )
            for j in reversed(range(layers))
        ]
        diff, out_grad = np.empty(n), np.empty(n)

        def gradient() -> None:
            for h, w, b, z, outer, relu in forward:  # h @ W + b, ReLU on the hidden layers
                (np.multiply if outer else np.matmul)(h, w, out=z)
                z += b
                if relu:
                    np.maximum(z, 0.0, out=z)
            np.subtract(acts[-1][:, 0], y, out=diff)
            grad = np.divide(diff, n, out=out_grad)[:, None]  # as (diff / n)[:, None]
            for h, g_w, g_b, w_t, outer, nxt, mask in backward:
                np.matmul(h.T, grad, out=g_w)
                np.sum(grad, axis=0, out=g_b)
                if nxt is not None:  # (g @ W.T) * (h > 0)
                    (np.multiply if outer else np.matmul)(grad, w_t, out=nxt)
                    np.greater(h, 0, out=mask)
                    np.multiply(nxt, mask, out=nxt)
                    grad = nxt

        return g, diff, gradient


class MLPResidual:
    """See the module docstring."""

    def __init__(
        self,
        cfg: MLPConfig,
        model: VehicleModel,
        v_min_mps: float,
        v_max_mps: float,
        update_every_steps: int,
        rng: np.random.Generator,
    ):
        self.cfg = cfg
        self.model = model
        self.update_every = update_every_steps
        self._mid = 0.5 * (v_min_mps + v_max_mps)
        self._half = 0.5 * (v_max_mps - v_min_mps)
        self.net = MLP(cfg.hidden, rng)
        grid = np.linspace(-1.0, 1.0, 201)
        self.pretrain_loss = self.net.fit(grid, grid, cfg.pretrain_epochs, cfg.learning_rate)
        self.rng = rng
        cap = cfg.max_pairs
        self._x = np.empty(cap if cap is not None else 256)  # the training set, in arrival order
        self._y = np.empty_like(self._x)
        self._filled = 0  # pairs in the training set
        self._seen = 0  # pairs measured in the run
        self._steps = 0

    def _scale(self, u: np.ndarray) -> np.ndarray:
        return (np.asarray(u, dtype=float) - self._mid) / self._half

    def predict(self, u_wanted: np.ndarray) -> np.ndarray:
        """The command the network sends for wanted realised speeds ``u_wanted`` [m/s]."""
        return self.net.forward(self._scale(u_wanted)) * self._half + self._mid

    def command(self, u_mpc: np.ndarray, state: PlatoonState) -> np.ndarray:
        return np.maximum(self.predict(u_mpc), 0.0)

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
        realised = self.model.realised_command(state.v, next_state.a)
        sent = u_cmd if executed is None else executed
        if measured is not None or limited is not None:
            keep = np.ones(realised.shape, bool) if measured is None else np.asarray(measured, bool)
            if limited is not None:  # a clipped acceleration is not the actuator's inverse
                keep = keep & ~np.asarray(limited, bool)
            realised, sent = realised[keep], np.asarray(sent)[keep]
        self._add(self._scale(realised), self._scale(sent))
        self._steps += 1
        if self._steps % self.update_every == 0:
            self.update()

    def _add(self, x: np.ndarray, y: np.ndarray) -> None:
        """Append one step's pairs; once the set holds ``max_pairs``, each new pair (the n-th
        of the run, from 0) replaces a uniformly drawn slot j of 0..n if j < max_pairs
        (Vitter's algorithm R, in arrival order within the step)."""
        m, cap = x.size, self.cfg.max_pairs
        room = (self._x.size if cap is None else cap) - self._filled
        if cap is None and m > room:  # no limit: grow
            grown = max(2 * self._x.size, self._filled + m)
            self._x = np.concatenate([self._x[: self._filled], np.empty(grown - self._filled)])
            self._y = np.concatenate([self._y[: self._filled], np.empty(grown - self._filled)])
            room = grown - self._filled
        k = min(m, room)
        self._x[self._filled : self._filled + k] = x[:k]
        self._y[self._filled : self._filled + k] = y[:k]
        self._filled += k
        if k < m:
            seen = self._seen + k + np.arange(m - k)  # each later pair's index in the run
            slot = self.rng.integers(0, seen + 1)
            hit = slot < cap
            self._x[slot[hit]] = x[k:][hit]  # in order: a later pair wins a shared slot
            self._y[slot[hit]] = y[k:][hit]
        self._seen += m

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The (scaled) training set: realised commands and the commands sent, in arrival
        order until ``max_pairs`` (then the reservoir's slots)."""
        return self._x[: self._filled], self._y[: self._filled]

    def update(self) -> None:
        """Refit on the training set (none yet: nothing to fit)."""
        if not self._filled:
            return
        x, y = self.pairs()
        self.net.fit(x, y, self.cfg.epochs_per_update, self.cfg.learning_rate)
