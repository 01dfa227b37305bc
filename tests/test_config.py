"""The strict loader: shipped file, one-line errors naming file and key, documented keys."""

import dataclasses
import importlib.util
from pathlib import Path

import pytest

from perl_sumo import ConfigError, load_config
from perl_sumo.cli import main
from perl_sumo.errors import show
from perl_sumo.scenario import loop_settings, schema, settings, sumo_block
from perl_sumo.scenario.loader import check_name

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_file_loads(cfg):
    assert list(cfg.scenarios)[:2] == ["paper-s1", "paper-s2"]
    s2 = cfg.scenario("paper-s2")
    assert s2.steps == 150 and s2.followers == 4 and s2.spacing_m == 20.0
    assert s2.leader.phases == ((2.0, 0.0), (5.5, -2.0), (5.5, 2.0), (2.0, 0.0))
    assert s2.mpc.limits.d_min_m == 15.0 and s2.mpc.limits.d_max_m == 30.0
    assert cfg.error("affine-strong").c1 == 1.2


def _load(tmp_path, text):
    p = tmp_path / "s.yaml"
    p.write_text(text)
    return load_config(p)


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "scenarios:\n  a:\n    mpc: {horizn: 5}\n",
            r"s.yaml: scenarios.a.mpc: unknown key 'horizn' \(did you mean 'horizon'\?\)",
        ),
        ("scenarios:\n  a:\n    dt_s: fast\n", r"scenarios.a.dt_s: expected a number, got 'fast'"),
        ("scenarios:\n  a:\n    followers: 2.5\n", r"scenarios.a.followers: expected an integer"),
        ("scenarios:\n  a:\n    vehicle: {tau_s: 0}\n", r"scenarios.a.vehicle: tau_s must be > 0"),
        ("scenarios:\n  a:\n    mpc: {limits: {d_min_m: 40}}\n", r"d_min_m \(40.0\) must be <"),
        ("scenarios:\n  a:\n    spacing_m: 50\n", r"spacing_m \(50.0\) must lie within"),
        ("scenarios:\n  a:\n    leader: {profile: phase}\n", r"profile must be one of"),
        (
            "scenarios:\n  a:\n    leader: {profile: constant, phases: [[1, 1]]}\n",
            r"phases is only used by profile 'phases'",
        ),
        (
            "scenario:\n  a: {}\n",
            r"unknown top-level key 'scenario' \(did you mean 'scenarios'\?\)",
        ),
        ("errors:\n  affine: {c0: 1}\n", r"errors.affine: 'affine' is a built-in preset"),
        ("errors:\n  e1: {c3: 1}\n", r"errors.e1: unknown key 'c3'"),
        (
            "scenarios:\n  a: {}\npaper: {scenarios: [b]}\n",
            r"paper.scenarios: unknown scenario 'b'",
        ),
        (
            "scenarios:\n  a: {}\npaper: {scenarios: [a], controllers: [mpc+x]}\n",
            r"paper.controllers: unknown controller 'mpc\+x'",
        ),
        ("scenarios:\n  a: [1, 2\n", r"s.yaml: malformed YAML at line \d+"),
        ("scenarios:\n  a:\n    sumo: {route: r}\n", r"scenarios.a.sumo: sumocfg is required"),
        (
            "scenarios:\n  a:\n    sumo: {sumocfg: c, sumocfg_file: d}\n",
            r"scenarios.a.sumo: unknown key 'sumocfg_file' \(did you mean 'sumocfg'\?\)",
        ),
        (
            "scenarios:\n  a:\n    sumo: {sumocfg: c, fcd_gzip: yes please}\n",
            r"scenarios.a.sumo.fcd_gzip: expected true or false",
        ),
        ("scenarios:\n  a:\n    sumo: {sumocfg: c, depart_s: -1}\n", r"depart_s must be >= 0"),
        (
            "scenarios:\n  a:\n    sumo: {sumocfg: c, followers: [x, y]}\n",
            r"taking over followers needs a leader id",
        ),
        (
            "scenarios:\n  a:\n    sumo: {sumocfg: c, leader: L, followers: [x, y], "
            "follower_prefix: f}\n",
            r"give one of followers, follower_prefix, follower_vtype",
        ),
        (
            "scenarios:\n  a:\n    followers: 3\n"
            "    sumo: {sumocfg: c, leader: L, followers: [x]}\n",
            r"sumo.followers lists 1 vehicles but followers is 3",
        ),
        ("scenarios:\n  a:\n    leader: {profile: sumo}\n", r"leader profile 'sumo' needs a sumo"),
    ],
)
def test_bad_input_gives_one_line_errors(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message) as info:
        _load(tmp_path, text)
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.yaml: file not found"):
        load_config(tmp_path / "nope.yaml")


