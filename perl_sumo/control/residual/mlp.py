"""The ``nn`` residual baseline: a ReLU MLP in plain numpy, pre-trained to the identity, with
the same arithmetic on every CPU (no BLAS: :class:`MLP`).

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
from collections import OrderedDict

import numpy as np

from perl_sumo.platoon.model import PlatoonModel, VehicleModel
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.settings import MLPConfig

ADAM_BETA1, ADAM_BETA2, ADAM_EPS = 0.9, 0.999, 1e-8
"""Adam's decay rates of the first and second moments, and the denominator's epsilon."""


class MLP:
    """Fully connected 1 -> hidden... -> 1 network with ReLU and a linear output.

    Every sum is taken in an order fixed by this code, not by a BLAS kernel: a layer's product
    is an elementwise product followed by NumPy's reduction over one axis (``np.add.reduce``:
    the same additions in the same order on every CPU, no fused multiply-add), and Adam is
    elementwise. A BLAS matrix product adds its terms in an order (and with fused multiply-adds)
    that depends on the kernel the CPU selects, and full-batch Adam amplifies those last-bit
    differences: with BLAS products, a paper run's CAE_p differed by several per cent from
    one OpenBLAS kernel to another (results/README.md). Activations are kept feature-major,
    ``(width, n)``, so that each reduction runs over contiguous memory.
    """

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
        self._t = 0
        self._weights, self._biases = self.params[0::2], self.params[1::2]

    @property
    def shapes(self) -> tuple[tuple[int, ...], ...]:
        """Each parameter's shape, in :attr:`params` order."""
        return tuple(p.shape for p in self.params)

    @property
    def flat(self) -> np.ndarray:
        """Every parameter in one vector (the parameters are views into it)."""
        return self._flat

    @property
    def moments(self) -> np.ndarray:
        """Adam's first and second moments of every parameter, shape ``(2, parameters)``."""
        return self._mv

    @property
    def adam_steps(self) -> int:
        """Adam steps taken so far (its bias correction's t)."""
        return self._t

    def restore(self, flat: np.ndarray, moments: np.ndarray, adam_steps: int) -> None:
        """Set the parameters, Adam's moments and step count (copied in place)."""
        self._flat[:] = flat
        self._mv[:] = moments
        self._t = int(adam_steps)

    @property
    def weights(self) -> list[np.ndarray]:
        """Each layer's weights W (fan_in, fan_out), first layer first (views)."""
        return self._weights

    @property
    def biases(self) -> list[np.ndarray]:
        """Each layer's bias (fan_out,), first layer first (views)."""
        return self._biases

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Outputs for inputs ``x`` of shape ``(n,)``; shape ``(n,)``."""
        h = np.asarray(x, dtype=float).reshape(1, -1)
        last = len(self._weights) - 1
        for j, (w, b) in enumerate(zip(self._weights, self._biases, strict=True)):
            h = _layer(w, b, h, relu=j < last)
        return h[0]

    def loss_and_grad(self, x: np.ndarray, y: np.ndarray) -> tuple[float, list[np.ndarray]]:
        """Mean squared error 0.5 mean((f(x) - y)^2) and its gradient w.r.t. every parameter
        (the same layout as :attr:`params`)."""
        work = _Pass(self, np.asarray(x, dtype=float))
        diff = work.gradient(np.asarray(y, dtype=float))
        grads = [g.copy() for g in work.grads]
        return 0.5 * float(np.mean(diff * diff)), grads

    def fit(self, x: np.ndarray, y: np.ndarray, iterations: int, lr: float) -> float:
        """Full-batch Adam (:data:`ADAM_BETA1`, :data:`ADAM_BETA2`, :data:`ADAM_EPS`) for
        ``iterations`` steps on the loss of :meth:`loss_and_grad`; returns the loss before the
        last step (NaN for no step)."""
        if iterations < 1:
            return float("nan")
        work = _Pass(self, np.asarray(x, dtype=float))
        y = np.asarray(y, dtype=float)
        b1, b2, eps = ADAM_BETA1, ADAM_BETA2, ADAM_EPS
        p, mv, g = self._flat, self._mv, work.flat_grad
        coef, decay = np.array([[1 - b1], [1 - b2]]), np.array([[b1], [b2]])
        step = np.empty_like(mv)
        step_m, step_v = step
        diff = y
        for _ in range(iterations):
            diff = work.gradient(y)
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
        return 0.5 * float(np.mean(diff * diff))


def _layer(
    w: np.ndarray,
    b: np.ndarray,
    h: np.ndarray,
    relu: bool,
    prod: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """One layer on inputs ``h`` (fan_in, n): ``relu?(sum_k W[k, j] h[k, i] + b[j])`` as
    (fan_out, n), the products W[k, j] h[k, i] laid out (fan_in, fan_out, n) and added over k in
    order (into ``prod`` and ``out`` where given)."""
    prod = np.multiply(w[:, :, None], h[:, None, :], out=prod)
    z = np.add.reduce(prod, axis=0, out=out)
    z += b[:, None]
    if relu:
        np.maximum(z, 0.0, out=z)
    return z


class _Pass:
    """One network's forward and backward pass on ``n`` inputs, into buffers allocated once:
    activations ``(width, n)``, the products of each layer ``(fan_in, fan_out, n)``, and the
    gradient laid out as the network's flat parameter vector."""

    def __init__(self, net: MLP, x: np.ndarray):
        n = x.size
        self.net = net
        self.acts = [x.reshape(1, n)] + [np.empty((w.shape[1], n)) for w in net.weights]
        """Each layer's input (feature-major), then the network's output (1, n)."""
        self.prods = [np.empty((w.shape[0], w.shape[1], n)) for w in net.weights]
        """Products of each layer, forward: W[k, j] h[k, i] at [k, j, i]."""
        self.backs = [np.empty((w.shape[1], w.shape[0], n)) for w in net.weights]
        """Products of each layer, backward: W[k, j] g[j, i] at [j, k, i]."""
        self.masks = [np.empty((w.shape[0], n), dtype=bool) for w in net.weights]
        self.deltas = [np.empty((w.shape[1], n)) for w in net.weights]
        """The loss's gradient at each layer's output (feature-major)."""
        self.flat_grad = np.empty_like(net.flat)
        self.grads: list[np.ndarray] = []
        start = 0
        for q in net.params:
            self.grads.append(self.flat_grad[start : start + q.size].reshape(q.shape))
            start += q.size
        self.diff = np.empty(n)

    def forward(self) -> np.ndarray:
        """The network's output (1, n) at the current parameters; the activations kept."""
        last, acts = len(self.prods) - 1, self.acts
        for j, (w, b) in enumerate(zip(self.net.weights, self.net.biases, strict=True)):
            _layer(w, b, acts[j], j < last, self.prods[j], acts[j + 1])
        return acts[-1]

    def gradient(self, y: np.ndarray) -> np.ndarray:
        """Write the loss's gradient at the current parameters into :attr:`flat_grad`;
        return ``f(x) - y``."""
        out = self.forward()
        n = y.size
        np.subtract(out[0], y, out=self.diff)
        delta = self.deltas[-1]
        np.divide(self.diff, n, out=delta[0])
        weights = self.net.weights
        for j in reversed(range(len(weights))):
            h, delta = self.acts[j], self.deltas[j]
            g_w, g_b, prod = self.grads[2 * j], self.grads[2 * j + 1], self.prods[j]
            np.multiply(h[:, None, :], delta[None, :, :], out=prod)
            np.add.reduce(prod, axis=2, out=g_w)  # sum over the pairs
            np.add.reduce(delta, axis=1, out=g_b)
            if j:  # the gradient at this layer's input, through the previous layer's ReLU
                back, below = self.backs[j], self.deltas[j - 1]
                np.multiply(weights[j].T[:, :, None], delta[:, None, :], out=back)
                np.add.reduce(back, axis=0, out=below)  # sum over the outputs j, in order
                np.greater(h, 0.0, out=self.masks[j])
                below *= self.masks[j]
        return self.diff


