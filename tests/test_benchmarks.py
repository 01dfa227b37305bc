"""The benchmark script runs and reports every figure it promises (its timings are not tested)."""

import json
import subprocess
import sys
from pathlib import Path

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
    assert "MPC step" in proc.stdout and "wall/OSQP" in proc.stdout
    data = json.loads(out.read_text())
    assert {"machine", "date", "mpc"} <= set(data) and data["machine"]["cores"] >= 1
    rows = {r["variant"]: r for r in data["mpc"]}
    assert set(rows) == {"condensed", "sparse", "default"}
    for name in ("condensed", "sparse"):  # OSQP on every step, its own time beside the wall
        r = rows[name]
        assert r["osqp_share"] == 1.0 and r["formulation"] == name
        assert 0 < r["osqp_median_us"] <= r["osqp_wall_median_us"]
        assert r["wall_over_osqp"] >= 1.0 and r["iterations_median"] > 0
    assert rows["default"]["formulation"] == "condensed" and 0 <= rows["default"]["osqp_share"] <= 1
    assert all(r["steps"] == 140 and r["wall_p95_us"] >= r["wall_median_us"] for r in rows.values())
