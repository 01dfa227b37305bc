"""The fault battery, round two (issue 21): symbolic links inside the output folder, two runs
into one folder, workers orphaned by a killed batch, outputs cut short by a file-size limit.
Each case runs the real CLI in a subprocess and asserts what a user sees: the exit code, one
line naming the culprit, nothing written outside --out and nothing lost."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_faults import (
    BASE,
    SLOW,
    _alive,
    _children,
    _cli,
    _file,
    _limited,
    _one_line,
    _records,
    _running,
    _start,
    _wait_for,
)

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"


def _sumo_file(tmp_path, duration_s=5.0):
    """A SUMO scenario on the straight road: two followers, ``duration_s`` of control."""
    return _file(
        tmp_path,
        f"scenarios:\n  s:\n    duration_s: {duration_s}\n    followers: 2\n"
        f"    sumo: {{sumocfg: {STRAIGHT}}}\n"
        "experiments:\n  x: {scenarios: [s], controllers: [mpc], errors: [none], seeds: [0]}\n",
    )


def _run(cfg, out, *extra, **kw):
    return _cli("run", cfg, "--scenario", "s", "--controller", "mpc", "--out", out, *extra, **kw)


# ------------------------------------------------------------------ symbolic links


@pytest.mark.sumo
@pytest.mark.parametrize("name", ["run.fcd.xml", "run.tripinfo.xml", "run.collisions.xml"])
def test_a_link_where_sumo_writes_is_removed_not_written_through(tmp_path, name):
    cfg, out, elsewhere = _sumo_file(tmp_path), tmp_path / "o", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (out / name).symlink_to(elsewhere / "victim")
    proc = _run(cfg, out)
    assert proc.returncode == 0, proc.stderr
    assert list(elsewhere.iterdir()) == []  # SUMO wrote nothing through the link
    record = json.loads((out / "record.json").read_text())
    for listed in record["outputs"].values():
        assert (out / listed).is_file() and not (out / listed).is_symlink()
    assert not any(p.is_symlink() for p in out.iterdir())


def _saved_batch(tmp_path):
    out = tmp_path / "o"
    proc = _cli("batch", _file(tmp_path), "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.parametrize("link", ["report", "report/figures"])
def test_report_refuses_a_link_out_of_the_folder(tmp_path, link):
    out, elsewhere = _saved_batch(tmp_path), tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / link).parent.mkdir(parents=True, exist_ok=True)
    (out / link).symlink_to(elsewhere)
    proc = _cli("report", out)
    assert proc.returncode == 2
    _one_line(proc.stderr, rf"'{Path(link).name}' would be outside the output folder")
    assert list(elsewhere.iterdir()) == []


@pytest.mark.parametrize("command", ["run", "batch"])
def test_a_linked_lock_file_is_refused_and_its_target_untouched(tmp_path, command):
    cfg, out, victim = _file(tmp_path), tmp_path / "o", tmp_path / "victim"
    out.mkdir()
    victim.write_text("precious")
    (out / ".perl-sumo.lock").symlink_to(victim)
    argv = ["run", cfg, "--scenario", "s", "--out", out] if command == "run" else ["batch", cfg]
    proc = _cli(*argv, *(["--out", out] if command == "batch" else []))
    assert proc.returncode == 2
    _one_line(proc.stderr, r"\.perl-sumo\.lock: is a symbolic link")
    assert victim.read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == [".perl-sumo.lock"]


# ------------------------------------------------------------------ two runs, one folder


def test_a_second_run_into_a_busy_folder_is_refused_and_nothing_is_lost(tmp_path):
    text = SLOW.replace("duration_s: 40.0", "duration_s: 60.0")
    cfg, out = _file(tmp_path, text), tmp_path / "o"
    argv = [sys.executable, "-m", "perl_sumo.cli", "run", str(cfg), "--scenario", "s"]
    first = subprocess.Popen(
        [*argv, "--controller", "mpc+nn", "--seed", "0", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert _wait_for(lambda: (out / ".perl-sumo.lock").exists(), 60)
    second = _run(cfg, out, "--seed", "1")
    assert second.returncode == 2 and second.stdout == ""
    _one_line(second.stderr, rf"another perl-sumo \(pid {first.pid}\) is writing this folder")
    _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    record = json.loads((out / "record.json").read_text())
    assert record["seed"] == 0 and record["status"] == "ok"
    assert sorted(p.name for p in out.iterdir()) == ["record.json", "steps.parquet"]


# ------------------------------------------------------------------ orphaned workers


@pytest.mark.slow
def test_workers_of_a_killed_batch_exit_at_once_and_publish_nothing(tmp_path):
    cfg, out = _file(tmp_path, SLOW), tmp_path / "o"
    proc = _start(cfg, out, "--jobs", "2")
    assert _wait_for(lambda: _running(out) and len(_children(proc.pid)) >= 2)
    workers = _children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)  # the batch process alone, not its workers
    proc.wait()
    time.sleep(0.5)
    published = _records(out)
    assert _wait_for(lambda: not any(_alive(pid) for pid in workers), 3)
    time.sleep(2.0)  # a worker left running would publish its next run by now
    assert _records(out) == published
    again = _cli("batch", cfg, "--out", out)
    assert again.returncode == 0, again.stderr
    assert "6 runs: 6 ok" in again.stdout


# ------------------------------------------------------------------ outputs cut short


@pytest.mark.parametrize("command", ["run", "batch"])
def test_a_file_size_limit_on_our_own_files_is_exit_2_and_never_a_false_ok(tmp_path, command):
    # 30 s: a record (~4.5 kB) fits under the limit, a step log (~37 kB) does not
    cfg, out = _file(tmp_path, BASE.replace("duration_s: 1.0", "duration_s: 30.0")), tmp_path / "o"
    argv = (
        ["run", cfg, "--scenario", "s", "--controller", "mpc", "--out", out]
        if command == "run"
        else ["batch", cfg, "--out", out]
    )
    proc = _cli(*argv, env={"PYTHONDONTWRITEBYTECODE": "1"}, preexec_fn=_limited(20_000))
    assert proc.returncode == 2, proc.stderr  # as the README promises for a file-size limit
    _one_line(proc.stderr, r"steps\.parquet: file too large \(a file-size limit")
    assert {p.name for p in tmp_path.iterdir()} <= {"f.yaml", "o"}
    records = [*out.glob("record.json"), *out.glob("runs/*/record.json")] if out.is_dir() else []
    for path in records:
        assert json.loads(path.read_text())["status"] != "ok"


@pytest.mark.sumo
def test_a_sumo_output_cut_by_a_file_size_limit_is_exit_2_never_ok(tmp_path):
    # 60 s on the straight road: fcd.xml ~300 kB, steps.parquet ~140 kB, record.json ~6 kB
    cfg, out = _sumo_file(tmp_path, duration_s=60.0), tmp_path / "o"
    proc = _run(cfg, out, preexec_fn=_limited(200_000))
    assert proc.returncode == 2, proc.stderr
    _one_line(proc.stderr, r"fcd\.xml: file too large \(a file-size limit")
    assert not (out / "record.json").exists()  # no record claims a run it could not keep
    assert {p.name for p in tmp_path.iterdir()} <= {"f.yaml", "o"}


# ------------------------------------------------------------------ Ctrl-C of a dask batch


@pytest.mark.slow
def test_ctrl_c_of_a_dask_batch_is_exit_130_one_line_and_no_worker_traceback(tmp_path):
    cfg, out = _file(tmp_path, SLOW), tmp_path / "o"
    proc = _start(cfg, out, "--executor", "dask", "--jobs", "2")
    assert _wait_for(lambda: len(_records(out)) >= 1, 120)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C does: the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    _one_line(err, r"interrupted.*resume")  # no traceback, no warning of dask's
    again = _cli("batch", cfg, "--out", out)
    assert again.returncode == 0, again.stderr
    assert "6 runs: 6 ok" in again.stdout


# ------------------------------------------------------------------ report on an empty step log


def test_report_names_an_empty_step_log_once_and_draws_nothing_from_it(tmp_path):
    import pyarrow.parquet as pq

    out = _saved_batch(tmp_path)
    runs = sorted(p for p in (out / "runs").iterdir())
    for run in runs:  # valid Parquet files without a row
        steps = run / "steps.parquet"
        pq.write_table(pq.read_table(steps).slice(0, 0), steps)
    proc = _cli("report", out)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == len(runs) and "Warning" not in proc.stderr  # no matplotlib warning
    assert all("no rows (an empty step log)" in ln for ln in lines)
    assert "and 0 figures" in proc.stdout
