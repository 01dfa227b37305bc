"""The bad-input battery: every case through the CLI gives exit code 2 and one line naming the
culprit, with no traceback and no file written under --out or outside the test's folder."""

import logging
import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from perl_sumo import load_config
from perl_sumo.cli import main

# A valid file: every case below breaks it in one place (test_the_base_file_is_valid).
BASE = """\
scenarios:
  s:
    duration_s: 1.0
    followers: 2
errors:
  e: {c0: 0.1}
experiments:
  x:
    scenarios: [s]
    controllers: [mpc]
    errors: [none]
    seeds: [0]
paper:
  scenarios: [s]
  errors: [none]
  controllers: [mpc]
"""

SCEN = "scenarios:\n  s:\n    followers: 2\n"
"""The head of BASE, for cases that add keys to scenario ``s``."""


def _exp(**items: str) -> str:
    """A file whose experiment ``x`` has ``items`` (YAML text; scenario s, controller mpc)."""
    body = ", ".join(
        f"{k}: {v}" for k, v in ({"scenarios": "[s]", "controllers": "[mpc]"} | items).items()
    )
    return f"{SCEN}experiments:\n  x: {{{body}}}\n"


def _bomb(levels: int = 9) -> str:
    """The 'billion laughs': ``levels`` anchors of 10 aliases each (10**levels strings)."""
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 10) + "]")
    return "\n".join(lines)


def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


