"""The dask executor: the same runs, files and resume semantics as the local executor."""

import json
import os
import shutil
import sys
import time
from pathlib import Path

import dask  # the `test` extra installs dask[distributed]: no skip, a missing dask fails
import pandas as pd
import pytest

import perl_sumo.experiments.dask_executor as batch_dask
from perl_sumo import load_config
from perl_sumo.cli import main
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.batch import run_batch

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight"

# pm: the point-mass plant (no sumo block); short: SUMO on the straight road; later: SUMO on a
# copy of it that is missing until the retry, so its runs fail first.
BATCH = """\
scenarios:
  pm: {duration_s: 3.0}
  short:
    duration_s: 3.0
    sumo: {sumocfg: road/straight.sumocfg}
  later:
    duration_s: 3.0
    sumo: {sumocfg: later/straight.sumocfg}
experiments:
  e:
    scenarios: [pm, short, later]
    controllers: [mpc, mpc+q]
    seeds: [0, 1]
  p:
    scenarios: [pm]
    controllers: [mpc]
    plant: pointmass
"""


@pytest.fixture
def batch_cfg(tmp_path):
    shutil.copytree(STRAIGHT, tmp_path / "road")
    (tmp_path / "b.yaml").write_text(BATCH)
    return load_config(tmp_path / "b.yaml")


def _files(out):
    return {
        p.relative_to(out): p.stat().st_mtime_ns for p in (out / "runs").rglob("*") if p.is_file()
    }


TIMINGS = (
    "solve_time",
    "wall_time_s",
    "realtime_factor",
    "loop_wall_s",
    "startup_s",
    "peak_rss_mb",
)
"""Measured on the machine, not computed: they differ between any two runs."""


def _numbers(d):
    return {k: v for k, v in d.items() if not k.startswith(TIMINGS)}


def _records(out, summary):
    return {
        rid: json.loads((out / "runs" / rid / "record.json").read_text())
        for rid in summary["run_id"]
    }


@pytest.mark.sumo
def test_dask_gives_the_local_executors_runs_and_resumes_like_it(batch_cfg, tmp_path):
    local, dist = tmp_path / "local", tmp_path / "dask"
    stale = dist / "runs" / ".stale__0123456789.partial"
    stale.mkdir(parents=True)
    (stale / "steps.parquet").write_bytes(b"half")
    ref = run_batch(batch_cfg, "e", local, jobs=2, progress=False)
    got = run_batch(batch_cfg, "e", dist, jobs=2, progress=False, executor="dask")

    assert not stale.exists() and not list((dist / "runs").glob(".*"))
    assert len(ref) == 12 and list(got["run_id"]) == list(ref["run_id"])
    assert list(got["status"]) == list(ref["status"])
    # 4 point-mass and 4 SUMO runs on 2 workers: a worker ran >= 2 of each in one process
    # (libsumo closed between them), and the 4 runs whose SUMO files are missing failed.
    assert list(ref["status"]).count("ok") == 8
    assert all(
        s.startswith("failed: ConfigError") and "later/straight.sumocfg" in s
        for s in ref["status"]
        if s != "ok"
    )
    for rid, rec in (ref_recs := _records(local, ref)).items():
        other = _records(dist, got)[rid]
        assert other["metrics"].keys() == rec["metrics"].keys()
        assert _numbers(other["metrics"]) == _numbers(rec["metrics"])  # exact: deterministic
        assert other["config"] == rec["config"] and other["status"] == rec["status"]
        assert rec["peak_rss_mb"] > 50 and other["peak_rss_mb"] > 50
        names = sorted(p.name for p in (local / "runs" / rid).iterdir())
        assert sorted(p.name for p in (dist / "runs" / rid).iterdir()) == names
        if rec["status"] != "ok":
            assert names == ["record.json"] and "Traceback" in other["message"]
            continue
        steps = [pd.read_parquet(out / "runs" / rid / "steps.parquet") for out in (dist, local)]
        assert len(steps[0]) == 31 * 5 and steps[0]["solve_time_s"].notna().any()
        pd.testing.assert_frame_equal(
            *(s.drop(columns="solve_time_s") for s in steps), check_exact=True
        )
        if rec["plant"] == "sumo":
            assert {"fcd.xml", "collisions.xml"} <= set(names)
            assert (dist / "runs" / rid / "fcd.xml").stat().st_size > 1000
    assert sum(r["plant"] == "sumo" and r["status"] == "ok" for r in ref_recs.values()) == 4
    for frame in (ref, got):
        assert frame["peak_rss_mb"].gt(50).all()
    timings = [c for c in ref.columns if c.startswith(TIMINGS)]
    assert len(timings) > 2
    pd.testing.assert_frame_equal(
        got.drop(columns=timings), ref.drop(columns=timings), check_exact=True
    )
    summary_csv = pd.read_csv(dist / "summary.csv")
    assert "peak_rss_mb" in summary_csv and len(summary_csv) == 12
    assert "| later |" in (dist / "summary.md").read_text()

    # A rerun touches nothing; a retry reruns the failed runs only.
    before = _files(dist)
    again = run_batch(batch_cfg, "e", dist, jobs=2, progress=False, executor="dask")
    assert _files(dist) == before
    pd.testing.assert_frame_equal(again, got)
    shutil.copytree(STRAIGHT, tmp_path / "later")
    retried = run_batch(
        batch_cfg, "e", dist, jobs=2, retry_failed=True, progress=False, executor="dask"
    )
    assert (retried["status"] == "ok").all()
    failed_ids = set(got.loc[got["status"] != "ok", "run_id"])
    after = _files(dist)
    assert set(before) <= set(after)
    changed = {path.parts[1] for path in after if before.get(path) != after[path]}
    assert changed == failed_ids and len(failed_ids) == 4
    # Renamed copies of `short`: the same numbers under another scenario name.
    by_key = retried.set_index(["scenario", "controller", "seed"])["CAE_p"]
    for ctrl in ("mpc", "mpc+q"):
        for seed in (0, 1):
            assert by_key["later", ctrl, seed] == by_key["short", ctrl, seed]


