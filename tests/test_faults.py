"""The fault battery: kills, interrupts, a second batch, damaged runs, a full disk, hostile names
and options. Each case asserts the exit code, one line naming the culprit, no traceback, no file
outside --out and nothing lost (beyond the bad-input cases of test_bad_input.py)."""

import json
import os
import re
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from perl_sumo import load_config
from perl_sumo.experiments.batch import expand, run_batch
from perl_sumo.records import status as st

ROOT = Path(__file__).resolve().parents[1]

# Two followers, 1 s at dt 0.1 s: 10 steps, 11 logged times x 3 vehicles.
BASE = """\
scenarios:
  s:
    duration_s: 1.0
    followers: 2
experiments:
  x:
    scenarios: [s]
    controllers: [mpc, mpc+q]
    errors: [none]
    seeds: [0, 1, 2]
    plant: pointmass
"""
ROWS = 11 * 3
SLOW = (
    BASE.replace("duration_s: 1.0", "duration_s: 40.0")
    .replace("followers: 2", "followers: 4")
    .replace("[mpc, mpc+q]", "[mpc+nn]")
    .replace("[0, 1, 2]", "[0, 1, 2, 3, 4, 5]")
)
"""A batch of 6 runs of ~1 s each (the MLP learner refits often): long enough to be
interrupted mid-run."""
SLOW_RUNS, SLOW_ROWS = 6, 401 * 5


def _file(tmp_path, text=BASE):
    path = tmp_path / "f.yaml"
    path.write_text(text)
    return path


def _cli(*argv, env=None, **kw):
    """Run the CLI in a fresh interpreter (signals, limits and umask stay in the child)."""
    return subprocess.run(
        [sys.executable, "-m", "perl_sumo.cli", *map(str, argv)],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        **kw,
    )


TQDM = re.compile(r"\|\s*\d+/\d+ \[")
"""A progress-bar line of tqdm (on stderr), not a message."""


def _one_line(stderr, culprit):
    """The single error line of ``stderr`` (progress bars aside): starts with perl-sumo,
    names ``culprit``."""
    lines = [ln for ln in re.split(r"[\r\n]", stderr) if ln.strip() and not TQDM.search(ln)]
    assert len(lines) == 1, lines
    assert "Traceback" not in stderr
    assert lines[0].startswith("perl-sumo: "), lines
    assert re.search(culprit, lines[0]), lines[0]
    return lines[0]


def _tree(folder):
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*"))


def _records(out):
    """The published runs' records (not those inside a ``.partial`` folder)."""
    return sorted(p for p in (out / "runs").glob("*/record.json") if p.parent.name[0] != ".")


def _assert_whole(out, n, rows=ROWS):
    """``n`` complete ok runs in ``out``: record, step log (with its status) readable."""
    records = _records(out)
    assert len(records) == n and not list((out / "runs").glob(".*.partial"))
    for rec_path in records:
        rec = json.loads(rec_path.read_text())
        assert rec["status"] == "ok", rec["status"]
        steps = rec_path.parent / "steps.parquet"
        assert len(pd.read_parquet(steps)) == rows
        assert pq.read_schema(steps).metadata[b"status"] == b"ok"