# (id, command, file text (str or bytes), culprit regex). The command is run, batch or paper;
# run uses --scenario s unless the case's text holds another name (see _argv).
CASES = [
    # YAML syntax and structure
    ("unclosed-bracket", "run", "scenarios: {s: [1, 2\n", r"malformed YAML at line \d+"),
    ("tab-indent", "run", "scenarios:\n\ts: {}\n", r"malformed YAML at line 2"),
    ("undefined-alias", "run", SCEN + "    description: *nope\n", r"undefined alias"),
    ("python-tag", "run", "scenarios: !!python/object/apply:os.system [ls]\n", r"constructor"),
    ("top-level-list", "run", "- scenarios\n", r"top level must be a mapping"),
    ("top-level-typo", "run", "scenario:\n  s: {}\n", r"unknown top-level key 'scenario'"),
    ("deep-nesting", "run", SCEN + "    description: " + _nested(3000) + "\n", r"too deeply"),
    # duplicate keys
    ("dup-top-key", "run", SCEN + "scenarios:\n  t: {}\n", r"line 4: duplicate key 'scenarios'"),
    ("dup-field", "run", SCEN + "    dt_s: 0.1\n    dt_s: 0.2\n", r"line 5: duplicate key 'dt_s'"),
    ("dup-scenario", "run", SCEN + "  s: {}\n", r"line 4: duplicate key 's' \(first .* line 2\)"),
    (
        "dup-in-flow",
        "batch",
        SCEN + "experiments:\n  x: {scenarios: [s], seeds: [0], seeds: [1]}\n",
        r"line 5: duplicate key 'seeds' \(first given at column 23 of the same line\)",
    ),
    ("dup-paper", "paper", BASE + "  errors: [affine]\n", r"duplicate key 'errors'"),
    # alias bombs and recursive aliases
    ("bomb-in-string", "run", _bomb() + "\n" + SCEN + "    description: *a9\n", r"alias bomb"),
    ("bomb-in-seeds", "batch", _bomb() + "\n" + _exp(seeds="*a9"), r"alias bomb"),
    ("bomb-in-mapping", "run", _bomb() + "\nscenarios: {s: {leader: *a8}}\n", r"alias bomb"),
    ("recursive-alias", "batch", _exp(seeds="&r [0, *r]"), r"recursive"),
    # wrong types
    ("dt-word", "run", SCEN + "    dt_s: fast\n", r"scenarios\.s\.dt_s: expected a number"),
    (
        "followers-float",
        "run",
        "scenarios:\n  s:\n    followers: 2.5\n",
        r"s\.followers: expected an integer",
    ),
    ("followers-huge", "run", SCEN.replace("2", "1000000000"), r"s: followers must be 1\.\.500"),
    ("horizon-huge", "run", SCEN + "    mpc: {horizon: 100000}\n", r"horizon must be 1\.\.1000"),
    ("steps-huge", "run", SCEN + "    duration_s: 1.0e+9\n", r"more than 10000000"),
    ("seeds-word", "batch", _exp(seeds="[a]"), r"experiments\.x\.seeds\[0\]: expected an int"),
    ("scenarios-list", "run", "scenarios: [s]\n", r"scenarios: expected a mapping"),
    ("leader-number", "run", SCEN + "    leader: 5\n", r"scenarios\.s\.leader: expected a mapping"),
    ("bool-word", "run", SCEN + "    mpc: {shortcut: maybe}\n", r"shortcut: expected true or"),
    ("phase-short", "run", SCEN + "    leader: {profile: phases, phases: [[1]]}\n", r"phases\[0\]"),
    ("unknown-key", "run", SCEN + "    mpc: {horizn: 5}\n", r"unknown key 'horizn'"),
    # NaN and infinity
    (
        "noise-nan",
        "run",
        SCEN + "errors:\n  f: {noise_std_mps: .nan}\n",
        r"errors\.f\.noise_std_mps",
    ),
    ("tau-inf", "run", SCEN + "    vehicle: {tau_s: .inf}\n", r"vehicle\.tau_s: expected a fin"),
    ("duration-inf", "run", SCEN + "    duration_s: .inf\n", r"duration_s: expected a finite"),
    ("dt-minus-inf", "run", SCEN + "    dt_s: -.inf\n", r"s\.dt_s: expected a finite"),
    ("weight-nan", "run", SCEN + "    mpc: {q_position: .NaN}\n", r"q_position: expected a fin"),
    ("float-overflow", "run", SCEN + "    spacing_m: 1.0e+999\n", r"spacing_m: expected a finite"),
    ("int-overflow", "run", SCEN + "    spacing_m: 1" + "0" * 400 + "\n", r"spacing_m: expected a"),
    (
        "int-5000-digits",
        "run",
        "scenarios:\n  s:\n    followers: " + "9" * 5000 + "\n",
        r"malformed YAML",
    ),
    ("sweep-nan", "batch", _exp(sweep='[["vehicle.tau_s", [.nan]]]'), r"sweep\[0\]\[1\]\[0\]"),
    # impossible values
    ("dt-not-dividing", "run", SCEN + "    dt_s: 0.4\n", r"durations are 14\.8 and 15\.2"),
    ("leader-too-fast", "run", SCEN + "    leader: {speed_mps: 50}\n", r"s\.leader: .* 50 m/s"),
    (
        "phases-too-fast",
        "run",
        SCEN + "    leader: {profile: phases, speed_mps: 39, phases: [[1.0, 3.0]]}\n",
        r"speed reaches 42 m/s at t = 1 s, above mpc\.limits\.v_max_mps",
    ),
    (
        "sinusoid-too-slow",
        "run",
        SCEN
        + "    mpc: {limits: {v_min_mps: 5}}\n"
        + "    leader: {profile: sinusoid, speed_mps: 6, amplitude_mps: 2, period_s: 2}\n",
        r"speed reaches 4 m/s at t = 1\.5 s, below mpc\.limits\.v_min_mps",
    ),
    ("spacing-outside", "run", SCEN + "    spacing_m: 50\n", r"spacing_m \(50\.0\) must lie"),
    ("tau-zero", "run", SCEN + "    vehicle: {tau_s: 0}\n", r"tau_s must be > 0"),
    ("c1-zero", "run", SCEN + "errors:\n  f: {c1: 0}\n", r"errors\.f: c1 must be > 0"),
    (
        "horizon-zero",
        "run",
        SCEN + "    mpc: {horizon: 0}\n",
        r"horizon must be 1\.\.1000 steps, got 0",
    ),
    ("sweep-too-fast", "batch", _exp(sweep='[["leader.speed_mps", [50]]]'), r"v_max_mps"),
    ("sweep-bad-key", "batch", _exp(sweep='[["vehicle.tua_s", [1]]]'), r"'vehicle\.tua_s'"),
    ("sweep-dt", "batch", _exp(sweep='[["dt_s", [0.4]]]'), r"dt_s \(0\.4\) does not divide"),
    # names that would become unsafe folder and file names
    ("name-dotdot", "run", "scenarios:\n  ..: {}\n", r"scenario name '\.\.' is not allowed"),
    ("name-up", "run", "scenarios:\n  ../x: {}\n", r"scenario name '\.\./x' is not allowed"),
    ("name-abs", "run", "scenarios:\n  /abs: {}\n", r"scenario name '/abs' is not allowed"),
    ("name-subdir", "run", "scenarios:\n  sub/dir: {}\n", r"name 'sub/dir' is not allowed"),
    ("name-empty", "run", 'scenarios:\n  "": {}\n', r"scenario name '' is not allowed"),
    ("name-null", "run", "scenarios:\n  ~: {}\n", r"scenario name None is not allowed"),
    ("name-dot", "run", "scenarios:\n  .hidden: {}\n", r"name '\.hidden' is not allowed"),
    ("name-dash", "run", "scenarios:\n  -x: {}\n", r"scenario name '-x' is not allowed"),
    ("name-newline", "run", 'scenarios:\n  "a\\nb": {}\n', r"scenario name 'a\\nb' is not"),
    ("name-long", "run", "scenarios:\n  " + "a" * 200 + ": {}\n", r"scenario name 'aaaa"),
    (
        "error-name",
        "run",
        SCEN + "errors:\n  a/b: {}\n",
        r"errors: error name 'a/b' is not allowed",
    ),
    (
        "experiment-name",
        "batch",
        SCEN + "experiments:\n  ../../x: {scenarios: [s]}\n",
        r"name '\.\./\.\./x'",
    ),
    # duplicate runs in a matrix
    ("seed-negative", "batch", _exp(seeds="[0, -1]"), r"x: seeds must be >= 0, got -1"),
    (
        "int-huge",
        "run",
        SCEN + "    mpc: {horizon: " + "9" * 4000 + "}\n",
        r"horizon: 9{30}.*range",
    ),
    ("ctrl-newline", "batch", _exp(controllers='["mpc\\n"]'), r"unknown controller 'mpc\\n'"),
    ("dup-seed", "batch", _exp(seeds="[0, 0]"), r"x: seeds lists 0 twice"),
    ("dup-controller", "batch", _exp(controllers="[mpc, mpc]"), r"controllers lists 'mpc' tw"),
    ("dup-scenario-run", "batch", _exp(scenarios="[s, s]"), r"scenarios lists 's' twice"),
    ("dup-error", "batch", _exp(errors="[none, none]"), r"errors lists 'none' twice"),
    (
        "dup-sweep-value",
        "batch",
        _exp(sweep='[["vehicle.tau_s", [0.5, 0.50]]]'),
        r"the sweep of 'vehicle\.tau_s' lists 0\.5 twice",
    ),
    (
        "dup-sweep-key",
        "batch",
        _exp(sweep='[["vehicle.tau_s", [0.5]], ["vehicle.tau_s", [0.7]]]'),
        r"x: sweep lists 'vehicle\.tau_s' twice",
    ),
    ("paper-unknown-key", "paper", BASE + "  seeds: 1\n", r"paper: unknown key 'seeds'"),
    (
        "dup-paper-run",
        "paper",
        SCEN + "paper: {scenarios: [s], controllers: [mpc, mpc+q, mpc]}\n",
        r"paper: controllers lists 'mpc' twice",
    ),
    ("long-controller", "batch", _exp(controllers="[mpc" + "x" * 500 + "]"), r"'mpcxxx.*\.\.\."),
    # files and bytes
    ("empty-file", "run", "", r"unknown scenario 's' \(none defined\)"),
    ("empty-paper", "paper", "", r"no 'paper' section"),
    (
        "binary",
        "run",
        bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8)),
        r"UTF-8",
    ),
    ("nul-byte", "run", SCEN + "    description: a\x00b\n", r"not a YAML text file"),
    ("utf16", "run", SCEN.encode("utf-16"), r"not a UTF-8 text file"),
    ("huge-line", "run", SCEN + "    dt_s: " + "x" * 1_000_000 + "\n", r"got 'xxxx.*\.\.\."),
]


