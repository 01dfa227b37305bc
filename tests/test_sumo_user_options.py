"""SUMO's configuration respected (issue 19, item 6): the outputs a ``.sumocfg`` and
``sumo.extra_args`` ask for go to each run's folder and are listed in its record (never shared
by two runs of a batch), ``extra_args`` is checked against SUMO's own option table, SUMO's
warnings are kept in the run's ``sumo.log``, and a ``.sumocfg`` without the ballistic step
method is warned about while SUMO runs ballistic all the same."""

import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import numpy as np
import pandas as pd
import pytest

from perl_sumo.cli import main
from perl_sumo.errors import ConfigError
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.plant import SumoPlant
from perl_sumo.sim.sumo.user_options import check_extra_args, sumocfg_outputs

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight"


def _straight(tmp_path: Path, extra_args: str = "[]", output: str = "") -> Path:
    """A copy of the straight road whose .sumocfg has no ballistic step method and asks for
    ``output`` (XML of the <output> section); its routes hold a vType SUMO warns about; an
    experiment of two runs (mpc, mpc+q) of a 6 s scenario with ``extra_args``."""
    folder = tmp_path / "net"
    shutil.copytree(STRAIGHT, folder)
    cfg = folder / "straight.sumocfg"
    text = cfg.read_text().replace('<step-method.ballistic value="true"/>', "")
    cfg.write_text(text.replace("</configuration>", f"<output>{output}</output></configuration>"))
    routes = folder / "straight.rou.xml"
    odd = '<vType id="odd" decel="4.5" emergencyDecel="2.0"/>'  # SUMO warns: below decel
    routes.write_text(routes.read_text().replace("</routes>", odd + "</routes>"))
    yaml = tmp_path / "s.yaml"
    yaml.write_text(f"""scenarios:
  road:
    duration_s: 6.0
    leader: {{profile: phases, speed_mps: 15.0, phases: [[1.0, 0.0], [2.0, 2.5]]}}
    sumo: {{sumocfg: net/straight.sumocfg, extra_args: {extra_args}}}
experiments:
  two: {{scenarios: [road], controllers: [mpc, mpc+q], errors: [none], seeds: [0]}}
""")
    return yaml


def _runs(out: Path) -> list[tuple[Path, dict]]:
    return [(p.parent, json.loads(p.read_text())) for p in sorted(out.glob("runs/*/record.json"))]


def test_user_outputs_go_to_each_run_folder_and_are_listed(tmp_path):
    yaml = _straight(
        tmp_path,
        extra_args='["--queue-output", "queues.xml", "--time-to-teleport", "300"]',
        output='<summary-output value="summary.xml"/><statistic-output value="out/stats.xml"/>',
    )
    assert main(["batch", str(yaml), "--out", str(tmp_path / "out")]) == 0
    runs = _runs(tmp_path / "out")
    assert len(runs) == 2
    # nothing next to the .sumocfg (main wrote one summary.xml there, shared by every run)
    assert sorted(p.name for p in (tmp_path / "net").iterdir()) == sorted(
        p.name for p in STRAIGHT.iterdir()
    )
    summaries = []
    for folder, record in runs:
        listed = record["outputs"]
        assert listed["summary"] == "summary.xml" and listed["queue"] == "queue.xml"
        assert listed["statistic"] == "statistic.xml" and listed["sumo_log"] == "sumo.log"
        for name in listed.values():
            assert (folder / name).is_file(), name
        # each run's own summary: one <step> per SUMO step of its run (0 .. 6 s by 0.1 s)
        steps = ET.parse(folder / "summary.xml").getroot().findall("step")
        assert len(steps) == 61 and float(steps[-1].get("time")) == pytest.approx(6.0)
        summaries.append((folder / "summary.xml").stat().st_ino)
    assert summaries[0] != summaries[1]  # two files, not one shared


