"""The benchmark script runs and reports every figure it promises (its timings are not tested)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_benchmark_script_writes_the_mpc_table_as_json(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "run.py"),
            "--quick",
            "--sections",
            "mpc",
            "--sizes",
            "4",
            "--horizons",
            "5",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "MPC step" in proc.stdout and "wall/solver" in proc.stdout
    assert "load average" in proc.stdout
    data = json.loads(out.read_text())
    assert {"machine", "date", "mpc"} <= set(data) and data["machine"]["cores"] >= 1
    rows = {r["variant"]: r for r in data["mpc"]}
    assert set(rows) == {"condensed", "sparse", "daqp", "default"}
    assert {"load_avg"} <= set(data) and len(data["load_avg"]) == 2
    for name in ("condensed", "sparse", "daqp"):  # the solver on every step, its own time too
        r = rows[name]
        assert r["osqp_share"] == 1.0 and r["formulation"] == (
            name if name != "daqp" else "condensed"
        )
        assert 0 < r["osqp_median_us"] <= r["osqp_wall_median_us"]
        assert r["wall_over_osqp"] >= 1.0 and r["iterations_median"] > 0
    assert rows["default"]["formulation"] == "condensed" and 0 <= rows["default"]["osqp_share"] <= 1
    for r in rows.values():
        assert r["steps"] == 140
        assert r["wall_median_us"] <= r["wall_p95_us"] <= r["wall_p99_us"] <= r["wall_max_us"]


def test_recorded_qps_are_solved_alike_by_every_solver(cfg):
    # paper-s2 at N = 5: the MPC's recorded QPs, each solver's first move against Clarabel's.
    import dataclasses

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import qp as qp_bench

    base = cfg.scenario("paper-s2")
    s = dataclasses.replace(base, mpc=dataclasses.replace(base.mpc, horizon=5))
    make, recs = qp_bench.record(cfg, s, "mpc", "affine", 0)
    assert len(recs) == s.steps and recs[0].q.shape == (4 * 5,)
    case = qp_bench.Case("s2", make, [recs])
    rows = {r["solver"]: r for r in qp_bench.solve_case(case, 10, print)}
    assert set(rows) == {"mpc", "mpc-loop", "osqp", "daqp", "daqp-qp", "piqp", "slsqp"}
    exact = ("mpc", "mpc-loop", "daqp", "daqp-qp")
    for name, r in rows.items():
        assert r["failed"] == 0 and r["median_us"] <= r["p95_us"] <= r["p99_us"] <= r["max_us"]
        # exact active-set answers to 1e-8; OSQP, PIQP and SLSQP to their tolerances
        assert r["agree_max"] < (1e-8 if name in exact else 1e-4), name
        assert r["median_over_daqp"] > 0 and r["p99_over_daqp"] > 0
        assert r["median_over_daqp_qp"] > 0 and r["p99_over_daqp_qp"] > 0
    assert rows["slsqp"]["steps"] == 10 and rows["daqp"]["steps"] == s.steps
    assert rows["daqp-qp"]["steps"] == s.steps
    assert rows["mpc"]["replay_differs"] == 0  # the replay takes the recorded path


def test_recording_the_qps_of_a_sumo_run(cfg):
    # the SUMO path of the QP benchmark: one recorded QP per control step of paper-s2 in SUMO
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import qp as qp_bench

    s = cfg.scenario("paper-s2")
    make, recs = qp_bench.record_sumo(cfg, ROOT, s, "mpc", "affine", 0)
    assert len(recs) == s.steps and recs[0].q.shape == (4 * s.mpc.horizon,)
    times, _, differs = qp_bench.replay(qp_bench.Case("s2", make, [recs]))
    assert differs == 0 and len(times) == s.steps  # replayed, the MPC takes the recorded path


def test_realtime_section_reports_each_case_quiet_and_loaded(cfg):
    # short runs: the section's rows, the load it makes, and a case that is mostly soft
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import realtime

    rows = realtime.realtime_section(cfg, ROOT, burners=1, seeds=[0], duration_s=5.0)
    assert [(r["scenario"], r["burners"]) for r in rows] == [
        (name, load)
        for load in (0, 1)
        for name in ("corridor", "corridor-infeasible", "corridor-infeasible-most")
    ]
    for r in rows:
        assert r["status"] == "ok" and r["steps"] == 50
        assert r["realtime_factor"] > 0 and r["worst_step_ms"] > 0 and r["cpu_per_wall"] > 0
    most = [r for r in rows if r["scenario"] == "corridor-infeasible-most"]
    assert all(r["soft_share"] > 0.5 for r in most)  # the hard QP infeasible on most steps


def test_benchmark_step_section_reports_the_per_step_work_outside_the_mpc(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "run.py"),
            *("--sections", "step", "--repeat", "1", "--json", str(out)),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Per-step work outside the MPC" in proc.stdout and "residual mean" in proc.stdout
    rows = {r["controller"]: r for r in json.loads(out.read_text())["step"]}
    assert set(rows) == {"mpc", "mpc+q", "mpc+nn"}
    for r in rows.values():
        assert r["I"] == 4 and r["steps"] == 3 * 140  # three seeds at least, 10 warm-up steps out
        for name in ("overhead", "controller", "residual", "reference", "actuation", "other"):
            assert 0 < r[f"{name}_median_us"] <= r[f"{name}_p99_us"]
        assert r["controller_median_us"] < r["overhead_median_us"]
    # the MLP's refits every 20 steps: its mean per step is far above its median
    assert rows["mpc+nn"]["residual_mean_us"] > 3 * rows["mpc+nn"]["residual_median_us"]


def test_benchmark_env_section_reports_the_environments_cost_per_step(tmp_path):
    pytest.importorskip("gymnasium")
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "run.py"),
            *("--sections", "env", "--repeat", "1", "--json", str(out)),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Gymnasium environment's step" in proc.stdout
    (row,) = json.loads(out.read_text())["env"]
    assert row["I"] == 4 and row["plant"] == "pointmass"
    assert row["steps"] == 3 * 140  # three seeds at least, 10 warm-up steps out of 150
    for stat in ("median", "mean"):
        assert 0 < row[f"loop_{stat}_us"] and 0 < row[f"env_{stat}_us"]
        assert row[f"overhead_{stat}_us"] == row[f"env_{stat}_us"] - row[f"loop_{stat}_us"]


@pytest.mark.slow
def test_the_cav_scale_benchmark_reports_its_sweep_and_target(tmp_path):
    # corridor share 1.0 for 10 s after the CAVs depart: every step in one row of the sweep
    out = tmp_path / "cav.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "cav_scale.py"),
            "--shares",
            "1.0",
            "--duration",
            "10",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "share 1:" in proc.stdout and "least squares" in proc.stdout
    assert "load average" in proc.stdout
    data = json.loads(out.read_text())
    (row,) = data["rows"]
    assert row["steps"] == 700 and row["cav_collisions"] == 0  # (60 s + 10 s at 0.1 s)
    assert row["max_platoons"] >= 5 and row["sumo_mean_ms"] > 0 and row["sumo_cpu_mean_ms"] > 0
    sweep = data["sweep"]
    assert sum(r["steps"] for r in sweep) == 700
    assert [r["platoons"] for r in sweep] == sorted({r["platoons"] for r in sweep})
    assert sweep[-1]["platoons"] == row["max_platoons"]
    for r in sweep:
        assert 0 < r["control_mean_ms"] and r["ratio_mean"] > 0 and r["over_fit"] > 0
    assert data["target"]["cavs_at_least"] == 100 and "met" not in data["target"]  # (< 100)
    assert "no step with >= 100 CAVs" in proc.stdout
