"""Which departing vehicles are CAVs: named by their route-file vType, or drawn at the
scenario's share from a seeded stream of their own.

The stream is the run's seed tagged with :data:`CAV_STREAM_TAG` (:func:`cav_rng`), so drawing
CAVs changes no other random draw of the run (actuation noise, learners, links, the background
demand's). One uniform is drawn per departing vehicle that is not a CAV by vType, in SUMO's
departure order (deterministic for a SUMO seed), while the share is above 0; ``share: 0`` draws
nothing.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from perl_sumo.scenario.sumo_block import CavConfig

CAV_STREAM_TAG = 0x20CA5
"""Appended to the run's seed to seed the CAV stream (an entropy of its own)."""


def cav_rng(seed: int) -> np.random.Generator:
    """The CAV stream of the run's ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([seed, CAV_STREAM_TAG]))


class CavDraw:
    """Tags departing vehicles as CAVs (module doc) with draws from ``rng``."""

    def __init__(self, cfg: CavConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.named = frozenset(cfg.vtypes)
        self.drawn = 0
        """Vehicles drawn for so far (the share's denominator)."""

    def pick(self, departed: Iterable[tuple[str, str]]) -> list[tuple[str, bool]]:
        """The CAVs among the ``departed`` (id, vType) pairs, in their order, each with
        whether it was drawn (``True``: switch it to the CAV vType) or named by its vType."""
        share, out = self.cfg.share, []
        for vid, vtype in departed:
            if vtype in self.named:
                out.append((vid, False))
            elif share > 0.0:
                self.drawn += 1
                if self.rng.random() < share:
                    out.append((vid, True))
        return out
