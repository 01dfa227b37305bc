"""The MPC step's data (X_k, U_{k-1}, the references, the leader's positions) in one buffer.

At I = 4, N = 20 a NumPy call costs 0.5-1.5 us whatever its size, about as much as the step's
arithmetic. Checking the four inputs one by one took four reductions (4.3 us, timeit); one copy
into a buffer and one reduction over it take 2.8 us, call included, and the buffer's views hand
the data on in the shapes the QP's arithmetic uses.
"""

from __future__ import annotations

import math

import numpy as np

_sum = np.add.reduce  # ndarray.sum without its Python wrapper (the same reduction)


class StepData:
    """The buffer of a platoon of ``n`` followers over a horizon of ``N`` steps; the views
    hold the last :meth:`load`'s data until the next one."""

    def __init__(self, n: int, N: int):
        self._buf = np.empty(3 * n + n + 3 * n * N + N)
        self.x = self._buf[: 3 * n].reshape(3, n)
        """X_k as (3, I): positions, speeds, accelerations."""
        self.u_prev = self._buf[3 * n : 4 * n]
        """U_{k-1}, (I,)."""
        self.ref = self._buf[4 * n : 4 * n + 3 * n * N].reshape(N, 3, n)
        """The references of X_{k+1..k+N} as (N, 3, I)."""
        self.leader_p = self._buf[4 * n + 3 * n * N :]
        """The leader's predicted positions at t_{k+1..k+N}, (N,)."""

    def load(
        self, x: np.ndarray, u_prev: np.ndarray, ref: np.ndarray, leader_p: np.ndarray
    ) -> bool:
        """Copy the step's data in (``x`` (3I,), ``u_prev`` (I,), ``ref`` (N, 3I), ``leader_p``
        (N,)); whether all of it is finite: a NaN or inf anywhere makes the sum NaN or inf."""
        np.concatenate((x, u_prev, ref.reshape(-1), leader_p), out=self._buf)
        return math.isfinite(_sum(self._buf))