def _argv(command, path, out, text):
    if command == "run":
        return ["run", str(path), "--scenario", "s", "--plant", "pointmass", "--out", str(out)]
    if command == "batch":
        return ["batch", str(path), "--experiment", "x", "--out", str(out), "--jobs", "1"]
    return ["paper", "--config", str(path), "--out", str(out), "--seeds", "0"]


def _listing(folder):
    return sorted(p.name for p in folder.iterdir())


class _Noted(logging.Handler):
    """The log records of a call, as the CLI's stderr would show them."""

    def __init__(self, level):
        super().__init__(level)
        self.lines = []

    def emit(self, record):
        self.lines.append(f"{record.levelname} {record.name}: {record.getMessage()}")


def _check(capsys, tmp_path, argv, culprit, path):
    """Run ``argv`` and assert the one-line error naming the file and the culprit."""
    out = tmp_path / "o"
    cwd = tmp_path / "cwd"
    cwd.mkdir(exist_ok=True)
    before = (_listing(tmp_path), _listing(tmp_path.parent))
    old = os.getcwd()
    os.chdir(cwd)  # a default output folder (batch: results/<name>) would land here
    # In-process, logging and warnings go to pytest's handlers, not stderr: what the real CLI
    # would print as more lines (a WARNING, a warning) is caught here and must be nothing.
    noted = _Noted(logging.WARNING)
    logging.getLogger().addHandler(noted)
    try:
        with warnings.catch_warnings(record=True) as warned:
            warnings.simplefilter("always")
            code = main(argv)
    finally:
        logging.getLogger().removeHandler(noted)
        os.chdir(old)
    assert noted.lines == [] and [str(w.message) for w in warned] == []
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert code == 2, captured
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith("perl-sumo: error: ") and "Traceback" not in line
    assert str(path) in line, line
    assert re.search(culprit, line), line
    assert len(line) < 400, f"{len(line)} characters"
    assert captured.out == ""
    assert not out.exists() and _listing(cwd) == []
    assert (_listing(tmp_path), _listing(tmp_path.parent)) == before
    return line


