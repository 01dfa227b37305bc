"""Residual learners, selected by name: ``none``, ``q``, ``nn`` and the ``oracle`` ceiling."""

from __future__ import annotations

import numpy as np

from perl_sumo.control.residual.base import NoResidual, Residual
from perl_sumo.control.residual.fuzzy_q import FuzzyQResidual
from perl_sumo.control.residual.mlp import MLPResidual
from perl_sumo.control.residual.oracle import KnownError, OracleResidual
from perl_sumo.platoon.model import platoon_model
from perl_sumo.scenario.schema import Scenario

LEARNERS = ("none", "q", "nn", "oracle")


def make_residual(
    name: str, scenario: Scenario, error: KnownError, rng: np.random.Generator
) -> Residual:
    """The learner ``name`` for ``scenario``. Only ``oracle`` is given the injected ``error``."""
    model = platoon_model(scenario.dt_s, scenario.mpc_dynamics())  # the controller's own model
    lim, res = scenario.mpc.limits, scenario.residual
    if name == "none":
        return NoResidual()
    if name == "q":
        return FuzzyQResidual(
            res.q,
            scenario.followers,
            model,
            lim.a_min_mps2,
            lim.a_max_mps2,
            res.update_every_steps,
            rng,
        )
    if name == "nn":
        return MLPResidual(res.nn, model, lim.v_min_mps, lim.v_max_mps, res.update_every_steps, rng)
    if name == "oracle":
        return OracleResidual(error)
    raise ValueError(f"unknown residual learner '{name}' (valid: {', '.join(LEARNERS)})")


__all__ = ["LEARNERS", "Residual", "make_residual"]
