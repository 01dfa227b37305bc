"""Bad input that used to be found late (issue 21): SUMO files that name what the network does
not have, delays that round to nothing or outlast the run, vehicles longer than the spacing.
Each case runs the real CLI in a subprocess: exit 2, one line naming the culprit, before SUMO
starts, and no record left behind (an earlier run in the folder untouched)."""

import json
from pathlib import Path

import pytest
from test_faults import _cli, _one_line

from perl_sumo.scenario.loop_settings import LinkConfig

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight"


def _scenario_file(tmp_path, extra="", sumo=None):
    """Scenario ``s`` (two followers, 5 s) with the YAML lines ``extra`` and, if given, the
    flow-style ``sumo`` block."""
    text = "scenarios:\n  s:\n    duration_s: 5.0\n    followers: 2\n" + extra
    if sumo is not None:
        text += f"    sumo: {sumo}\n"
    path = tmp_path / "f.yaml"
    path.write_text(text)
    return path


def _with_additional(tmp_path, body):
    """The straight road's configuration with one additional file holding ``body``."""
    folder = tmp_path / "net"
    folder.mkdir()
    for f in STRAIGHT.iterdir():
        (folder / f.name).write_bytes(f.read_bytes())
    (folder / "x.add.xml").write_text(f"<additional>{body}</additional>\n")
    cfg = (folder / "straight.sumocfg").read_text()
    cfg = cfg.replace("</input>", '<additional-files value="x.add.xml"/></input>')
    (folder / "x.sumocfg").write_text(cfg)
    return f"{{sumocfg: {folder / 'x.sumocfg'}}}"


def _run(cfg, out):
    return _cli(
        "run", cfg, "--scenario", "s", "--controller", "mpc", "--error", "none", "--out", out
    )


@pytest.mark.sumo
@pytest.mark.parametrize(
    "case, culprit",
    [
        ("kpi_edges", r"sumo\.kpi_edges: edge 'nope' is not in the network .*straight\.net\.xml"),
        ("signal", r"<tlLogic id='J'> programmes a traffic light that is not in the network"),
        ("detector", r"<inductionLoop id='d'> is on lane 'road_3', which is not in the network"),
    ],
)
def test_sumo_inputs_naming_what_the_network_lacks_are_refused_before_sumo_starts(
    tmp_path, case, culprit
):
    if case == "kpi_edges":
        sumo = f"{{sumocfg: {STRAIGHT / 'straight.sumocfg'}, kpi_edges: [road, nope]}}"
    elif case == "signal":
        sumo = _with_additional(
            tmp_path,
            '<tlLogic id="J" type="static" programID="0" offset="0">'
            '<phase duration="1000" state="G"/></tlLogic>',
        )
    else:
        sumo = _with_additional(
            tmp_path, '<inductionLoop id="d" lane="road_3" pos="10" period="60" file="NUL"/>'
        )
    cfg, out = _scenario_file(tmp_path, sumo=sumo), tmp_path / "o"
    proc = _run(cfg, out)
    assert proc.returncode == 2 and proc.stdout == ""
    _one_line(proc.stderr, culprit)
    assert not out.exists()  # no failed record, no folder


@pytest.mark.sumo
def test_bad_input_found_after_loading_leaves_an_earlier_run_untouched(tmp_path):
    good = _scenario_file(tmp_path, sumo=f"{{sumocfg: {STRAIGHT / 'straight.sumocfg'}}}")
    out = tmp_path / "o"
    assert _run(good, out).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    bad = tmp_path / "bad.yaml"
    bad.write_text(good.read_text().replace("}", ", kpi_edges: [nope]}"))
    proc = _run(bad, out)
    assert proc.returncode == 2
    _one_line(proc.stderr, r"kpi_edges: edge 'nope'")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.sumo
def test_sumo_refusing_to_start_is_recorded_in_its_own_words(tmp_path):
    # A vType attribute that is not a number: perl-sumo does not check it, SUMO refuses it.
    cfg = _scenario_file(tmp_path, sumo=_with_additional(tmp_path, '<vType id="z" accel="x"/>'))
    out = tmp_path / "o"
    proc = _run(cfg, out)
    assert proc.returncode == 1 and proc.stderr == ""  # SUMO's words are not left on stderr
    record = json.loads((out / "record.json").read_text())
    assert record["status"].startswith("aborted: SUMO did not start: Error: ")
    assert "accel" in record["status"] and "Cannot be parsed to float" in record["status"]
    assert "accel" in proc.stdout


@pytest.mark.parametrize(
    "extra, culprit",
    [
        (
            "    comms: {uplink: {delay_s: 1.0e+300}}\n",
            r"comms\.uplink\.delay_s \(1e\+300 s\) must be shorter than the run \(50 steps",
        ),
        (
            "    comms: {downlink: {delay_steps: 50}}\n",
            r"comms\.downlink\.delay_steps \(50 steps\) must be shorter than the run",
        ),
        (
            "    comms: {uplink: {delay_s: 0.04}}\n",
            r"comms\.uplink\.delay_s \(0\.04 s\) rounds to 0 steps of dt_s 0\.1 s",
        ),
        (
            "    sensing: {delay_steps: 50}\n",
            r"sensing\.delay_steps \(50\) must be shorter than the run \(50 steps\)",
        ),
        (
            "    spacing_m: 20.0\n"
            "    spacing_policy: {kind: time_gap, s0_m: 3.0, time_gap_s: 1.0}\n"
            "    mpc: {limits: {d_min_m: 7.6, d_max_m: 60.0}}\n"
            "    vehicles: [{follower: 1, length_m: 30.0}]\n",
            r"spacing_m \(20\) must exceed the length of follower 2's predecessor \(30 m\)",
        ),
    ],
    ids=["delay-overflow", "delay-run-length", "delay-0-steps", "sensing-run-length", "truck-30m"],
)
def test_delays_and_lengths_that_make_no_sense_are_one_line(tmp_path, extra, culprit):
    cfg, out = _scenario_file(tmp_path, extra), tmp_path / "o"
    proc = _run(cfg, out)
    assert proc.returncode == 2 and proc.stdout == ""
    _one_line(proc.stderr, culprit)
    assert not out.exists()


@pytest.mark.parametrize(
    "delay_s, steps", [(0.05, 1), (0.1, 1), (0.15, 2), (0.25, 3), (0.35, 4), (0.45, 5), (1.05, 11)]
)
def test_a_delay_rounds_half_up_to_whole_steps_whatever_the_float_quotient(delay_s, steps):
    # 0.15 / 0.1 = 1.4999999999999998 and 0.35 / 0.1 = 3.4999999999999996 in floating point
    assert LinkConfig(delay_s=delay_s).delay(0.1) == steps


@pytest.mark.sumo
@pytest.mark.parametrize("name, shown", [("a:b", "':'"), ("a,b", "','")])
def test_an_out_folder_sumo_cannot_name_is_refused_before_anything_is_written(
    tmp_path, name, shown
):
    # SUMO reads "a:b" in an output option as host:port and "a,b" as a list of two files:
    # on main this ran into "Output device ... has not been created" or a failed record.
    cfg = _scenario_file(tmp_path, sumo=f"{{sumocfg: {STRAIGHT / 'straight.sumocfg'}}}")
    out = tmp_path / name
    proc = _run(cfg, out)
    assert proc.returncode == 2 and proc.stdout == ""
    _one_line(proc.stderr, rf"--out .*{name}: its path holds {shown}")
    assert not out.exists()
