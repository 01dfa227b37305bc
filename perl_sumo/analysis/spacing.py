"""Spacing errors and their CAE/MAE under a given spacing policy: pure functions of a step log.

The error of follower i at t_k is its measured front-to-front spacing to its predecessor minus
the policy's desired spacing: ``spacing_m`` (constant), or ``s0 + L + h v_i`` with ``L`` its
predecessor's length and ``v_i`` the follower's *measured* speed (time gap). Every controller
can so be scored against a common policy and against its own, side by side:
:func:`policy_metrics` with both rules (:func:`common_rules`). CAE sums |error| over followers
and logged times, MAE is the maximum, as Table 1's metrics (:mod:`perl_sumo.analysis.metrics`);
rows without a spacing (NaN, e.g. after a run ended early) are left out.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from perl_sumo.scenario.schema import Scenario
from perl_sumo.scenario.spacing import SpacingRule


def spacing_error_m(steps: pd.DataFrame, policy: SpacingRule) -> np.ndarray:
    """Each follower row's spacing error under ``policy`` [m] (``vehicle >= 1``, log order):
    its spacing minus :meth:`~perl_sumo.scenario.spacing.SpacingRule.desired_m` at its measured
    speed behind its own predecessor's length."""
    f = steps[steps["vehicle"] >= 1]
    follower = f["vehicle"].to_numpy(dtype=int)
    lengths = policy.predecessor_lengths_m(int(follower.max()) if follower.size else 0)
    desired = policy.desired_m(f["v_mps"].to_numpy(dtype=float), lengths[follower - 1])
    return f["spacing_m"].to_numpy(dtype=float) - desired


def policy_metrics(steps: pd.DataFrame, *policies: SpacingRule) -> dict[str, float]:
    """``CAE_s_<kind>`` [m] and ``MAE_s_<kind>`` [m] of the spacing error under each of
    ``policies`` (kind ``constant`` or ``time_gap``; give each kind once)."""
    out: dict[str, float] = {}
    for policy in policies:
        if f"CAE_s_{policy.kind}" in out:
            raise ValueError(f"policy_metrics: two {policy.kind} policies given")
        error = np.abs(spacing_error_m(steps, policy))
        error = error[~np.isnan(error)]
        out[f"CAE_s_{policy.kind}"] = float(error.sum())
        out[f"MAE_s_{policy.kind}"] = float(error.max()) if error.size else float("nan")
    return out


def common_rules(scenario: Scenario) -> tuple[SpacingRule, SpacingRule]:
    """The constant rule at ``scenario.spacing_m`` and the time-gap rule with the scenario's
    ``spacing_policy`` s0 and h (its defaults when the scenario's policy is constant): score
    every run of a comparison against both."""
    rule = scenario.spacing_rule
    return rule.with_kind("constant"), rule.with_kind("time_gap")
