"""Injected actuation error between the (residual-corrected) speed command and the vehicle.

``u_a = c0 + c1 u + c2 u^2 + x`` with ``x ~ N(0, noise_std^2)`` drawn from the run's seeded
generator (NOTES items 7-8: the error acts on the speed command; 0.3 is read as the standard
deviation). Presets are in :data:`perl_sumo.scenario.schema.ERROR_PRESETS`. The coefficients may
differ per follower (``per_vehicle``) and change in time (``schedule``, ``drift_per_s``):
:meth:`ActuationError.coefficients` gives those in force at a time.
"""

from __future__ import annotations

import numpy as np

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.schema import ErrorModel

SEGMENT_TOL_S = 1e-9
"""A schedule segment starting at ``t_start_s`` is in force from ``t_start_s`` despite the
rounding of the step times ``k dt`` [s]."""


class ActuationError:
    """Applies an :class:`ErrorModel` to speed commands.

    ``n_followers`` and ``duration_s`` are needed by a ``per_vehicle``, scheduled or drifting
    error (checked here: one row per follower, c1 > 0 and c2 >= 0 over the whole run).
    """

    def __init__(
        self,
        model: ErrorModel,
        rng: np.random.Generator,
        n_followers: int | None = None,
        duration_s: float | None = None,
        where: str = "error",
    ):
        self.model = model
        self.rng = rng
        self.constant = model.constant
        """Whether one polynomial holds for every follower all the time (the paper's case)."""
        if self.constant:
            return
        if n_followers is None or duration_s is None:
            raise ValueError("a varying error needs n_followers and duration_s")
        m = model
        if m.per_vehicle and len(m.per_vehicle) != n_followers:
            raise ConfigError(
                f"{where}: per_vehicle lists {len(m.per_vehicle)} errors but the platoon has "
                f"{n_followers} followers"
            )
        rows = m.per_vehicle or ((m.c0, m.c1, m.c2, m.noise_std_mps),) * n_followers
        self._base = np.array(rows, dtype=float).T  # (4, I): c0, c1, c2, std
        self._starts = np.array([row[0] for row in m.schedule])
        self._segments = [np.array(row[1:], dtype=float)[:, None] for row in m.schedule]
        self._drift = np.array([*m.drift_per_s, 0.0])[:, None]
        # The coefficients are linear in t between changes: check them where each piece ends.
        for t in [duration_s, *(self._starts - 2 * SEGMENT_TOL_S)]:
            c = self.coefficients(max(float(t), 0.0))
            if np.any(c[1] <= 0) or np.any(c[2] < 0):
                raise ConfigError(
                    f"{where}: the error at t={t:.1f} s has c1 <= 0 or c2 < 0 (a drift too "
                    f"strong for the run's duration)"
                )

    def coefficients(self, time_s: float) -> np.ndarray:
        """[c0, c1, c2, noise_std_mps] of each follower in force at ``time_s``, shape ``(4, I)``
        (``(4, 1)`` for a constant error)."""
        m = self.model
        if self.constant:
            return np.array([[m.c0], [m.c1], [m.c2], [m.noise_std_mps]])
        i = int(np.searchsorted(self._starts, time_s + SEGMENT_TOL_S, side="right")) - 1
        c = self._base if i < 0 else np.broadcast_to(self._segments[i], self._base.shape)
        late = time_s - m.drift_start_s
        return c + self._drift * late if late > 0 else c.copy()

    def deterministic(self, u: np.ndarray, time_s: float = 0.0) -> np.ndarray:
        """The polynomial part c0 + c1 u + c2 u^2 [m/s]."""
        if self.constant:
            m = self.model
            return m.c0 + m.c1 * u + m.c2 * u * u
        c0, c1, c2, _ = self.coefficients(time_s)
        return c0 + c1 * u + c2 * u * u

    def apply(self, u: np.ndarray, time_s: float = 0.0) -> np.ndarray:
        """The actuated command: polynomial plus one noise draw per vehicle [m/s]."""
        u = np.asarray(u, dtype=float)
        if self.constant:
            out = self.deterministic(u)
            std = self.model.noise_std_mps
            return out + self.rng.normal(0.0, std, size=u.shape) if std > 0 else out
        c0, c1, c2, std = self.coefficients(time_s)
        out = c0 + c1 * u + c2 * u * u
        return out + self.rng.normal(0.0, std, size=u.shape) if (std > 0).any() else out

    def inverse(self, target: np.ndarray, time_s: float = 0.0) -> np.ndarray:
        """The command whose polynomial part at ``time_s`` equals ``target`` (noise excluded).

        Takes the root of c2 u^2 + c1 u + c0 - target = 0 that reduces to the affine inverse as
        c2 -> 0; where no real root exists it returns the vertex (closest achievable).
        """
        target = np.asarray(target, dtype=float)
        if self.constant:
            m = self.model
            c0, c1, c2 = m.c0, m.c1, m.c2
            if c2 == 0.0:
                return (target - c0) / c1
        else:
            c0, c1, c2, _ = self.coefficients(time_s)
        disc = np.maximum(c1 * c1 - 4.0 * c2 * (c0 - target), 0.0)
        # 2 (t - c0) / (c1 + sqrt(disc)) is the stable form of (-c1 + sqrt(disc)) / (2 c2).
        return 2.0 * (target - c0) / (c1 + np.sqrt(disc))
