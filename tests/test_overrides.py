"""Overrides on the command line: --set KEY=VALUE on run, batch and paper (checked as the YAML
file is), --seeds on batch, did-you-mean for controller and error names, and the progress of a
batch as plain lines when stderr is not a terminal."""

import io
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from perl_sumo.cli import main
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.progress import PlainProgress, progress
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.overrides import apply, parse_set, parse_sets

YAML = """scenarios:
  flat:
    duration_s: 8.0
    leader: {profile: constant, speed_mps: 15.0}
  other:
    duration_s: 8.0
    leader: {profile: constant, speed_mps: 15.0}
experiments:
  tiny: {scenarios: [flat], controllers: [mpc], errors: [none], seeds: [0]}
paper:
  scenarios: [flat]
  errors: [none]
  controllers: [mpc]
"""


@pytest.fixture
def cfg_path(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(YAML)
    return path


def _record(folder: Path) -> dict:
    return json.loads((folder / "record.json").read_text())


def test_parse_set_reads_the_value_as_yaml():
    assert parse_set("duration_s=60") == ("duration_s", 60)
    assert parse_set("sumo.fcd=all") == ("sumo.fcd", "all")
    assert parse_set("vehicle_limits.enabled=true") == ("vehicle_limits.enabled", True)
    assert parse_set("leader={profile: constant, speed_mps: 10}") == (
        "leader",
        {"profile": "constant", "speed_mps": 10},
    )
    assert parse_set("a.b=x=y") == ("a.b", "x=y")  # the first '=' splits
    for bad in ("duration_s", "=3", "a..b=1", "duration_s="):
        with pytest.raises(ConfigError, match="--set"):
            parse_set(bad)
    with pytest.raises(ConfigError, match=r"--set x: the value '\[1,' is not YAML"):
        parse_set("x=[1,")


def test_set_is_checked_as_the_file_is(cfg_path):
    cfg = load_config(cfg_path)
    new = apply(cfg, ["flat"], parse_sets(["duration_s=4", "mpc.horizon=12"]))
    assert new.scenario("flat").duration_s == 4.0 and new.scenario("flat").mpc.horizon == 12
    assert new.scenario("other") == cfg.scenario("other")  # only the chosen scenario
    assert apply(cfg, ["flat"], []) is cfg
    cases = {
        "mpc.horzon=20": r"--set scenarios.flat: 'mpc.horzon' is not a scenario parameter "
        r"\(did you mean 'horizon'\?\)",
        "duration_s=abc": r"--set scenarios.flat.duration_s: expected a number, got 'abc'",
        "mpc.horizon=2.5": r"mpc.horizon: expected an integer, got 2.5",
        "duration_s=-1": r"duration_s \(-1.0\) must be >= dt_s",
        "leader.speed_mps=100": r"above mpc.limits.v_max_mps",  # the loader's profile check
        "duration_s=null": r"no value \(null\)",
    }
    for text, message in cases.items():
        with pytest.raises(ConfigError, match=message):
            apply(cfg, ["flat"], [parse_set(text)])
    with pytest.raises(ConfigError, match=r"unknown scenario 'flta' \(did you mean 'flat'\?\)"):
        apply(cfg, ["flta"], [parse_set("duration_s=4")])


def test_run_with_set_repeatable_last_wins(cfg_path, tmp_path):
    out = tmp_path / "o"
    args = ["run", str(cfg_path), "--scenario", "flat", "--controller", "mpc", "--error", "none"]
    sets = ["--set", "duration_s=2", "--set", "mpc.horizon=12", "--set", "duration_s=3"]
    assert main([*args, "--out", str(out), *sets]) == 0
    record = _record(out)
    assert record["config"]["scenario"]["duration_s"] == 3.0
    assert record["config"]["scenario"]["mpc"]["horizon"] == 12
    steps = pd.read_parquet(out / "steps.parquet")
    assert steps["time_s"].max() == pytest.approx(3.0)  # 30 steps of 0.1 s
    plain = tmp_path / "plain"
    assert main([*args, "--out", str(plain)]) == 0
    assert _record(plain)["run_id"] != record["run_id"]  # an overridden run is another run


def test_bad_set_and_names_on_the_command_line_are_one_line(cfg_path, tmp_path, capsys):
    base = ["run", str(cfg_path), "--scenario", "flat", "--out", str(tmp_path / "o")]
    cases = [
        (["--set", "mpc.horzon=20"], "did you mean 'horizon'?"),
        (["--controller", "mpc+Q"], "did you mean 'mpc+q'?"),
        (["--controller", "cacc"], "did you mean 'sumo:cacc'?"),
        (["--controller", "sumo:idn"], "did you mean 'sumo:idm'?"),
        (["--error", "afine"], "did you mean 'affine'?"),
    ]
    for extra, hint in cases:
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("perl-sumo: error: ") and hint in err
    assert not (tmp_path / "o").exists()  # refused before anything ran


def test_batch_with_seeds_and_set(cfg_path, tmp_path, capsys):
    out = tmp_path / "b"
    argv = ["batch", str(cfg_path), "--out", str(out), "--seeds", "3", "4"]
    assert main([*argv, "--set", "duration_s=2"]) == 0
    summary = pd.read_csv(out / "summary.csv")
    assert sorted(summary["seed"]) == [3, 4] and set(summary["status"]) == {"ok"}
    for folder in (out / "runs").iterdir():
        assert _record(folder)["config"]["scenario"]["duration_s"] == 2.0
    assert main([*argv, "--seeds", "-1"]) == 2
    assert "--seeds -1: a seed must be >= 0" in capsys.readouterr().err
    assert main(["batch", str(cfg_path), "--experiment", "tinyy", "--out", str(out)]) == 2
    assert "did you mean 'tiny'?" in capsys.readouterr().err


def test_paper_with_set(cfg_path, tmp_path):
    out = tmp_path / "p"
    assert main(["paper", str(cfg_path), "--out", str(out), "--set", "duration_s=2"]) == 0
    (folder,) = (out / "runs").iterdir()
    assert _record(folder)["config"]["scenario"]["duration_s"] == 2.0


def test_progress_is_plain_lines_off_a_terminal():
    stream = io.StringIO()  # not a terminal
    bar = progress(2, "tiny", stream=stream)
    assert isinstance(bar, PlainProgress)
    with bar:
        bar.set_postfix_str("mpc seed 0: ok")
        bar.update()
        bar.update()
    lines = stream.getvalue().split("\n")
    assert "\r" not in stream.getvalue() and lines[-1] == ""
    assert lines[0] == "tiny:  50%| 1/2 [00:00:00 elapsed, mpc seed 0: ok]"
    assert lines[1].startswith("tiny: 100%| 2/2 [")
    quiet = io.StringIO()
    with progress(1, "tiny", enabled=False, stream=quiet) as off:
        off.update()
    assert quiet.getvalue() == ""


def test_batch_progress_in_a_log_is_one_line_per_run(cfg_path, tmp_path):
    argv = ["batch", str(cfg_path), "--out", str(tmp_path / "b"), "--seeds", "0", "1"]
    done = subprocess.run(
        [sys.executable, "-m", "perl_sumo.cli", *argv, "--set", "duration_s=1"],
        capture_output=True,  # stderr is a pipe, as in a log
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr
    lines = done.stderr.splitlines()
    assert [ln.split("[")[0] for ln in lines] == ["tiny:  50%| 1/2 ", "tiny: 100%| 2/2 "]
