"""`perl-sumo run` end to end: outputs, SUMO's files, and a vehicle that leaves mid-run."""

import gzip
from pathlib import Path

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
    stem = out / "s2__affine__mpc-q__seed0"
    summary = pd.read_csv(f"{stem}.summary.csv")
    assert len(summary) == 1 and summary["status"][0] == "ok"
    assert summary["plant"][0] == "sumo" and summary["collisions"][0] == 0
    for col in ("CAE_p", "CAE_v", "MAE_p", "MAE_v", "min_spacing_m", "solver_failures"):
        assert summary[col].notna().all()
    steps = pd.read_csv(f"{stem}.steps.csv")
    assert steps["time_s"].max() == pytest.approx(15.0)
    with gzip.open(f"{stem}.fcd.xml.gz", "rt") as f:
        fcd = f.read()
    for vid in ("leader", "f1", "f2", "f3", "f4"):
        assert f'id="{vid}"' in fcd
    assert "acceleration=" in fcd
    assert "ok: CAE_p" in capsys.readouterr().out


@pytest.mark.sumo
def test_vehicle_leaving_mid_run_keeps_the_outputs(tmp_path, capsys):
    # Inserted 60 m before the end of the 3 km road: the leader arrives after about 4 s.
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
    assert code == 1
    stem = out / "s2__affine__mpc__seed0"
    summary = pd.read_csv(f"{stem}.summary.csv")
    assert summary["status"][0].startswith("aborted: vehicle 'leader' left the simulation")
    steps = pd.read_csv(f"{stem}.steps.csv")
    assert 2.0 < steps["time_s"].max() < 6.0  # the rows up to the departure are kept
    assert Path(f"{stem}.fcd.xml.gz").stat().st_size > 1000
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
    name = controller.replace(":", "-")
    summary = pd.read_csv(out / f"s2__affine__{name}__seed0.summary.csv")
    assert summary["status"][0] == "ok" and summary["error_applied"][0] == applied
    assert summary["solver_failures"][0] == 0
    steps = pd.read_csv(out / f"s2__affine__{name}__seed0.steps.csv")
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
