"""perl-sumo report: re-reads a batch's saved runs (never simulates); writes tables, figures."""

import json
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import perl_sumo
from perl_sumo import io
from perl_sumo.analysis.report import report_main, write_report
from perl_sumo.analysis.tables import ROWS
from perl_sumo.errors import ConfigError
from perl_sumo.experiments import paper
from perl_sumo.experiments.runner import run

REPORT_FILES = (
    "summary.csv",
    "summary.md",
    "table1.md",
    "table1.csv",
    "controllers.md",
    "controllers.csv",
)
FIGURES = (
    "paper-s1__affine__time_space.png",
    "paper-s1__affine__errors.png",
    "paper-s1__affine__string_stability.png",
)


def write_run(batch: Path, run_id: str, steps: pd.DataFrame | None, **record) -> dict:
    record = {
        "run_id": run_id,
        "experiment": "test",
        "scenario": "paper-s1",
        "error": "affine",
        "params": {},
        "message": "",
        "versions": {"perl_sumo": perl_sumo.__version__},
        "wall_time_s": 0.5,
        "metrics": {},
        **record,
    }
    run_dir = batch / "runs" / run_id
    if steps is not None:
        io.atomic_write(run_dir / "steps.parquet", lambda tmp: steps.to_parquet(tmp, index=False))
    io.write_text(run_dir / "record.json", json.dumps(record, indent=1))
    return record


@pytest.fixture(scope="module")
def batch(cfg, tmp_path_factory):
    """paper-s1 x {mpc, mpc+q} x affine x seeds {0, 1}, plus a failed run with no step log."""
    root = tmp_path_factory.mktemp("batch")
    scenario, error = cfg.scenario("paper-s1"), cfg.error("affine")
    records = {}
    for ctrl in ("mpc", "mpc+q"):
        for seed in (0, 1):
            t0 = time.perf_counter()
            result = run(scenario, ctrl, error, seed, "affine")
            run_id = f"{ctrl.replace('+', '-')}-s{seed}"
            records[run_id] = write_run(
                root,
                run_id,
                result.steps,
                controller=ctrl,
                seed=seed,
                status=result.status,
                metrics=result.metrics,
                wall_time_s=time.perf_counter() - t0,
            )
    records["broken"] = write_run(
        root,
        "broken",
        None,
        controller="mpc+nn",
        seed=0,
        status="failed: learner diverged | at step 3",
        message="Traceback (most recent call last): ...",
    )
    written = write_report(root)
    return root, records, written


def copy_batch(src: Path, dst: Path) -> Path:
    shutil.copytree(src / "runs", dst / "runs")
    return dst


def edit_record(batch: Path, run_dir: str, **changes) -> None:
    path = batch / "runs" / run_dir / "record.json"
    record = json.loads(path.read_text())
    record.update(changes)
    path.write_text(json.dumps(record))


def test_writes_every_file(batch):
    root, _, written = batch
    out = root / "report"
    expected = {out / f for f in REPORT_FILES} | {out / "figures" / f for f in FIGURES}
    assert set(written) == expected
    assert all(p.stat().st_size > 0 for p in expected)
    assert not list(out.rglob(".*"))  # no temporary file left behind


def test_summary_has_one_row_per_run_with_the_records_metrics(batch):
    root, records, _ = batch
    summary = pd.read_csv(root / "report" / "summary.csv", keep_default_na=False, na_values=[""])
    assert sorted(summary["run_id"]) == sorted(records)
    rows = summary.set_index("run_id")
    for run_id, record in records.items():
        row = rows.loc[run_id]
        assert (row["controller"], row["seed"], row["status"]) == (
            record["controller"],
            record["seed"],
            record["status"],
        )
        for key, value in record["metrics"].items():
            assert row[key] == pytest.approx(value, rel=1e-9), (run_id, key)
        if record["status"] == "ok":  # the metrics beyond the record's, from the step log
            assert row["collisions_log"] == 0 and row["min_ttc_s"] > 0
    # sorted by test, controller (paper order), seed
    assert list(summary["controller"]) == ["mpc", "mpc", "mpc+nn", "mpc+q", "mpc+q"]
    md = (root / "report" / "summary.md").read_text()
    assert md.count("\n| ") == len(records) + 1  # header + one line per run


def test_failed_run_is_reported_without_breaking_the_report(batch):
    root, _, _ = batch
    summary = pd.read_csv(root / "report" / "summary.csv").set_index("run_id")
    broken = summary.loc["broken"]
    assert broken["status"] == "failed: learner diverged | at step 3"
    assert broken["step_log"] == "missing" and np.isnan(broken["CAE_p"])
    table1 = (root / "report" / "table1.md").read_text()
    assert "- broken (paper-s1 / affine, mpc+nn, seed 0): failed: learner diverged \\| at" in table1
    assert "M+N" not in table1.split("Runs left out")[0]  # no column for a controller never ok
    controllers = pd.read_csv(root / "report" / "controllers.csv").set_index("controller")
    assert controllers.loc["mpc+nn", ["runs", "ok", "failed"]].tolist() == [1, 0, 1]
    assert controllers.loc["mpc", ["runs", "ok", "collisions_log"]].tolist() == [2, 2, 0]


