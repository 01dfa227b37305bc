"""The worked study under examples/ runs end to end on a short duration."""

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.sumo
def test_corridor_study_runs_and_draws(tmp_path):
    out = tmp_path / "study"
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "corridor_study.py"), str(out), "8"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    records = [json.loads(p.read_text()) for p in out.glob("runs/*/record.json")]
    assert sorted(r["controller"] for r in records) == sorted(
        ["mpc+q", "mpc+q", "sumo:idm", "sumo:idm", "reference", "reference"]
    )
    for rec in records:  # 8 s of control at 0.1 s: 81 logged times per vehicle
        steps = pd.read_parquet(out / "runs" / rec["run_id"] / "steps.parquet")
        assert steps["time_s"].nunique() == 81
        assert rec["traffic"]["all"]["vehicles"] >= 5
    assert (out / "figures" / "speed_spacing.png").stat().st_size > 10_000
    for name in ("road_time_space.png", "errors.png"):  # the report's, ps.write_report
        assert (out / "report" / "figures" / f"corridor__affine__{name}").stat().st_size > 10_000
    assert (out / "report" / "traffic.csv").exists()
    source = (ROOT / "examples" / "corridor_study.py").read_text()
    imports = [ln for ln in source.splitlines() if ln.startswith(("import ", "from "))]
    assert not [ln for ln in imports if "perl_sumo." in ln]  # the public API only
    assert "total_time_loss_s" in done.stdout and "CAE_p" in done.stdout


def test_train_residual_trains_and_compares():
    pytest.importorskip("gymnasium")
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "train_residual.py"), "1", "3"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "trained on 450 environment steps" in done.stdout  # 3 episodes of 150 steps
    for name in ("mpc (M)", "mpc+q (M+Q)", "trained gain"):
        assert name in done.stdout
