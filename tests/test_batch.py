"""Batches: parallel, resumable, loss-free; a failed run is recorded and retried alone."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from perl_sumo import load_config
from perl_sumo.experiments.batch import expand, run_batch

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight"


def _yaml(tmp_path, body):
    p = tmp_path / "b.yaml"
    p.write_text(
        "scenarios:\n  short:\n    duration_s: 3.0\n"
        "    sumo: {sumocfg: road/straight.sumocfg}\n" + body
    )
    return p


def _mtimes(out):
    return {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("*") if p.is_file()}


def test_two_runs_in_parallel_then_nothing_to_do(tmp_path):
    cfg = load_config(
        _yaml(
            tmp_path,
            "experiments:\n  e:\n    scenarios: [short]\n"
            "    controllers: [mpc, mpc+q]\n    plant: pointmass\n",
        )
    )
    out = tmp_path / "out"
    summary = run_batch(cfg, "e", out, jobs=2, progress=False)
    assert len(summary) == 2 and (summary["status"] == "ok").all()
    for rid in summary["run_id"]:
        rec = json.loads((out / "runs" / rid / "record.json").read_text())
        assert rec["config"]["seed"] == 0 and rec["versions"]["eclipse-sumo"]
        # 3 s at dt 0.1 s: 30 steps; the point-mass plant has no timing of its own
        assert set(rec["timing"]) == {"run"}
        assert rec["timing"]["run"]["steps"] == 30 and rec["outputs"] == {"steps": "steps.parquet"}
        assert rec["metrics"]["collisions"] == 0 and rec["metrics"]["cutins"] == 0
        steps = pd.read_parquet(out / "runs" / rid / "steps.parquet")
        assert rec["metrics"]["CAE_p"] == pytest.approx(
            (steps[steps.vehicle >= 1].p_m - steps[steps.vehicle >= 1].p_ref_m).abs().sum()
        )
    assert (out / "summary.csv").exists() and "| short |" in (out / "summary.md").read_text()
    before = _mtimes(out)
    again = run_batch(cfg, "e", out, jobs=2, progress=False)
    assert _mtimes(out) == before  # no run was simulated again
    pd.testing.assert_frame_equal(again, summary)


def test_failed_run_is_recorded_and_retried_alone(tmp_path):
    # The SUMO network folder is missing at first: the sumo run fails, the point-mass one not.
    cfg_path = _yaml(
        tmp_path,
        "experiments:\n  e:\n    scenarios: [short]\n"
        "    controllers: [mpc]\n    seeds: [0, 1]\n"
        '    sweep: [["vehicle.tau_s", [0.5]]]\n',
    )
    cfg = load_config(cfg_path)
    out = tmp_path / "out"
    summary = run_batch(cfg, "e", out, jobs=1, progress=False)
    assert summary["status"].str.startswith("failed: ConfigError").all()
    rec = json.loads((out / "runs" / summary["run_id"][0] / "record.json").read_text())
    assert "road/straight.sumocfg" in rec["status"] and "Traceback" in rec["message"]
    # A second experiment in the same folder that succeeds is untouched by the retry.
    cfg2 = load_config(
        _yaml(
            tmp_path,
            "experiments:\n  e:\n    scenarios: [short]\n"
            "    controllers: [mpc]\n    seeds: [0, 1]\n"
            '    sweep: [["vehicle.tau_s", [0.5]]]\n'
            "  p:\n    scenarios: [short]\n    plant: pointmass\n",
        )
    )
    ok = run_batch(cfg2, "p", out, progress=False)
    ok_times = {p: t for p, t in _mtimes(out).items() if ok["run_id"][0] in str(p)}
    assert run_batch(cfg2, "e", out, progress=False)["status"].str.startswith("failed").all()
    shutil.copytree(STRAIGHT, tmp_path / "road")
    retried = run_batch(cfg2, "e", out, retry_failed=True, progress=False)
    assert (retried["status"] == "ok").all()
    assert {p: t for p, t in _mtimes(out).items() if ok["run_id"][0] in str(p)} == ok_times
    assert (out / "runs" / retried["run_id"][0] / "fcd.xml").stat().st_size > 1000


def test_sweep_and_hash_identify_runs(tmp_path):
    cfg = load_config(
        _yaml(
            tmp_path,
            "experiments:\n  e:\n    scenarios: [short]\n"
            "    controllers: [mpc]\n    seeds: [0, 1]\n"
            '    sweep: [["vehicle.tau_s", [0.5, 0.7]], '
            '["mpc.horizon", [10]]]\n    plant: pointmass\n',
        )
    )
    specs = expand(cfg, "e")
    assert len(specs) == 4 and len({s.run_id for s in specs}) == 4
    assert {s.scenario.vehicle.tau_s for s in specs} == {0.5, 0.7}
    assert {s.scenario.mpc.horizon for s in specs} == {10}
    assert [s.run_id for s in expand(cfg, "e")] == [s.run_id for s in specs]  # stable


def _published(out):
    """Finished runs' records (not those inside a ``.partial`` folder)."""
    return [p for p in (out / "runs").glob("*/record.json") if not p.parent.name.startswith(".")]


