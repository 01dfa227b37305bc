"""CAV traffic from the command line: `perl-sumo run` and `batch` on a scenario with `sumo.cavs`
write the usual run folder (record, step log with platoon_id and role, events, SUMO's outputs),
refuse what cannot run in one line before anything is written, run share 0 once as the
reference run, resume, and scale the demand with SUMO's --scale."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import sumolib

from perl_sumo.cli import main
from perl_sumo.experiments.batch import expand, unique
from perl_sumo.scenario.loader import load_config

ROOT = Path(__file__).resolve().parents[1]
CORRIDOR = ROOT / "sumo_scenarios" / "corridor" / "corridor.sumocfg"

pytestmark = pytest.mark.sumo


def _yaml(tmp_path: Path, cavs: str = "{share: 0.5}", extra: str = "") -> Path:
    path = tmp_path / "cavs.yaml"
    path.write_text(f"""scenarios:
  c:
    duration_s: 20.0
    sumo:
      sumocfg: {CORRIDOR}
      depart_s: 40.0
      kpi_edges: [main_0, main_accel]
      cavs: {cavs}{extra}
errors:
  wobbly: {{c0: 0.1, c1: 1.1, noise_std_mps: 0.3, drift_per_s: [0.0, -0.01, 0.0]}}
experiments:
  pen:
    scenarios: [c]
    controllers: [mpc]
    errors: [affine]
    seeds: [0]
    sweep: [["sumo.cavs.share", [0.0, 0.5]]]