def _start(cfg, out, *extra):
    return subprocess.Popen(
        [sys.executable, "-m", "perl_sumo.cli", "batch", str(cfg), "--out", str(out), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _wait_for(predicate, timeout_s=90.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _running(out):
    """Whether a run is in progress in ``out`` (a .partial folder exists)."""
    return bool(list((out / "runs").glob(".*.partial"))) if (out / "runs").exists() else False


# ------------------------------------------------------------------ statuses (one vocabulary)


@pytest.mark.parametrize(
    "loop, expected",
    [
        ("ok", "ok"),
        ("aborted: collision: follower 1 hit its predecessor at t=3.0 s", "collision"),
        ("collision: follower 2 at t=1.0 s", "collision"),
        ("aborted: the platoon diverged: follower 1 at 120 m/s", "diverged"),
        ("aborted: vehicle f1 left the simulation at t=4.0 s", "aborted: vehicle f1 left"),
    ],
)
def test_the_loop_status_maps_onto_the_vocabulary(loop, expected):
    assert st.from_loop(loop).startswith(expected)
    assert st.kind(st.from_loop(loop)) in st.KINDS


def test_a_counted_collision_is_never_ok_and_the_exit_codes_follow_the_worst_run():
    assert st.with_plant_collisions("ok", 30) == "collision"
    assert st.with_plant_collisions("ok", 0) == "ok"
    statuses = ["ok"] * 30 + ["collision"] * 4 + ["aborted: f1 left"] * 2
    assert (
        st.counts_line(statuses) == "36 runs: 30 ok, 4 collision, 0 diverged, 2 aborted, 0 failed"
    )
    assert st.exit_code(["ok", "ok"]) == 0
    assert st.exit_code(["ok", "diverged"]) == 1
    assert st.exit_code(["collision", "failed: worker died"]) == 3


def test_a_point_mass_collision_is_collision_in_record_summary_step_log_and_exit_code(tmp_path):
    # c0 = 20 m/s pushes every follower into its predecessor within a few seconds.
    text = BASE.replace("duration_s: 1.0", "duration_s: 15.0") + (
        "errors:\n  push: {c0: 20.0, c1: 1.0, c2: 0.0, noise_std_mps: 0.0}\n"
    )
    text = text.replace("errors: [none]", "errors: [push]").replace("[0, 1, 2]", "[0]")
    text = text.replace("[mpc, mpc+q]", "[mpc]")
    out = tmp_path / "o"
    proc = _cli("batch", _file(tmp_path, text), "--out", out)
    assert proc.returncode == 1, proc.stderr
    assert "1 run: 0 ok, 1 collision, 0 diverged, 0 aborted, 0 failed" in proc.stdout
    (rec_path,) = _records(out)
    rec = json.loads(rec_path.read_text())
    assert rec["status"] == "collision" and rec["metrics"]["collisions"] == 1
    assert pq.read_schema(rec_path.parent / "steps.parquet").metadata[b"status"] == b"collision"
    assert pd.read_csv(out / "summary.csv")["status"].tolist() == ["collision"]


# ------------------------------------------------------------------ kill -9, SIGINT, SIGTERM


@pytest.mark.slow
def test_kill_9_mid_run_then_resume_loses_nothing(tmp_path):
    cfg, out = _file(tmp_path, SLOW), tmp_path / "o"
    proc = _start(cfg, out, "--jobs", "2")
    assert _wait_for(lambda: len(_records(out)) >= 1 and _running(out))
    os.killpg(proc.pid, signal.SIGKILL)  # the batch and its workers, mid-run
    proc.wait()
    kept = {p: p.read_bytes() for p in _records(out)}
    assert 1 <= len(kept) < SLOW_RUNS
    again = _cli("batch", cfg, "--out", out)
    assert again.returncode == 0, again.stderr
    assert f"{SLOW_RUNS} runs: {SLOW_RUNS} ok" in again.stdout
    _assert_whole(out, SLOW_RUNS, rows=SLOW_ROWS)
    assert {p: p.read_bytes() for p in kept} == kept  # finished runs were not redone


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_stops_within_2_s_writes_the_summary_and_resumes(tmp_path, sig):
    cfg, out = _file(tmp_path, SLOW), tmp_path / "o"
    proc = _start(cfg, out, "--jobs", "2")
    assert _wait_for(lambda: len(_records(out)) >= 1 and _running(out))
    workers = _children(proc.pid)
    assert workers
    t0 = time.monotonic()
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # as a terminal's Ctrl-C does: the whole process group
    else:
        os.kill(proc.pid, sig)  # as `kill PID` does: the batch process alone
    _, err = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 2.5
    assert proc.returncode == 130
    _one_line(err, r"interrupted.*resume")
    assert "KeyboardInterrupt" not in err
    summary = pd.read_csv(out / "summary.csv")
    assert 1 <= len(summary) < SLOW_RUNS and (summary["status"] == "ok").all()
    assert _wait_for(lambda: not any(_alive(pid) for pid in workers), 5)
    again = _cli("batch", cfg, "--out", out)
    assert again.returncode == 0, again.stderr
    _assert_whole(out, SLOW_RUNS, rows=SLOW_ROWS)


def _children(pid):
    """The processes whose parent is ``pid`` (from /proc)."""
    found = []
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat_file.parent.name))
    return found


def _alive(pid):
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.slow
def test_a_second_batch_on_the_same_folder_is_refused_and_names_the_holder(tmp_path):
    cfg, out = _file(tmp_path, SLOW), tmp_path / "o"
    first = _start(cfg, out)
    assert _wait_for(lambda: _running(out))
    second = _cli("batch", cfg, "--out", out)
    assert second.returncode == 2 and second.stdout == ""
    _one_line(second.stderr, rf"{re.escape(str(out))}: another perl-sumo \(pid {first.pid}\)")
    assert first.wait(timeout=120) == 0  # the first batch was not disturbed
    _assert_whole(out, SLOW_RUNS, rows=SLOW_ROWS)


# ------------------------------------------------------------------ damaged runs on resume


@pytest.fixture(scope="module")
def done_batch(tmp_path_factory):
    """A finished 6-run batch, to be copied and damaged."""
    tmp = tmp_path_factory.mktemp("done")
    cfg = load_config(_file(tmp))
    run_batch(cfg, "x", tmp / "o", progress=False)
    return cfg, tmp / "o"


def _copy(done_batch, tmp_path):
    import shutil

    cfg, out = done_batch
    shutil.copytree(out, tmp_path / "o")
    return cfg, tmp_path / "o"


DAMAGES = {
    "record-empty": lambda run: (run / "record.json").write_text(""),
    "record-truncated": lambda run: (run / "record.json").write_text(
        (run / "record.json").read_text()[:200]
    ),
    "record-not-json": lambda run: (run / "record.json").write_bytes(b"\x00\xff garbage"),
    "record-a-list": lambda run: (run / "record.json").write_text("[1, 2]"),
    "record-no-outputs": lambda run: (run / "record.json").write_text(
        json.dumps(json.loads((run / "record.json").read_text()) | {"outputs": {}})
    ),
    "steps-missing": lambda run: (run / "steps.parquet").unlink(),
    "steps-truncated": lambda run: (run / "steps.parquet").write_bytes(
        (run / "steps.parquet").read_bytes()[:100]
    ),
    "record-missing": lambda run: (run / "record.json").unlink(),
}


@pytest.mark.parametrize("damage", DAMAGES, ids=list(DAMAGES))
def test_resume_redoes_a_damaged_run_and_only_it(done_batch, tmp_path, damage):
    cfg, out = _copy(done_batch, tmp_path)
    runs = sorted(p for p in (out / "runs").iterdir() if p.is_dir())
    victim, others = runs[2], runs[:2] + runs[3:]
    before = {p: p.stat().st_mtime_ns for r in others for p in r.iterdir()}
    DAMAGES[damage](victim)
    summary = run_batch(cfg, "x", out, progress=False)
    assert (summary["status"] == "ok").all() and len(summary) == 6
    _assert_whole(out, 6)
    assert {p: p.stat().st_mtime_ns for r in others for p in r.iterdir()} == before


def test_a_repeated_run_in_a_matrix_runs_once(done_batch, tmp_path):
    cfg, _ = done_batch
    specs = expand(cfg, "x")
    from perl_sumo.experiments.batch import unique

    assert len(unique(specs + specs[:3])) == len(specs) == 6


def test_report_skips_empty_and_nonsense_records_with_one_note_each(done_batch, tmp_path):
    _, out = _copy(done_batch, tmp_path)
    runs = sorted(p for p in (out / "runs").iterdir() if p.is_dir())
    (runs[0] / "record.json").write_text("{}")
    rec = json.loads((runs[1] / "record.json").read_text())
    (runs[1] / "record.json").write_text(json.dumps(rec | {"seed": "zero", "metrics": 3}))
    (runs[2] / "record.json").write_text("")
    proc = _cli("report", out)
    assert proc.returncode == 0, proc.stderr
    notes = proc.stderr.splitlines()
    assert len(notes) == 3 and "Traceback" not in proc.stderr
    assert any(runs[0].name in n and "empty record" in n for n in notes)
    assert any(runs[1].name in n and "'seed'" in n for n in notes)
    assert len(pd.read_csv(out / "report" / "summary.csv")) == 3


# ------------------------------------------------------------------ disks, folders, modes


def _limited(limit_bytes):
    import resource

    def pre():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return pre


# A file-size limit: test_faults_escapes.py (our own files and SUMO's, run and batch).


@pytest.mark.parametrize("command", ["run", "batch", "paper"])
def test_out_that_is_a_file_is_one_line(tmp_path, command):
    cfg = _file(tmp_path, BASE + "paper: {scenarios: [s], errors: [none], controllers: [mpc]}\n")
    out = tmp_path / "taken"
    out.write_text("precious")
    argv = {
        "run": ["run", cfg, "--scenario", "s", "--out", out],
        "batch": ["batch", cfg, "--out", out],
        "paper": ["paper", "--config", cfg, "--out", out],
    }[command]
    proc = _cli(*argv)
    assert proc.returncode == 2
    _one_line(proc.stderr, rf"--out {re.escape(str(out))}: is a file")
    assert out.read_text() == "precious" and sorted(p.name for p in tmp_path.iterdir()) == [
        "f.yaml",
        "taken",
    ]


def test_a_read_only_out_is_one_line(tmp_path):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    if os.access(out, os.W_OK):  # root writes into read-only folders, not into sysfs
        out = Path("/sys/perl_sumo_read_only_out")
    try:
        proc = _cli("batch", _file(tmp_path), "--out", out)
    finally:
        (tmp_path / "ro").chmod(0o755)
    assert proc.returncode == 2
    line = _one_line(proc.stderr, r"Permission denied|Operation not permitted|Read-only file")
    assert str(out) in line and not out.exists()


def test_files_get_the_users_umask(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.run(
        [
            "sh",
            "-c",
            f"umask 022 && {sys.executable} -m perl_sumo.cli batch {_file(tmp_path)} --out {out}",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    files = [p for p in out.rglob("*") if p.is_file() and p.name != ".perl-sumo.lock"]
    assert len(files) >= 2 * 6 + 2
    assert {stat.S_IMODE(p.stat().st_mode) for p in files} == {0o644}


# ------------------------------------------------------------------ hostile names and options


@pytest.mark.parametrize("name", ["../../x", "/tmp/x", "sub/dir", "..", "a\\b"])
def test_a_hostile_scenario_name_on_the_command_line_writes_nothing(tmp_path, name):
    out, cfg = tmp_path / "o", _file(tmp_path)
    before = (_tree(tmp_path), sorted(os.listdir(tmp_path.parent)), Path("/tmp/x").exists())
    proc = _cli("run", cfg, "--scenario", name, "--out", out)
    assert proc.returncode == 2
    _one_line(proc.stderr, rf"unknown scenario {re.escape(repr(name))}")
    assert not out.exists()
    assert (_tree(tmp_path), sorted(os.listdir(tmp_path.parent)), Path("/tmp/x").exists()) == before


@pytest.mark.parametrize("name", ["../../x", "/tmp/x", "sub/dir"])
def test_a_hostile_experiment_name_writes_nothing_even_without_out(tmp_path, name):
    cfg, cwd = _file(tmp_path), tmp_path / "cwd"
    cwd.mkdir()
    proc = _cli("batch", cfg, "--experiment", name, cwd=cwd)
    assert proc.returncode == 2
    _one_line(proc.stderr, rf"unknown experiment {re.escape(repr(name))}")
    assert os.listdir(cwd) == [] and sorted(os.listdir(tmp_path)) == ["cwd", "f.yaml"]


def test_an_output_path_outside_out_is_refused(tmp_path):
    from perl_sumo import io
    from perl_sumo.errors import ConfigError

    for bad in ("../x", "/etc/passwd", "a/../../x"):
        with pytest.raises(ConfigError, match="outside the output folder"):
            io.inside(tmp_path, bad)
    with pytest.raises(ConfigError, match="not a safe file name"):
        io.child(tmp_path, "sub/dir")
    assert io.inside(tmp_path, "runs", "a") == (tmp_path / "runs" / "a").resolve()


@pytest.mark.parametrize(
    "argv, culprit",
    [
        (["run", "{cfg}", "--scenario", "s", "--seed", "-1", "--out", "{out}"], r"--seed -1"),
        (["paper", "--config", "{cfg}", "--seeds", "0", "-1", "--out", "{out}"], r"--seeds -1"),
        (["batch", "{cfg}", "--jobs", "0", "--out", "{out}"], r"--jobs 0: must be >= 1"),
        (["batch", "{cfg}", "--jobs", "-3", "--out", "{out}"], r"--jobs -3: must be >= 1"),
    ],
    ids=["seed-minus-1", "paper-seed-minus-1", "jobs-0", "jobs-minus-3"],
)
def test_bad_options_are_one_line(tmp_path, argv, culprit):
    out = tmp_path / "o"
    cfg = _file(tmp_path, BASE + "paper: {scenarios: [s], errors: [none], controllers: [mpc]}\n")
    proc = _cli(*[a.format(cfg=cfg, out=out) for a in argv])  # what a user sees, logging too
    assert proc.returncode == 2 and proc.stdout == ""
    _one_line(proc.stderr, culprit)
    assert not out.exists()


def test_gui_without_a_display_is_one_fast_line_and_writes_nothing(tmp_path):
    out = tmp_path / "o"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    t0 = time.monotonic()
    argv = ["run", str(_file(tmp_path)), "--scenario", "s", "--gui", "--out", str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "perl_sumo.cli", *argv],
        capture_output=True,
        text=True,
        env=env,
    )
    assert time.monotonic() - t0 < 10
    assert proc.returncode == 2 and proc.stdout == ""
    _one_line(proc.stderr, r"--gui: no display \(neither DISPLAY nor WAYLAND_DISPLAY")
    assert not out.exists()


def test_help_states_the_exit_codes():
    for command in ("run", "batch", "paper"):
        proc = _cli(command, "--help")
        assert proc.returncode == 0
        text = " ".join(proc.stdout.split())
        assert "exit codes: 0 every run ok" in text and "130 interrupted" in text
