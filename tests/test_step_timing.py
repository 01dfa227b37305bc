"""The run loop's part timings: sums and per-step figures from the clock stamps it takes."""

import numpy as np
import pytest

from perl_sumo import load_config
from perl_sumo.experiments.runner import run
from perl_sumo.experiments.step_timing import PARTS, loop_timing


def test_loop_timing_by_hand():
    # two steps: start, +ref, +mpc, +command, +error, +log, +plant, +learning
    stamps = [
        (0.0, 1.0, 4.0, 5.0, 6.0, 6.5, 9.0, 10.0),
        (12.0, 12.5, 13.0, 14.0, 14.5, 14.75, 20.0, 21.0),
    ]
    sums, per_step = loop_timing(stamps, end_s=22.0, dt_s=0.1)
    assert per_step["reference"].tolist() == [1.0, 0.5]
    assert per_step["mpc"].tolist() == [3.0, 0.5]
    assert per_step["residual"].tolist() == [2.0, 2.0]  # command + learning
    assert per_step["actuation"].tolist() == [1.0, 0.5]
    assert per_step["log"].tolist() == [0.5, 0.25]
    assert per_step["plant"].tolist() == [2.5, 5.25]
    assert per_step["other"].tolist() == [2.0, 1.0]  # until the next start / the loop's end
    assert sums == {
        "reference": 1.5,
        "mpc": 3.5,
        "residual": 4.0,
        "actuation": 1.5,
        "log": 0.75,
        "plant": 7.75,
        "steps": 2.0,
        "worst_step_s": 7.5,  # step 0: 10 - 0 - 2.5 (plant)
        "worst_step_time_s": 0.0,
    }
    none, empty = loop_timing([], end_s=1.0, dt_s=0.1)
    assert none["steps"] == 0.0 and none["worst_step_s"] == 0.0 and empty["other"].size == 0


def test_a_runs_step_timing_adds_up_to_its_timing():
    cfg = load_config("scenarios.yaml")
    r = run(cfg.scenario("paper-s1"), "mpc+q", cfg.error("affine"), seed=0)
    steps = int(r.timing["steps"])
    assert steps == 150 and set(r.step_timing) == {*PARTS, "other"}
    for part in PARTS:
        assert r.step_timing[part].size == steps
        assert r.step_timing[part].sum() == pytest.approx(r.timing[part], rel=1e-9)
        assert np.all(r.step_timing[part] >= 0.0)
    total = sum(r.step_timing[p].sum() for p in (*PARTS, "other"))
    assert total <= r.timing["loop"] and r.step_timing["other"].min() > 0.0