PRETRAIN_POINTS = 201
"""The identity pre-training's inputs: this many evenly spaced points on [-1, 1] [-]."""
PRETRAINED_KEPT = 32
"""Pre-trained networks remembered per process (:func:`pretrain_identity`) [-]."""
_pretrained: OrderedDict[tuple, tuple[np.ndarray, np.ndarray, int, float]] = OrderedDict()


def pretrain_identity(net: MLP, epochs: int, lr: float) -> float:
    """Fit ``net`` to the identity on :data:`PRETRAIN_POINTS` points of [-1, 1] by ``epochs``
    Adam steps (:meth:`MLP.fit`); return the loss.

    The result is a function of the network's initial parameters, ``epochs`` and ``lr`` alone,
    so it is remembered (the last :data:`PRETRAINED_KEPT`): the runs of one seed start from the
    same drawn network (the learner's generator is the seed's), and a batch or Table 1 runs
    every scenario and error of a seed. A remembered fit is the fit itself, bit for bit.
    """
    key = (net.shapes, net.flat.tobytes(), epochs, lr)
    if key not in _pretrained:
        grid = np.linspace(-1.0, 1.0, PRETRAIN_POINTS)
        loss = net.fit(grid, grid, epochs, lr)
        _pretrained[key] = (net.flat.copy(), net.moments.copy(), net.adam_steps, loss)
        if len(_pretrained) > PRETRAINED_KEPT:
            _pretrained.popitem(last=False)
    flat, moments, steps, loss = _pretrained[key]
    _pretrained.move_to_end(key)
    net.restore(flat, moments, steps)
    return loss


class MLPResidual:
    """See the module docstring."""

    def __init__(
        self,
        cfg: MLPConfig,
        model: VehicleModel | PlatoonModel,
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
        self.pretrain_loss = pretrain_identity(self.net, cfg.pretrain_epochs, cfg.learning_rate)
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
        if k < m and cap is not None:  # (only a bounded set is ever full)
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