def test_a_worker_that_dies_gives_a_failed_record(batch_cfg, tmp_path, monkeypatch):
    monkeypatch.setattr(batch_dask, "run_on_worker", lambda spec: os._exit(3))
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        summary = run_batch(
            batch_cfg, "p", tmp_path / "out", jobs=1, progress=False, executor="dask"
        )
    assert len(summary) == 1 and summary["status"][0].startswith("failed: worker died: ")
    rec = json.loads((tmp_path / "out" / "runs" / summary["run_id"][0] / "record.json").read_text())
    assert "KilledWorker" in rec["message"] and summary["run_id"][0] in rec["status"]
    assert not list((tmp_path / "out" / "runs").glob(".*"))


def test_unreachable_scheduler_is_a_one_line_error_not_a_hang(batch_cfg, tmp_path, monkeypatch):
    monkeypatch.setattr(batch_dask, "CONNECT_TIMEOUT_S", 1.0)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"^--scheduler tcp://127\.0\.0\.1:9: no dask") as exc:
        run_batch(
            batch_cfg,
            "p",
            tmp_path / "out",
            progress=False,
            executor="dask",
            scheduler="tcp://127.0.0.1:9",
        )
    assert time.perf_counter() - t0 < 15 and "\n" not in str(exc.value)
    assert not list((tmp_path / "out" / "runs").iterdir())  # nothing was recorded


def test_cli_without_dask_says_how_to_install_it(batch_cfg, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    argv = [
        "batch",
        str(batch_cfg.path),
        "--experiment",
        "p",
        "--executor",
        "dask",
        "--out",
        str(tmp_path / "out"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err == (
        "perl-sumo: error: --executor dask needs dask.distributed: pip install 'perl-sumo[dask]'\n"
    )
    assert not (tmp_path / "out").exists()
    assert (
        main(
            [
                "batch",
                str(batch_cfg.path),
                "--experiment",
                "p",
                "--scheduler",
                "tcp://127.0.0.1:9",
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 2
    )
    assert "--scheduler needs --executor dask" in capsys.readouterr().err
