"""A run's BLAS threads (PERL_SUMO_BLAS_THREADS) and its worst control step in RunResult.timing."""

import numpy as np
import pytest
from threadpoolctl import threadpool_info

import perl_sumo as ps
from perl_sumo.errors import ConfigError
from perl_sumo.experiments import runner
from perl_sumo.experiments.threads import blas_threads, run_threads


def test_blas_threads_default_override_and_bad_values(monkeypatch):
    monkeypatch.delenv("PERL_SUMO_BLAS_THREADS", raising=False)
    assert blas_threads() == 1
    monkeypatch.setenv("PERL_SUMO_BLAS_THREADS", "3")
    assert blas_threads() == 3
    monkeypatch.setenv("PERL_SUMO_BLAS_THREADS", "all")
    assert blas_threads() is None
    for bad in ("0", "-2", "two"):
        monkeypatch.setenv("PERL_SUMO_BLAS_THREADS", bad)
        with pytest.raises(ConfigError, match="PERL_SUMO_BLAS_THREADS"):
            blas_threads()


def test_a_run_sees_one_blas_thread(monkeypatch):
    monkeypatch.delenv("PERL_SUMO_BLAS_THREADS", raising=False)
    blas = [p for p in threadpool_info() if p["user_api"] == "blas"]
    if not blas:
        pytest.skip("no BLAS library loaded")
    with run_threads():
        assert {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"} == {1}
    assert [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"] == [
        p["num_threads"] for p in blas
    ]


def test_worst_step_is_the_slowest_control_step(monkeypatch):
    """A residual that sleeps 30 ms on step 7 only: that step is the worst, at t = 0.7 s."""
    cfg = ps.load_config("scenarios.yaml")
    scenario = cfg.scenario("paper-s2")
    make = runner.make_residual

    def slow_on_step_7(*args, **kwargs):
        learner = make(*args, **kwargs)
        command, calls = learner.command, [0]

        def command_slow(u, view):
            calls[0] += 1
            if calls[0] == 8:
                import time

                time.sleep(0.03)
            return command(u, view)

        learner.command = command_slow
        return learner

    monkeypatch.setattr(runner, "make_residual", slow_on_step_7)
    result = runner.run(scenario, "mpc+q", cfg.error("affine"), seed=0)
    timing = result.timing
    assert 0.03 <= timing["worst_step_s"] <= timing["residual"] + timing["mpc"] + 1.0
    assert np.isclose(timing["worst_step_time_s"], 7 * scenario.dt_s)