def test_a_run_folder_whose_record_is_lost_is_named_not_dropped(batch, tmp_path):
    root, records, _ = batch
    copy = copy_batch(root, tmp_path / "lost")
    (copy / "runs" / "mpc-s1" / "record.json").unlink()
    write_report(copy, figures=False)
    md = (copy / "report" / "summary.md").read_text()
    assert "- mpc-s1: record.json skipped (missing)" in md.split("Skipped (no readable record):")[1]
    assert len(pd.read_csv(copy / "report" / "summary.csv")) == len(records) - 1


def test_second_report_regenerates_the_same_summary(batch, tmp_path):
    root, _, _ = batch
    first = {f: (root / "report" / f).read_bytes() for f in REPORT_FILES}
    write_report(root, figures=False)
    assert {f: (root / "report" / f).read_bytes() for f in REPORT_FILES} == first
    # and from a copy of the saved runs alone (nothing but runs/ is read)
    copy = copy_batch(root, tmp_path / root.name)  # same name: the titles name the directory
    write_report(copy, figures=False)
    assert {f: (copy / "report" / f).read_bytes() for f in REPORT_FILES} == first


def test_table1_statistics_by_hand():
    # Two seeds of M and M+Q on one test; CAE_p 400, 600 (M) and 100, 60 (M+Q).
    rows = [
        dict(
            scenario="s",
            error="e",
            controller=c,
            seed=k,
            status="ok",
            CAE_p=p,
            CAE_v=1.0,
            MAE_p=1.0,
            MAE_v=1.0,
        )
        for c, k, p in (
            ("mpc", 0, 400.0),
            ("mpc", 1, 600.0),
            ("mpc+q", 0, 100.0),
            ("mpc+q", 1, 60.0),
        )
    ]
    t = paper.table1(pd.DataFrame(rows)).set_index(["controller", "row"])
    assert t.loc[("mpc", "CAE_p"), "mean"] == pytest.approx(500.0)
    assert t.loc[("mpc", "CAE_p"), "std"] == pytest.approx(141.421356, rel=1e-6)  # sample std
    # Gap per seed: (400-100)/400 = 75 %, (600-60)/600 = 90 % -> mean 82.5, std 10.6066
    assert t.loc[("mpc", "GapCAE_p"), "mean"] == pytest.approx(82.5)
    assert t.loc[("mpc", "GapCAE_p"), "std"] == pytest.approx(10.6066017, rel=1e-6)
    assert t.loc[("mpc+q", "GapCAE_p"), "mean"] == 0.0
    assert np.isnan(t.loc[("mpc", "CAE_p"), "paper"])  # the paper has no test "s"


def test_table1_layout_of_the_report(batch):
    root, _, _ = batch
    ours = pd.read_csv(root / "report" / "table1.csv")
    assert len(ours) == 16 and (ours["reference"] == "mpc+q").all()
    md = (root / "report" / "table1.md").read_text()
    for row in ROWS:
        assert f"| {row} |" in md
    assert "paper-s1 / affine: M |" in md and "paper-s1 / affine: M+Q |" in md


def test_gap_falls_back_to_the_first_controller(batch, tmp_path):
    root, records, _ = batch
    copy = copy_batch(root, tmp_path / "nomq")
    for seed in (0, 1):  # mpc+q's runs now play a SUMO baseline: no M+Q in the matrix
        edit_record(copy, f"mpc-q-s{seed}", controller="sumo:idm")
    write_report(copy, figures=False)
    table = pd.read_csv(copy / "report" / "table1.csv")
    assert (table["reference"] == "mpc").all()
    row = table[(table["controller"] == "sumo:idm") & (table["row"] == "GapCAE_p")].iloc[0]
    cae = {k: records[k]["metrics"]["CAE_p"] for k in ("mpc-q-s0", "mpc-q-s1", "mpc-s0", "mpc-s1")}
    # Gap = (E - E_ref) / E x 100 per seed, the reference now M: then the mean over seeds
    expected = (
        (cae["mpc-q-s0"] - cae["mpc-s0"]) / cae["mpc-q-s0"]
        + (cae["mpc-q-s1"] - cae["mpc-s1"]) / cae["mpc-q-s1"]
    ) * 50
    assert row["mean"] == pytest.approx(expected)
    assert "paper-s1 / affine: sumo:idm" in (copy / "report" / "table1.md").read_text()