def test_the_base_file_is_valid(tmp_path):
    p = tmp_path / "base.yaml"
    p.write_text(BASE)
    cfg = load_config(p)
    assert cfg.scenario("s").steps == 10 and list(cfg.experiments) == ["x"]


@pytest.mark.parametrize("case, command, text, culprit", CASES, ids=[c[0] for c in CASES])
def test_bad_file(tmp_path, capsys, case, command, text, culprit):
    path = tmp_path / "bad.yaml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    _check(capsys, tmp_path, _argv(command, path, tmp_path / "o", text), culprit, path)


@pytest.mark.parametrize("command", ["run", "batch", "paper"])
def test_missing_file(tmp_path, capsys, command):
    path = tmp_path / "nope.yaml"
    _check(capsys, tmp_path, _argv(command, path, tmp_path / "o", ""), r"file not found", path)


def test_a_folder_given_as_the_file(tmp_path, capsys):
    path = tmp_path / "dir.yaml"
    path.mkdir()
    _check(capsys, tmp_path, _argv("run", path, tmp_path / "o", ""), r"is a folder", path)


def test_unreadable_file(tmp_path, capsys):
    path = tmp_path / "secret.yaml"
    path.write_text(BASE)
    path.chmod(0)
    try:
        if os.access(path, os.R_OK):  # root: a chmod 000 file stays readable
            return test_a_file_that_fails_to_read(tmp_path, capsys)
        _check(capsys, tmp_path, _argv("run", path, tmp_path / "o", ""), r"denied", path)
    finally:
        path.chmod(0o644)


def test_a_file_that_fails_to_read(tmp_path, capsys):
    # Unreadable for root too: reading /proc/self/mem from offset 0 fails (EIO).
    path = Path("/proc/self/mem")
    line = _check(capsys, tmp_path, _argv("run", path, tmp_path / "o", ""), r"cannot read", path)
    assert "Input/output error" in line


def test_a_file_too_large(tmp_path, capsys):
    path = tmp_path / "huge.yaml"
    with path.open("wb") as f:  # sparse: no 17 MiB are written
        f.truncate(17 * 2**20)
    _check(capsys, tmp_path, _argv("run", path, tmp_path / "o", ""), r"larger than 16 MiB", path)


@pytest.mark.parametrize(
    "flag, value, culprit",
    [
        ("--scenario", "../../x", r"unknown scenario '\.\./\.\./x' \(valid: s\)"),
        ("--scenario", "y" * 10_000, r"unknown scenario 'y{30,}\.\.\.y{30,}' \(valid: s\)"),
        ("--error", "../e", r"unknown error '\.\./e'"),
    ],
)
def test_bad_names_on_the_command_line(tmp_path, capsys, flag, value, culprit):
    path = tmp_path / "base.yaml"
    path.write_text(BASE)
    out = str(tmp_path / "o")
    argv = ["run", str(path), "--scenario", "s", "--error", "none", "--plant", "pointmass"]
    argv[argv.index(flag) + 1] = value
    _check(capsys, tmp_path, [*argv, "--out", out], culprit, path)
