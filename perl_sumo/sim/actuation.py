"""Injected actuation error between the (residual-corrected) speed command and the vehicle.

``u_a = c0 + c1 u + c2 u^2 + x`` with ``x ~ N(0, noise_std^2)`` drawn from the run's seeded
generator (NOTES items 7-8: the error acts on the speed command; 0.3 is read as the standard
deviation). Presets are in :data:`perl_sumo.scenario.schema.ERROR_PRESETS`.
"""

from __future__ import annotations

import numpy as np

from perl_sumo.scenario.schema import ErrorModel


class ActuationError:
    """Applies an :class:`ErrorModel` to speed commands."""

    def __init__(self, model: ErrorModel, rng: np.random.Generator):
        self.model = model
        self.rng = rng

    def deterministic(self, u: np.ndarray) -> np.ndarray:
        """The polynomial part c0 + c1 u + c2 u^2 [m/s]."""
        m = self.model
        return m.c0 + m.c1 * u + m.c2 * u * u

    def apply(self, u: np.ndarray) -> np.ndarray:
        """The actuated command: polynomial plus one noise draw per vehicle [m/s]."""
        u = np.asarray(u, dtype=float)
        out = self.deterministic(u)
        if self.model.noise_std_mps > 0:
            out = out + self.rng.normal(0.0, self.model.noise_std_mps, size=u.shape)
        return out

    def inverse(self, target: np.ndarray) -> np.ndarray:
        """The command whose polynomial part equals ``target`` (noise excluded).

        Takes the root of c2 u^2 + c1 u + c0 - target = 0 that reduces to the affine inverse as
        c2 -> 0; where no real root exists it returns the vertex (closest achievable).
        """
        m = self.model
        target = np.asarray(target, dtype=float)
        if m.c2 == 0.0:
            return (target - m.c0) / m.c1
        disc = np.maximum(m.c1 * m.c1 - 4.0 * m.c2 * (m.c0 - target), 0.0)
        # 2 (t - c0) / (c1 + sqrt(disc)) is the stable form of (-c1 + sqrt(disc)) / (2 c2).
        return 2.0 * (target - m.c0) / (m.c1 + np.sqrt(disc))
