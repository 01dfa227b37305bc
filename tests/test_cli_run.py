"""`perl-sumo run` end to end: outputs, SUMO's files, and a vehicle that leaves mid-run."""

import gzip
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from perl_sumo.cli import main

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"


def _yaml(tmp_path, sumo_extra=""):
    p = tmp_path / "s.yaml"
    p.write_text(f"""scenarios:
  s2:
    duration_s: 15.0
    leader: {{profile: phases, speed_mps: 15.0, phases: [[2, 0], [5.5, -2], [5.5, 2], [2, 0]]}}
    sumo: {{sumocfg: {STRAIGHT}, fcd_gzip: true{sumo_extra}}}
""")
    return p


@pytest.mark.sumo
def test_run_writes_fcd_steps_and_summary(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(
            [
                "run",
                str(_yaml(tmp_path)),
                "--scenario",
                "s2",
                "--controller",
                "mpc+q",
                "--error",
                "affine",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    # one batch run folder: record.json, steps.parquet, SUMO's fcd.xml.gz and collisions.xml
    record = json.loads((out / "record.json").read_text())
    assert record["status"] == "ok" and record["plant"] == "sumo"
    assert record["experiment"] == "run" and record["run_id"].startswith("s2__affine__mpc-q__seed0")
    m = record["metrics"]
    assert m["collisions"] == 0 and m["cutins"] == 0
    for key in ("CAE_p", "CAE_v", "MAE_p", "MAE_v", "min_spacing_m", "min_ttc_s"):
        assert np.isfinite(m[key])
    assert record["outputs"] == {
        "steps": "steps.parquet",
        "fcd": "fcd.xml.gz",
        "collisions": "collisions.xml",
        "tripinfo": "tripinfo.xml",
        "netdata": "netdata.xml",
        "netemissions": "netemissions.xml",
        "sumo_log": "sumo.log",  # SUMO's warnings (none here: an empty log)
    }
    assert (out / "sumo.log").read_text() == ""
    assert record["timing"]["run"]["steps"] == 150 == record["timing"]["plant"]["steps"]
    assert record["wall_time_s"] > 0 and record["peak_rss_mb"] > 0
    # the real-time factor of the control loop alone: SUMO's start-up and the insertion before
    timing = record["timing"]
    control_s = timing["run"]["loop"] - timing["plant"]["reset"]
    assert record["realtime_factor"] == pytest.approx(record["simulated_s"] / control_s)
    assert record["simulated_s"] == pytest.approx(15.0)
    assert record["startup_s"] == pytest.approx(record["loop_wall_s"] - control_s)
    assert record["startup_s"] >= timing["plant"]["reset"] > 0
    # when control started in SUMO time, and the waits for it (inserted at depart_s 0: none)
    placement = record["placement"]
    assert placement["t0_sumo_s"] == placement["start_wait_s"] == 0.0
    assert placement["formation_wait_s"] == 0.0 and placement["insert_retries"] == 0
    assert placement["sumo_collisions"] == 0 == placement["red_light_violations"]
    steps = pd.read_parquet(out / "steps.parquet")
    assert steps["time_s"].max() == pytest.approx(15.0)
    assert (out / "collisions.xml").exists()
    with gzip.open(out / "fcd.xml.gz", "rt") as f:
        fcd = f.read()
    for vid in ("leader", "f1", "f2", "f3", "f4"):
        assert f'id="{vid}"' in fcd
    assert "acceleration=" in fcd
    assert "ok: CAE_p" in capsys.readouterr().out


@pytest.mark.sumo
def test_leader_arriving_mid_run_ends_it_ok_with_the_outputs(tmp_path, capsys):
    # Inserted 60 m before the end of the 3 km road: the leader arrives after about 4 s, which
    # ends the run normally (tests/test_sumo_run_end.py; a follower that leaves aborts it).
    out = tmp_path / "out"
    code = main(
        [
            "run",
            str(_yaml(tmp_path, ", depart_pos_m: 2940")),
            "--scenario",
            "s2",
            "--controller",
            "mpc",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    record = json.loads((out / "record.json").read_text())
    assert record["status"] == "ok"
    assert record["message"].startswith("the leader 'leader' arrived at the end of its route")
    steps = pd.read_parquet(out / "steps.parquet")
    assert 2.0 < steps["time_s"].max() < 6.0  # the rows up to the departure are kept
    assert (out / "fcd.xml.gz").stat().st_size > 1000
    assert "Traceback" not in capsys.readouterr().err


def test_missing_sumocfg_is_one_line(tmp_path, capsys):
    p = tmp_path / "s.yaml"
    p.write_text("scenarios:\n  a:\n    sumo: {sumocfg: nowhere.sumocfg}\n")
    assert main(["run", str(p), "--scenario", "a", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("perl-sumo: error: ") and "nowhere.sumocfg" in err and "\n" not in err


@pytest.mark.sumo
@pytest.mark.parametrize(
    "controller, applied", [("sumo:idm", 1.0), ("sumo:eidm", 0.0), ("sumo:krauss:native", 0.0)]
)
def test_sumo_baselines_run_and_say_whether_the_error_applied(tmp_path, controller, applied):
    out = tmp_path / "out"
    assert (
        main(
            [
                "run",
                str(_yaml(tmp_path)),
                "--scenario",
                "s2",
                "--controller",
                controller,
                "--error",
                "affine",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    record = json.loads((out / "record.json").read_text())
    assert record["status"] == "ok" and record["metrics"]["error_applied"] == applied
    assert record["metrics"]["solver_failures"] == 0
    steps = pd.read_parquet(out / "steps.parquet")
    f = steps[steps.vehicle >= 1]
    if applied:  # the actuation error stands between the model's command and the vehicle
        noise = f["u_applied_mps"] - (0.1 + 1.1 * f["u_cmd_mps"])
        assert noise.dropna().std() == pytest.approx(0.3, rel=0.2)


def test_sumo_baseline_needs_the_sumo_plant(tmp_path, capsys):
    assert (
        main(
            [
                "run",
                str(ROOT / "scenarios.yaml"),
                "--scenario",
                "sinusoid",
                "--controller",
                "sumo:krauss",
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "needs the SUMO plant" in err and "\n" not in err.strip()
    assert (
        main(
            [
                "run",
                str(ROOT / "scenarios.yaml"),
                "--scenario",
                "sinusoid",
                "--controller",
                "sumo:nonsense",
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "unknown SUMO car-following model 'nonsense'" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra, culprit",
    [
        (", depart_pos_m: -1", "depart_pos_m must be >= 0 (or null: I x spacing + 10), got -1"),
        (", lookahead_m: 0", "lookahead_m must be > 0"),
        (", leader: v0", "a taken-over leader needs followers"),
    ],
)
def test_bad_sumo_block_is_one_line(tmp_path, capsys, extra, culprit):
    """depart_pos_m's old -1 sentinel is refused (null is the default); the block's own rules."""
    args = ["run", str(_yaml(tmp_path, extra)), "--scenario", "s2", "--out", str(tmp_path / "o")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("perl-sumo: error: ") and culprit in err and "\n" not in err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_run_on_the_point_mass_plant_counts_no_traffic(tmp_path, capsys):
    out = tmp_path / "pm"
    args = ["run", str(ROOT / "scenarios.yaml"), "--scenario", "paper-s1", "--plant", "pointmass"]
    assert main([*args, "--controller", "mpc", "--out", str(out)]) == 0
    record = json.loads((out / "record.json").read_text())
    assert sorted(p.name for p in out.iterdir()) == ["record.json", "steps.parquet"]
    assert record["plant"] == "pointmass" and record["outputs"] == {"steps": "steps.parquet"}
    assert record["metrics"]["collisions"] == 0 and record["metrics"]["cutins"] == 0
    assert "emergency_brakes" not in record["metrics"]  # the point-mass plant has none
    line = capsys.readouterr().out
    assert line.startswith("ok: CAE_p ") and line.count("\n") == 1


def test_point_mass_collision_is_counted_once(tmp_path):
    # An actuation bias of +20 m/s: the followers drive at >= 20 m/s (commands are >= 0)
    # behind a 15 m/s leader, 20 m apart, and the first one reaches it within seconds.
    p = tmp_path / "c.yaml"
    p.write_text(
        "errors:\n  push: {c0: 20.0, c1: 1.0, c2: 0.0, noise_std_mps: 0.0}\n"
        "scenarios:\n  s1:\n    duration_s: 15.0\n"
        "    leader: {profile: constant, speed_mps: 15.0}\n"
    )
    out = tmp_path / "o"
    args = ["run", str(p), "--scenario", "s1", "--controller", "mpc", "--error", "push"]
    assert main([*args, "--out", str(out)]) == 1
    record = json.loads((out / "record.json").read_text())
    assert record["status"] == "collision"
    assert record["message"].startswith("collision: follower 1")
    assert record["metrics"]["collisions"] == 1
    assert pd.read_parquet(out / "steps.parquet")["time_s"].max() < 5.0


def test_help_names_every_subcommand_and_controller(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    top = " ".join(capsys.readouterr().out.split())
    for command in ("perl-sumo paper", "perl-sumo run", "perl-sumo batch", "perl-sumo report"):
        assert command in top
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in (
        "mpc,",
        "mpc+q",
        "mpc+nn",
        "mpc+oracle (the ceiling, not a controller",
        "sumo:<model>[:native]",
    ):
        assert name in text