def test_swept_parameters_label_the_tests(batch, tmp_path):
    root, _, _ = batch
    copy = copy_batch(root, tmp_path / "sweep")
    for seed in (0, 1):
        edit_record(copy, f"mpc-s{seed}", params={"mpc": {"horizon": 10}, "plant": "pm"})
        edit_record(copy, f"mpc-q-s{seed}", params={"mpc": {"horizon": 20}, "plant": "pm"})
        shutil.copytree(copy / "runs" / f"mpc-s{seed}", copy / "runs" / f"mpc-h20-s{seed}")
        edit_record(
            copy,
            f"mpc-h20-s{seed}",
            run_id=f"mpc-h20-s{seed}",
            params={"mpc": {"horizon": 20}, "plant": "pm"},
        )
    written = write_report(copy)
    summary = pd.read_csv(copy / "report" / "summary.csv", keep_default_na=False)
    labels = dict(zip(summary["run_id"], summary["params"], strict=True))
    assert labels["mpc-s0"] == "mpc.horizon=10" and labels["mpc-h20-s1"] == "mpc.horizon=20"
    # the swept key labels every run that has it (M+Q joins M's horizon-20 test); "plant" is
    # the same everywhere and labels nothing
    assert labels["mpc-q-s0"] == "mpc.horizon=20"
    md = (copy / "report" / "table1.md").read_text()
    assert "paper-s1 / affine [mpc.horizon=10]: M |" in md
    assert "paper-s1 / affine [mpc.horizon=20]: M | paper-s1 / affine [mpc.horizon=20]: M+Q |" in md
    table = pd.read_csv(copy / "report" / "table1.csv", keep_default_na=False)
    refs = table.groupby("params")["reference"].unique().to_dict()
    assert {k: list(v) for k, v in refs.items()} == {
        "mpc.horizon=10": ["mpc"],
        "mpc.horizon=20": ["mpc+q"],
    }
    names = {p.name for p in written if p.suffix == ".png"}
    assert "paper-s1__affine__mpc.horizon=20__string_stability.png" in names


def test_unreadable_step_log_does_not_stop_the_report(batch, tmp_path):
    root, records, _ = batch
    copy = copy_batch(root, tmp_path / "damaged")
    (copy / "runs" / "mpc-s1" / "steps.parquet").write_bytes(b"not parquet")
    write_report(copy, figures=False)
    row = pd.read_csv(copy / "report" / "summary.csv").set_index("run_id").loc["mpc-s1"]
    assert row["step_log"].startswith("unreadable:")
    assert row["CAE_p"] == pytest.approx(records["mpc-s1"]["metrics"]["CAE_p"])  # the record's
    assert np.isnan(row["min_ttc_s"])


def test_report_main(batch, tmp_path, capsys):
    root, _, _ = batch
    with pytest.raises(ConfigError, match="no saved runs"):
        report_main(tmp_path)
    with pytest.raises(ConfigError, match="no saved runs"):
        report_main(tmp_path / "missing")
    copy = copy_batch(root, tmp_path / "main")
    assert report_main(str(copy)) == 0
    assert "3 figures" in capsys.readouterr().out


def test_metrics_recomputed_from_a_hand_made_step_log(tmp_path):
    # Leader and one follower, t = 0, 0.5, 1.0 s; vehicle length 5 m.
    #   leader   p 0, 5, 10       v 10, 10, 10
    #   follower p -20, -14, -11  v 12, 8, 10  a 1, -2, 0   p_ref -20, -15, -10
    # spacing s = 20, 19, 21 -> min spacing 19 m
    # time gap (s - 5) / v = 15/12, 14/8, 16/10 -> 1.25 s
    # TTC only while closing (v1 - v0 > 0): t = 0, gap 15 m / 2 m/s -> 7.5 s
    # control effort (1^2 + 2^2) x 0.5 s = 2.5 (t_K starts no step)
    # jerk (-2 - 1) / 0.5 = -6, (0 + 2) / 0.5 = 4 -> RMS sqrt(26)
    t = np.repeat([0.0, 0.5, 1.0], 2)
    steps = pd.DataFrame(
        {
            "time_s": t,
            "vehicle": [0, 1] * 3,
            "p_m": [0, -20, 5, -14, 10, -11],
            "p_ref_m": [0, -20, 5, -15, 10, -10],
            "v_mps": [10, 12, 10, 8, 10, 10],
            "v_ref_mps": [10.0] * 6,
            "a_mps2": [0, 1, 0, -2, 0, 0],
            "spacing_m": [np.nan, 20, np.nan, 19, np.nan, 21],
            "solver_status": ["solved"] * 4 + [""] * 2,
            "solve_time_s": [0.01, 0.01, 0.03, 0.03, np.nan, np.nan],
        }
    ).astype({"p_m": float, "p_ref_m": float, "v_mps": float, "a_mps2": float})
    write_run(tmp_path, "hand", steps, controller="mpc", seed=0, status="ok", metrics={})
    write_report(tmp_path, figures=False)
    row = pd.read_csv(tmp_path / "report" / "summary.csv").iloc[0]
    assert row["min_spacing_m"] == 19.0
    assert row["min_time_gap_s"] == pytest.approx(1.25)
    assert row["min_ttc_s"] == pytest.approx(7.5)
    assert row["control_effort_m2ps3"] == pytest.approx(2.5)
    assert row["rms_jerk_mps3"] == pytest.approx(np.sqrt(26.0))
    assert row["collisions_log"] == 0 and row["solver_failures"] == 0
    assert row["solve_time_median_s"] == pytest.approx(0.02)