""")
    return path


def _run(tmp_path: Path, *args: str) -> tuple[int, Path]:
    out = tmp_path / "out"
    code = main(["run", str(_yaml(tmp_path)), "--scenario", "c", "--out", str(out), *args])
    return code, out


def test_run_writes_the_folder_of_a_cav_traffic_run(tmp_path, capsys):
    code, out = _run(tmp_path, "--controller", "mpc+q", "--error", "affine")
    record = json.loads((out / "record.json").read_text())
    collided = list(sumolib.xml.parse(str(out / "collisions.xml"), "collision"))
    # the status is SUMO's word: a collision whenever its collision output has one
    assert record["status"] == ("collision" if collided else "ok")
    assert code == (1 if collided else 0)
    assert record["metrics"]["collisions"] == len(collided)
    assert record["outputs"] == {
        "steps": "steps.parquet",
        "events": "events.parquet",
        "collisions": "collisions.xml",
        "tripinfo": "tripinfo.xml",
        "edgedata": "edgedata.xml",
        "netdata": "netdata.xml",
        "netemissions": "netemissions.xml",
        "sumo_log": "sumo.log",  # SUMO's warnings and errors
    }
    steps = pd.read_parquet(out / "steps.parquet")
    events = pd.read_parquet(out / "events.parquet")
    assert {"platoon_id", "role"} <= set(steps.columns)
    assert set(steps["role"]) <= {"leader", "follower", "joining", "leaving", "free"}
    assert list(events.columns) == ["time_s", "vehicle", "platoon", "kind", "reason"]
    # the CAVs' trip KPIs are SUMO's tripinfo of exactly the logged CAVs
    cavs = set(steps["vehicle_id"])
    assert record["traffic"]["cavs"]["vehicles"] == len(cavs) == record["metrics"]["cavs"]
    trips = list(sumolib.xml.parse(str(out / "tripinfo.xml"), "tripinfo"))
    assert record["traffic"]["all"]["vehicles"] == len(trips)
    assert {e["edge"] for e in record["traffic"]["edges"]} == {"main_0", "main_accel"}
    # the measurement window starts at depart_s (40 s): the warm-up is left out
    assert record["traffic"]["window"]["begin_s"] == 40.0
    printed = capsys.readouterr().out
    assert f"{len(cavs)} CAVs" in printed and "platoons formed" in printed


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--controller", "mpc+oracle"), "not 'mpc+oracle'"),
        (("--plant", "pointmass"), "runs in SUMO, not on the pointmass plant"),
        (("--error", "wobbly"), "constant error"),
        (("--controller", "sumo:cacc:native"), "use 'sumo:cacc'"),
    ],
)
def test_what_cav_traffic_cannot_run_is_refused_in_one_line_without_a_record(
    tmp_path, capsys, args, words
):
    code, out = _run(tmp_path, *args)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and words in err, err
    assert not (out / "record.json").exists()


def test_a_missing_cav_vtype_is_refused_before_sumo_starts(tmp_path, capsys):
    path = _yaml(tmp_path, "{share: 0.5, vtype: robo}")
    out = tmp_path / "out"
    assert main(["run", str(path), "--scenario", "c", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "vType 'robo' is not defined" in err and not (out / "record.json").exists()


def test_share_0_is_run_once_per_seed_as_the_reference_run(tmp_path):
    cfg = load_config(_yaml(tmp_path))
    specs = unique(expand(cfg, "pen"))
    assert [(s.controller, dict(s.params)["sumo.cavs.share"]) for s in specs] == [
        ("reference", 0.0),
        ("mpc", 0.5),
    ]


@pytest.mark.slow
def test_a_cav_batch_runs_resumes_and_reports(tmp_path, capsys):
    path = _yaml(tmp_path)
    out = tmp_path / "batch"
    argv = ["batch", str(path), "--experiment", "pen", "--out", str(out)]
    assert main(argv) in (0, 1)  # a collision is a result, exit 1
    summary = pd.read_csv(out / "summary.csv")
    assert sorted(summary["controller"]) == ["mpc", "reference"]
    ref = out / "runs" / summary.loc[summary["controller"] == "reference", "run_id"].iloc[0]
    record = json.loads((ref / "record.json").read_text())
    assert record["metrics"]["cavs"] == 0 and record["traffic"]["all"]["vehicles"] > 0
    stamp = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/record.json")}
    assert main(argv) in (0, 1)  # resumed: nothing redone
    assert {p: p.stat().st_mtime_ns for p in stamp} == stamp
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    assert "penetration.md" in capsys.readouterr().out
    table = pd.read_csv(out / "report" / "penetration_share.csv")
    # the reference run is the share-0 point of the controller
    assert list(zip(table["controller"], table["share"], strict=True)) == [
        ("mpc", 0.0),
        ("mpc", 0.5),
    ]
    assert (out / "report" / "figures" / "c__kpis_vs_share.png").is_file()


def test_demand_scale_is_sumos_scale(tmp_path):
    counts = {}
    for scale in (1.0, 2.0):
        path = _yaml(tmp_path, "{share: 0.0}", f"\n      demand_scale: {scale}")
        out = tmp_path / f"s{scale}"
        assert main(["run", str(path), "--scenario", "c", "--out", str(out)]) == 0
        trips = list(sumolib.xml.parse(str(out / "tripinfo.xml"), "tripinfo"))
        counts[scale] = len(trips)
    # every flow inserts twice its vehicles at scale 2 (insertion backlog aside)
    assert 1.7 * counts[1.0] <= counts[2.0] <= 2.0 * counts[1.0] + 2


@pytest.mark.parametrize("bad", ["0", "-1", ".nan", "'x'"])
def test_a_bad_demand_scale_is_refused_naming_the_key(tmp_path, capsys, bad):
    path = _yaml(tmp_path, extra=f"\n      demand_scale: {bad}")
    assert main(["run", str(path), "--scenario", "c", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "demand_scale" in err and len(err.strip().splitlines()) == 1


def test_demand_scale_1_keeps_every_run_id():
    cfg = load_config(ROOT / "scenarios.yaml")
    spec = expand(cfg, "corridor-perl")[0]
    assert "demand_scale" not in spec.resolved["scenario"]["sumo"]


def test_the_simpla_baseline_runs_from_the_cli_and_only_on_cav_traffic(tmp_path, capsys):
    code, out = _run(tmp_path, "--controller", "simpla", "--error", "none")
    record = json.loads((out / "record.json").read_text())
    assert code in (0, 1) and record["controller"] == "simpla"
    steps = pd.read_parquet(out / "steps.parquet")
    assert steps["platoon_id"].str.startswith("simpla:").any() or steps["platoon_id"].eq("").all()
    # a batch of a scenario without sumo.cavs refuses it in one line, before any run
    path = tmp_path / "plain.yaml"
    path.write_text(f"""scenarios:
  p:
    duration_s: 5.0
    sumo: {{sumocfg: {CORRIDOR}, depart_s: 10.0}}
experiments:
  e: {{scenarios: [p], controllers: [simpla], errors: [none], seeds: [0]}}
""")
    capsys.readouterr()
    assert main(["batch", str(path), "--experiment", "e", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "simpla runs CAV traffic only" in err and not (tmp_path / "b").exists()