def test_cli_prints_one_line_and_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenarios:\n  a:\n    mpc: {horizn: 5}\n")
    assert main(["paper", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("perl-sumo: error: ") and "horizn" in err and "\n" not in err
    assert "Traceback" not in err


def _doc_module():
    spec = importlib.util.spec_from_file_location(
        "make_config_doc", ROOT / "docs" / "make_config_doc.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_docs_are_generated_from_the_config_and_cover_every_key():
    doc = _doc_module()
    assert (ROOT / "docs" / "config.md").read_text() == doc.render(), (
        "docs/config.md is stale: run python docs/make_config_doc.py"
    )
    classes = [
        c
        for m in (schema, settings, loop_settings, sumo_block)
        for c in vars(m).values()
        if isinstance(c, type)
        and dataclasses.is_dataclass(c)
        and c is not schema.Config
        and c.__module__ == m.__name__
    ]
    assert {c for c, _ in doc.SECTIONS} == set(classes)
    for cls in classes:
        described = doc._docstrings(cls)
        for f in dataclasses.fields(cls):
            if not (cls is schema.Scenario and f.name == "name"):
                assert described.get(f.name), f"{cls.__name__}.{f.name} has no docstring"


def test_merge_keys_and_small_aliases_still_work(tmp_path):
    cfg = _load(
        tmp_path,
        "scenarios:\n  a: &a {duration_s: 3.0, followers: 2}\n"
        "  b: {<<: *a, duration_s: 4.0}\n"
        "experiments:\n  e: {scenarios: [a, b], seeds: &s [0, 1]}\n"
        "  f: {scenarios: [a], seeds: *s}\n",
    )
    assert cfg.scenario("b").duration_s == 4.0 and cfg.scenario("b").followers == 2
    assert cfg.experiments["f"].seeds == (0, 1)


def test_show_quotes_at_most_80_characters_of_any_value():
    bomb: list = ["lol"] * 10
    for _ in range(9):  # 10**9 strings, shared: a full repr would never end
        bomb = [bomb] * 10
    for value in (bomb, "x" * 10**6, 10**400, "a\nb"):
        assert len(show(value)) <= 80 and "\n" not in show(value)
    assert show("horizn") == "'horizn'" and show(2.5) == "2.5"


@pytest.mark.parametrize(
    "name, ok",
    [("paper-s1", True), ("a.b_c+D9", True), ("1", True), ("x" * 64, True), ("x" * 65, False)]
    + [(n, False) for n in ("..", ".a", "-a", "a/b", "a b", "a:b", "ä")],
)
def test_safe_names(name, ok):
    if ok:
        assert check_name(name, "f", "scenario") == name
    else:
        with pytest.raises(ConfigError, match="is not allowed: use letters, digits"):
            check_name(name, "f", "scenario")


def test_integer_keys_are_names():
    assert check_name(7, "f", "seed") == "7"


@pytest.mark.parametrize(
    "duration_s, dt_s, ok",
    [(15.0, 0.1, True), (0.3, 0.1, True), (100.0, 0.05, True), (3.0, 0.4, False)],
)
def test_dt_must_divide_the_duration(duration_s, dt_s, ok):
    if ok:  # 0.3 / 0.1 = 2.9999999999999996 in floating point: within 1e-9
        assert schema.Scenario("a", duration_s=duration_s, dt_s=dt_s).steps == round(
            duration_s / dt_s
        )
    else:
        with pytest.raises(ValueError, match=r"nearest valid durations are 2.8 and 3.2"):
            schema.Scenario("a", duration_s=duration_s, dt_s=dt_s)


@pytest.mark.parametrize(
    "leader, ok",
    [
        ("{speed_mps: 40}", True),  # on the bound v_max is allowed
        ("{speed_mps: 40.001}", False),
        # 15 s + 20 x 0.1 s: the horizon reaches 17 s; 38 + 1 x 2 = 40 at t = 17 s
        ("{profile: phases, speed_mps: 38, phases: [[15.0, 0.0], [2.0, 1.0]]}", True),
        ("{profile: phases, speed_mps: 38, phases: [[15.0, 0.0], [3.0, 1.0]]}", True),
        ("{profile: phases, speed_mps: 38, phases: [[14.9, 0.0], [2.2, 1.0]]}", False),
        ("{profile: sinusoid, speed_mps: 37, amplitude_mps: 3, period_s: 4}", True),
        ("{profile: sinusoid, speed_mps: 37, amplitude_mps: 3.01, period_s: 4}", False),
    ],
)
def test_leader_speed_within_the_mpc_limits(tmp_path, leader, ok):
    text = f"scenarios:\n  a:\n    leader: {leader}\n"
    if ok:
        _load(tmp_path, text)
    else:
        with pytest.raises(ConfigError, match=r"scenarios\.a\.leader: .* above mpc\.limits\.v_max"):
            _load(tmp_path, text)
