"""A run whose leader arrives at the end of its route ends there normally (issue 19, item 6):
status ``ok`` (exit 0), the end time in the record; a follower that leaves still aborts."""

import json
from pathlib import Path

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import pandas as pd
import pytest

from perl_sumo.cli import main

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"  # one 3000 m lane


def run_road(tmp_path: Path, duration_s: float, sumo: str) -> int:
    """``perl-sumo run`` of a leader at 20 m/s on the straight road (``sumo``: the sumo
    block's other keys) into ``tmp_path / "o"``; its exit code."""
    yaml = tmp_path / "s.yaml"
    yaml.write_text(f"""scenarios:
  road:
    duration_s: {duration_s}
    leader: {{profile: constant, speed_mps: 20.0}}
    sumo: {{sumocfg: {STRAIGHT}, {sumo}}}
""")
    args = ["run", str(yaml), "--scenario", "road", "--controller", "mpc", "--error", "none"]
    return main([*args, "--out", str(tmp_path / "o")])


def test_the_leader_arriving_at_its_routes_end_ends_the_run_ok(tmp_path, capsys):
    # the leader's front at 2905 m at 20 m/s: at 2999 m at t = 4.7 s, past 3000 m (arrived,
    # gone) at t = 4.8 s; the run of 20 s ends with the state at 4.7 s
    assert run_road(tmp_path, 20.0, "depart_pos_m: 2905.0") == 0  # main: aborted, exit 1
    assert "arrived at the end of its route" in capsys.readouterr().out
    record = json.loads((tmp_path / "o" / "record.json").read_text())
    assert record["status"] == "ok"
    assert record["message"] == "the leader 'leader' arrived at the end of its route at t=4.80 s"
    assert record["simulated_s"] == pytest.approx(4.7)
    placement = record["placement"]
    assert placement["end_sumo_s"] == pytest.approx(placement["t0_sumo_s"] + 4.7)
    steps = pd.read_parquet(tmp_path / "o" / "steps.parquet")
    lead = steps[steps["vehicle"] == 0]
    assert lead["time_s"].max() == pytest.approx(4.7)
    assert lead["road_pos_m"].iloc[-1] == pytest.approx(2905.0 + 20.0 * 4.7, abs=1e-6)


def test_a_run_to_its_duration_records_its_end_time(tmp_path):
    assert run_road(tmp_path, 3.0, "depart_s: 2.0") == 0
    record = json.loads((tmp_path / "o" / "record.json").read_text())
    assert record["status"] == "ok" and record["message"] == ""
    placement = record["placement"]
    assert placement["t0_sumo_s"] == pytest.approx(2.0)
    assert placement["end_sumo_s"] == pytest.approx(5.0)
