"""The step log against SUMO's own FCD output: the same speeds at the same SUMO time, and the
log's acceleration (the model's a_k, applied over the coming step, eq. 1) is the acceleration
SUMO writes one step later (SUMO's is over the step that has just ended)."""

import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pytest

from perl_sumo.cli import main

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"
FCD_DECIMALS_TOL = 0.005 + 1e-9
"""SUMO writes speeds and accelerations with two decimals (its default precision)."""


def _fcd(path: Path) -> pd.DataFrame:
    rows = []
    for step in ET.parse(path).getroot():
        t = round(float(step.get("time")), 6)
        for veh in step:
            rows.append((t, veh.get("id"), float(veh.get("speed")), float(veh.get("acceleration"))))
    return pd.DataFrame(rows, columns=["t", "vehicle_id", "speed", "acceleration"])


@pytest.mark.sumo
def test_log_acceleration_is_sumos_one_step_later(tmp_path):
    cfg = tmp_path / "s.yaml"
    cfg.write_text(f"""scenarios:
  road:
    duration_s: 6.0
    leader: {{profile: constant, speed_mps: 15.0}}
    sumo: {{sumocfg: {STRAIGHT}}}
""")
    out = tmp_path / "o"
    argv = ["run", str(cfg), "--scenario", "road", "--controller", "mpc", "--error", "affine"]
    assert main([*argv, "--out", str(out)]) == 0
    steps = pd.read_parquet(out / "steps.parquet")
    steps = steps[steps["vehicle"] >= 1].assign(t=steps["sumo_time_s"].round(6))
    fcd = _fcd(out / "fcd.xml")
    same = steps.merge(fcd, on=["t", "vehicle_id"])
    assert len(same) == len(steps)  # every logged state has SUMO's record at its SUMO time
    assert (same["v_mps"] - same["speed"]).abs().max() <= FCD_DECIMALS_TOL
    assert (same["a_mps2"] - same["acceleration"]).abs().max() > 1.0  # not at the same time
    later = steps.merge(fcd.assign(t=(fcd["t"] - 0.1).round(6)), on=["t", "vehicle_id"])
    assert len(later) == len(steps) - steps["vehicle"].nunique()  # the last time has no next
    assert (later["a_mps2"] - later["acceleration"]).abs().max() <= FCD_DECIMALS_TOL