def _traffic_record(controller, seed, travel_s, co2_g, throughput, status="ok"):
    return {
        "run_id": f"s__affine__{controller.replace(':', '-')}__seed{seed}",
        "experiment": "e",
        "scenario": "s",
        "controller": controller,
        "error": "none" if controller == "reference" else "affine",
        "seed": seed,
        "plant": "sumo",
        "params": {},
        "status": status,
        "message": "",
        "metrics": {},
        "traffic": {
            "all": {
                "mean_travel_time_s": travel_s,
                "mean_time_loss_s": travel_s - 100.0,
                "total_time_loss_s": 10 * (travel_s - 100.0),
                "throughput_veh_per_h": throughput,
                "co2_g": co2_g,
            }
        },
    }


TRAFFIC_RECORDS = [
    _traffic_record("reference", 0, 120.0, 1000.0, 1800.0),
    _traffic_record("reference", 1, 130.0, 1100.0, 1700.0),
    _traffic_record("mpc+q", 0, 118.0, 950.0, 1810.0),
    _traffic_record("mpc+q", 1, 124.0, 1045.0, 1730.0),
    _traffic_record("sumo:idm", 0, 125.0, 1010.0, 1800.0),
    _traffic_record("sumo:idm", 1, 999.0, 9999.0, 0.0, status="collision"),  # not counted
]


def test_reference_differences_by_hand():
    from perl_sumo.analysis.traffic import reference_differences

    table = reference_differences(TRAFFIC_RECORDS).set_index(["controller", "kpi"])
    q_travel = table.loc[("mpc+q", "mean_travel_time_s")]
    # seed 0: 118 - 120 = -2; seed 1: 124 - 130 = -6 -> mean -4, std sqrt(8) (ddof 1)
    assert q_travel["seeds"] == 2
    assert q_travel["mean_difference"] == pytest.approx(-4.0)
    assert q_travel["std_difference"] == pytest.approx(np.sqrt(8.0))
    # relative: -2/120 and -6/130 -> mean of -1.6667 % and -4.6154 %
    assert q_travel["mean_relative_pct"] == pytest.approx((-200 / 120 - 600 / 130) / 2)
    q_co2 = table.loc[("mpc+q", "co2_g")]
    assert q_co2["mean_difference"] == pytest.approx((-50.0 - 55.0) / 2)
    q_flow = table.loc[("mpc+q", "throughput_veh_per_h")]
    assert q_flow["mean_difference"] == pytest.approx((10.0 + 30.0) / 2)
    idm = table.loc[("sumo:idm", "mean_time_loss_s")]  # only its ok seed 0: 25 - 20
    assert idm["seeds"] == 1 and idm["mean_difference"] == pytest.approx(5.0)
    assert np.isnan(idm["std_difference"])
    assert "reference" not in table.index.get_level_values("controller")


def test_report_writes_the_traffic_comparison(tmp_path):
    for rec in TRAFFIC_RECORDS:
        folder = tmp_path / "runs" / rec["run_id"]
        folder.mkdir(parents=True)
        (folder / "record.json").write_text(json.dumps(rec))
    write_report(tmp_path, figures=False)
    text = (tmp_path / "report" / "traffic.md").read_text()
    assert "| mpc+q | mean_travel_time_s | 2 | -4 ± 2.828 |" in text
    frame = pd.read_csv(tmp_path / "report" / "traffic.csv")
    assert set(frame["controller"]) == {"mpc+q", "sumo:idm"}
    # SUMO runs: the corridor tables too, paired over the seeds where every controller ran
    # ok (IDM collided in seed 1): M+Q's travel time 118 - 120 s in seed 0 alone
    corridor = (tmp_path / "report" / "corridor.md").read_text()
    row = next(line for line in corridor.splitlines() if line.startswith("| affine | M+Q |"))
    assert row.startswith("| affine | M+Q | 2 / 0 / 0 | 0 | 0 |") and "| -2.0 (1)† |" in row