def test_sumo_warnings_are_kept_and_a_non_ballistic_sumocfg_warned_about(tmp_path):
    yaml = _straight(tmp_path)
    assert main(["batch", str(yaml), "--out", str(tmp_path / "out")]) == 0
    for folder, record in _runs(tmp_path / "out"):
        log = (folder / record["outputs"]["sumo_log"]).read_text()
        assert "does not set step-method.ballistic" in log.splitlines()[0]
        assert "emergencyDecel" in log and "'odd'" in log  # SUMO's own warning, kept
        # ... and SUMO ran ballistic all the same: x_{k+1} = x_k + (v_k + v_{k+1}) dt / 2 for
        # the leader, which accelerates from 15 to 20 m/s (Euler's x_k + v_{k+1} dt is off)
        steps = pd.read_parquet(folder / "steps.parquet")
        lead = steps[steps["vehicle"] == 0].sort_values("time_s")
        p, v = lead["p_m"].to_numpy(), lead["v_mps"].to_numpy()
        assert np.ptp(v) > 4.0
        ballistic = p[:-1] + (v[:-1] + v[1:]) * 0.05
        assert np.abs(p[1:] - ballistic).max() < 1e-6
        assert np.abs(p[1:] - (p[:-1] + v[1:] * 0.1)).max() > 1e-3


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--no-such-option", "1"], "'--no-such-option' is not an option of this SUMO"),
        (["--seed", "3"], "--seed is set by perl-sumo"),
        (["--step-method.ballistic", "false"], "--step-method.ballistic is set by perl-sumo"),
        (["--net-file", "x.net.xml"], "--net-file is an input of the scenario"),
        (["--end", "10"], "--end would end SUMO early"),
        (["--output-prefix", "x_"], "--output-prefix would end SUMO early"),
        (["--summary-output", "/tmp/s.xml"], "outputs are written to the run folder"),
        (["--time-to-teleport"], "--time-to-teleport needs a value"),
        (["300"], "'300' is not an option"),
    ],
)
def test_extra_args_are_checked_against_sumos_options(args, match):
    with pytest.raises(ConfigError, match=match) as caught:
        check_extra_args(args, "s.yaml: scenarios.road.sumo.extra_args")
    assert "\n" not in str(caught.value)
    assert str(caught.value).startswith("s.yaml: scenarios.road.sumo.extra_args: ")


def test_extra_args_name_their_outputs_and_keep_booleans():
    outs = check_extra_args(
        [
            "--summary-output", "s.csv", "--lanechange-output=lc.xml", "--ignore-route-errors",
            "--device.ssm.file", "conflicts.xml", "--edgedata-output", "e.xml.gz",
        ],
        "k",
    )  # fmt: skip
    assert [(o.option, o.name) for o in outs] == [
        ("summary-output", "summary.csv"),  # SUMO writes CSV for a .csv name: kept
        ("lanechange-output", "lanechange.xml"),
        ("device.ssm.file", "ssm.xml"),
        ("edgedata-output", "edgedata-output.xml.gz"),  # edgedata.xml is perl-sumo's own
    ]


def test_a_sumocfg_naming_files_outside_the_run_folder_is_refused(tmp_path):
    cfg = tmp_path / "x.sumocfg"
    cfg.write_text('<configuration><output><output-prefix value="TIME_"/></output></configuration>')
    with pytest.raises(ConfigError, match=r"^k: .*x\.sumocfg sets output-prefix: its files"):
        sumocfg_outputs(cfg, "k")
    cfg.write_text(
        '<configuration><output><queue-output value="../q.xml"/></output></configuration>'
    )
    assert [(o.option, o.name) for o in sumocfg_outputs(cfg, "k")] == [
        ("queue-output", "queue.xml")
    ]


def test_a_refused_extra_arg_is_one_line_from_the_cli(tmp_path, capsys):
    yaml = _straight(tmp_path, extra_args='["--seed", "7"]')
    assert main(["batch", str(yaml), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "extra_args: --seed is set by perl-sumo" in err[0]
    assert not (tmp_path / "out" / "runs").exists() or not list((tmp_path / "out").glob("runs/*"))


def test_a_plant_made_directly_does_not_drop_extra_args():
    block = SumoScenario(sumocfg=str(STRAIGHT / "straight.sumocfg"), extra_args=("--scale", "2"))
    with pytest.raises(ConfigError, match=r"^sumo\.extra_args: .*SumoRun\(extra_args=\.\.\.\)"):
        SumoPlant(block, None, 1, 20.0, 0.1, Dynamics())