def test_killed_batch_resumes_without_corrupt_files(tmp_path):
    cfg = _yaml(
        tmp_path,
        "experiments:\n  e:\n    scenarios: [short]\n"
        "    controllers: [mpc, mpc+q, mpc+nn]\n    seeds: [0, 1]\n"
        "    plant: pointmass\n",
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "perl_sumo.cli", "batch", str(cfg), "--out", str(out)]
    proc = subprocess.Popen(
        cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 60
    while time.time() < deadline and not _published(out):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the batch and its worker, mid-run
    proc.wait()
    done_before = len(_published(out))
    assert 1 <= done_before < 6
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    records = list((out / "runs").glob("*/record.json"))
    assert len(records) == 6 and not list((out / "runs").glob(".*.partial"))
    for rec in records:
        assert json.loads(rec.read_text())["status"] == "ok"
        assert len(pd.read_parquet(rec.parent / "steps.parquet")) == 31 * 5


def test_local_workers_get_one_blas_thread_and_the_environment_is_restored(monkeypatch):
    import os

    from perl_sumo.experiments.batch import BLAS_THREADS, _single_threaded_children

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")  # the user's own setting is kept
    with _single_threaded_children():
        assert os.environ["OMP_NUM_THREADS"] == "1"
        assert os.environ["OPENBLAS_NUM_THREADS"] == "3"
        assert all(k in os.environ for k in BLAS_THREADS)
    assert "OMP_NUM_THREADS" not in os.environ and os.environ["OPENBLAS_NUM_THREADS"] == "3"


TIMED = ("solve_time_s", "qp_time_s")
"""Step-log columns that are wall-clock measurements (they differ between any two runs)."""


def _run_in_pool(specs, runs_dir):
    """Run ``specs`` one after another in ONE reused worker process, as the local executor
    does."""
    import concurrent.futures as cf
    import multiprocessing

    from perl_sumo.experiments.execute import execute

    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
        return [pool.submit(execute, s, runs_dir).result() for s in specs]


@pytest.mark.slow
def test_a_reused_worker_gives_the_same_run_as_a_fresh_one(tmp_path):
    shutil.copytree(STRAIGHT, tmp_path / "road")
    cfg = load_config(
        _yaml(
            tmp_path,
            "experiments:\n  e:\n    scenarios: [short]\n"
            "    controllers: [mpc+q, mpc+nn]\n    errors: [affine]\n    seeds: [0, 1]\n",
        )
    )
    specs = expand(cfg, "e")  # SUMO (libsumo) runs: the worker must close SUMO in between
    assert len(specs) == 4 and {s.plant for s in specs} == {"sumo"}
    reused = _run_in_pool(specs, tmp_path / "reused")  # the last three run in a used process
    fresh = [_run_in_pool([s], tmp_path / f"fresh{i}")[0] for i, s in enumerate(specs)]
    for spec, a, b in zip(specs, reused, fresh, strict=True):
        assert a["status"] == b["status"] == "ok"
        timed = {k for k in a["metrics"] if k.startswith("solve_time")}
        assert {k: v for k, v in a["metrics"].items() if k not in timed} == {
            k: v for k, v in b["metrics"].items() if k not in timed
        }
        i = fresh.index(b)
        steps_a = pd.read_parquet(tmp_path / "reused" / spec.run_id / "steps.parquet")
        steps_b = pd.read_parquet(tmp_path / f"fresh{i}" / spec.run_id / "steps.parquet")
        pd.testing.assert_frame_equal(
            steps_a.drop(columns=list(TIMED)), steps_b.drop(columns=list(TIMED)), check_exact=True
        )
        # SUMO's own FCD, byte for byte but for its header comment (it holds the date and time)
        fcd_a, fcd_b = (
            re.sub(
                rb"<!--.*?-->",
                b"",
                (tmp_path / d / spec.run_id / "fcd.xml").read_bytes(),
                count=1,
                flags=re.S,
            )
            for d in ("reused", f"fresh{i}")
        )
        assert len(fcd_a) > 10_000 and fcd_a == fcd_b
