"""`perl-sumo paper` end to end on one seed, and determinism of a run."""

import pandas as pd
import pytest

from perl_sumo import run
from perl_sumo.analysis.tables import ROWS
from perl_sumo.cli import main


def test_paper_one_seed_fills_every_cell(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), "--seeds", "0"]) == 0
    table = pd.read_csv(out / "table1.csv")
    tests = table.groupby(["scenario", "error"]).ngroups
    ctrls = table["controller"].nunique()
    assert tests == 4 and ctrls == 4
    assert len(table) == tests * ctrls * len(ROWS)
    assert table["mean"].notna().all()
    md = (out / "table1.md").read_text()
    assert "n/a" not in md and "nan" not in md.lower()
    assert "(475.5)" in md  # the paper's value beside ours
    for fig in ("fig4_time_space.png", "fig5_velocity_error.png"):
        assert (out / fig).stat().st_size > 10_000
    # every run in a batch's layout: runs/<run_id>/record.json and steps.parquet
    records = sorted((out / "runs").glob("*/record.json"))
    logs = sorted((out / "runs").glob("*/steps.parquet"))
    assert len(records) == len(logs) == 16
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 16 and (runs["status"] == "ok").all() and (runs["collisions"] == 0).all()
    step = pd.read_parquet(logs[0])
    for col in (
        "time_s",
        "vehicle",
        "p_ref_m",
        "v_ref_mps",
        "a_ref_mps2",
        "p_m",
        "v_mps",
        "a_mps2",
        "u_mpc_mps",
        "residual_mps",
        "u_cmd_mps",
        "u_applied_mps",
        "solver_status",
        "solve_time_s",
    ):
        assert col in step.columns
    assert len(step) == 151 * 5


def test_same_seed_same_numbers(cfg):
    s = cfg.scenario("paper-s2")
    a = run(s, "mpc+q", cfg.error("quadratic"), seed=3)
    b = run(s, "mpc+q", cfg.error("quadratic"), seed=3)
    c = run(s, "mpc+q", cfg.error("quadratic"), seed=4)
    cols = ["p_m", "v_mps", "u_cmd_mps"]
    pd.testing.assert_frame_equal(a.steps[cols], b.steps[cols])
    assert a.metrics["CAE_p"] == b.metrics["CAE_p"] != c.metrics["CAE_p"]


def test_controllers_meet_the_same_noise(cfg):
    s = cfg.scenario("paper-s1")
    m = run(s, "mpc", cfg.error("affine"), seed=1).steps
    o = run(s, "mpc+oracle", cfg.error("affine"), seed=1).steps
    noise_m = m["u_applied_mps"] - (0.1 + 1.1 * m["u_cmd_mps"])
    noise_o = o["u_applied_mps"] - (0.1 + 1.1 * o["u_cmd_mps"])
    pd.testing.assert_series_equal(noise_m, noise_o, atol=1e-9)
    assert noise_m.std() == pytest.approx(0.3, rel=0.15)


@pytest.mark.sumo
def test_paper_on_the_sumo_straight_road_matches_the_point_mass_plant(tmp_path):
    for plant in ("pointmass", "sumo"):
        assert (
            main(["paper", "--out", str(tmp_path / plant), "--seeds", "0", "--plant", plant]) == 0
        )
    a = pd.read_csv(tmp_path / "pointmass" / "table1.csv")
    b = pd.read_csv(tmp_path / "sumo" / "table1.csv")
    assert len(a) == len(b) == 128
    rows = ~a["row"].str.startswith("Gap")
    # The plants agree to ~1e-10 m per step; the MPC (tolerance 1e-6) amplifies that a little.
    pd.testing.assert_series_equal(a["mean"][rows], b["mean"][rows], rtol=1e-6)
    fcd = sorted((tmp_path / "sumo" / "runs").glob("*/fcd.xml"))
    assert len(fcd) == 16 and all(f.stat().st_size > 1000 for f in fcd)


def test_report_reads_a_paper_folder(tmp_path):
    """``perl-sumo report`` works on ``paper``'s output: its runs are laid out as a batch's."""
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), "--seeds", "0"]) == 0
    assert main(["report", str(out)]) == 0
    ours = pd.read_csv(out / "table1.csv")
    report = pd.read_csv(out / "report" / "table1.csv")
    assert (report["reference"] == "mpc+q").all()
    key = ["scenario", "error", "controller", "row"]
    both = ours.merge(report, on=key, suffixes=("", "_report"))
    assert len(both) == len(ours) == 128
    pd.testing.assert_series_equal(both["mean"], both["mean_report"], check_names=False)
