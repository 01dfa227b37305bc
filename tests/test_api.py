"""The Python API: ps.run chooses the plant as the CLI does and takes names; ps.load_batch;
the CLI's --version, positional config for every subcommand, help texts."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

import perl_sumo as ps
from perl_sumo.cli import main

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"


def _yaml(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(f"""scenarios:
  road:
    duration_s: 8.0
    leader: {{profile: constant, speed_mps: 15.0}}
    sumo: {{sumocfg: {STRAIGHT}}}
  flat:
    duration_s: 8.0
    leader: {{profile: constant, speed_mps: 15.0}}
experiments:
  tiny: {{scenarios: [road], controllers: [mpc, mpc+q], errors: [none], seeds: [0]}}
""")
    return p


@pytest.mark.sumo
def test_run_uses_sumo_for_a_sumo_scenario_and_names(tmp_path):
    cfg = ps.load_config(_yaml(tmp_path))
    result = ps.run(cfg, "road", "mpc", "none", seed=0, out=tmp_path / "o")
    assert result.plant_info["t0_sumo_s"] >= 0  # only the SUMO plant reports SUMO time
    # the folder perl-sumo run --out writes, under the same names
    args = ["run", str(cfg.path), "--scenario", "road", "--controller", "mpc", "--error", "none"]
    assert main([*args, "--out", str(tmp_path / "cli")]) == 0
    names = sorted(p.name for p in (tmp_path / "o").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "cli").iterdir())
    assert {"record.json", "steps.parquet", "fcd.xml", "tripinfo.xml"} <= set(names)
    record = json.loads((tmp_path / "o" / "record.json").read_text())
    cli = json.loads((tmp_path / "cli" / "record.json").read_text())
    assert record["run_id"] == cli["run_id"] and record["traffic"] == cli["traffic"]
    numbers = {k: v for k, v in record["metrics"].items() if "time" not in k}  # not wall times
    assert numbers == {k: v for k, v in cli["metrics"].items() if "time" not in k}
    # the record's metrics (the safety metrics among them) and corridor KPIs
    assert result.metrics == record["metrics"] and "min_ttc_s" in result.metrics
    assert result.traffic["all"]["vehicles"] == 5 == record["traffic"]["all"]["vehicles"]
    # one run's folder reads as a batch of one, and reports
    frame = ps.load_batch(tmp_path / "o")
    assert list(frame["controller"]) == ["mpc"] and frame["CAE_p"][0] == result.metrics["CAE_p"]
    assert main(["report", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "report" / "table1.csv").exists()
    flat = ps.run(cfg.scenario("road"), "mpc", cfg.error("none"), seed=0, plant="pointmass")
    assert flat.plant_info == {} and flat.error == "none"
    # a constant leader, no error: every follower keeps its 20 m from the start
    assert flat.steps["spacing_m"].dropna().sub(20.0).abs().max() < 1e-6


@pytest.mark.sumo
def test_run_in_sumo_without_out_leaves_no_folder_behind(tmp_path, monkeypatch):
    import tempfile

    cfg = ps.load_config(_yaml(tmp_path))
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    result = ps.run(cfg, "road", "mpc", "none", seed=0)  # SUMO's outputs to a temporary folder
    assert result.status == "ok" and result.plant_info["t0_sumo_s"] >= 0
    assert result.traffic["all"]["vehicles"] == 5  # the KPIs, from the removed tripinfo
    assert list(scratch.iterdir()) == []  # removed with SUMO's outputs once the run ended


def test_run_with_objects_and_bad_names(tmp_path):
    cfg = ps.load_config(_yaml(tmp_path))
    result = ps.run(cfg.scenario("flat"), "mpc+q", "affine", seed=1)
    assert result.controller == "mpc+q" and result.error == "affine" and result.seed == 1
    with pytest.raises(ps.ConfigError, match=r"unknown error 'afine'.*affine"):
        ps.run(cfg, "flat", "mpc", "afine")
    with pytest.raises(ps.ConfigError, match="sumo block"):
        ps.run(cfg, "flat", "mpc", "none", plant="sumo")


@pytest.mark.sumo
def test_load_batch_one_row_per_run(tmp_path):
    cfg = _yaml(tmp_path)
    out = tmp_path / "b"
    assert main(["batch", str(cfg), "--out", str(out)]) == 0
    frame = ps.load_batch(out)
    assert sorted(frame["controller"]) == ["mpc", "mpc+q"]
    assert set(frame["status"]) == {"ok"}
    for _, row in frame.iterrows():
        record = json.loads((Path(row["run_dir"]) / "record.json").read_text())
        assert row["CAE_p"] == record["metrics"]["CAE_p"]
        assert row["traffic:all:vehicles"] == 5 == record["traffic"]["all"]["vehicles"]


def test_load_batch_of_a_folder_without_runs_says_so(tmp_path):
    with pytest.raises(ps.ConfigError, match=r"missing: no saved runs \(no such folder\)"):
        ps.load_batch(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ps.ConfigError, match=r"empty: no saved runs \(expected"):
        ps.load_batch(tmp_path / "empty")


def test_run_on_the_point_mass_plant_writes_the_cli_folder(tmp_path):
    cfg = ps.load_config(_yaml(tmp_path))
    result = ps.run(cfg, "flat", "mpc+q", "affine", seed=1, out=tmp_path / "o")
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["record.json", "steps.parquet"]
    record = json.loads((tmp_path / "o" / "record.json").read_text())
    assert result.status == record["status"] == "ok" and result.traffic == {}
    assert result.metrics == record["metrics"]
    assert record["controller"] == "mpc+q" and record["seed"] == 1


def test_version_and_help():
    out = subprocess.run(
        [sys.executable, "-m", "perl_sumo.cli", "--version"], capture_output=True, text=True
    )
    assert out.stdout.strip() == f"perl-sumo {ps.__version__}"
    text = subprocess.run(
        [sys.executable, "-m", "perl_sumo.cli", "run", "--help"], capture_output=True, text=True
    ).stdout
    for word in ("sumo:<model>", "idm", "cacc", "quadratic", "affine", "default: mpc+q"):
        assert word in text


def test_paper_takes_the_config_positionally_and_by_the_old_option(tmp_path, capsys):
    bad = tmp_path / "missing.yaml"
    for args in (["paper", str(bad)], ["paper", "--config", str(bad)]):
        assert main([*args, "--out", str(tmp_path / "o")]) == 2  # both read the named file
        assert "missing.yaml" in capsys.readouterr().err
    assert main(["paper", str(bad), "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "once" in capsys.readouterr().err
