"""Common random numbers and KPIs that see the platoon, on the shipped corridor.

One batch: the corridor with a free leader and with a leader that crawls at 5 m/s, each under
the MPC and SUMO's IDM (which draws no random number where SUMO's Krauss draws one every step),
and the no-platoon reference run of each, seed 0, every vehicle in the FCD output.
"""

import json
from pathlib import Path

import pytest
import sumolib

from perl_sumo.cli import main

pytestmark = [pytest.mark.sumo, pytest.mark.slow]

CORRIDOR = Path(__file__).resolve().parents[1] / "sumo_scenarios" / "corridor" / "corridor.sumocfg"
AHEAD_M = 500.0


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    folder = tmp_path_factory.mktemp("crn")
    sumo = (
        f"{{sumocfg: {CORRIDOR}, depart_s: 60.0, fcd: all, kpi_sections: [main_1],"
        " kpi_window_s: 40.0}"
    )
    cfg = folder / "crn.yaml"
    cfg.write_text(f"""scenarios:
  free:
    duration_s: 40.0
    leader: {{profile: sumo, speed_mps: 33.33}}
    sumo: {sumo}
  crawl:
    duration_s: 40.0
    leader: {{profile: constant, speed_mps: 5.0}}
    sumo: {sumo}
experiments:
  crn:
    scenarios: [free, crawl]
    controllers: [mpc, sumo:idm]
    errors: [none]
    seeds: [0]
    reference_run: true
""")
    out = folder / "out"
    assert main(["batch", str(cfg), "--out", str(out)]) == 0
    runs = {}
    for path in out.glob("runs/*/record.json"):
        rec = json.loads(path.read_text())
        assert rec["status"] == "ok", rec["status"]
        runs[(rec["scenario"], rec["controller"])] = (path.parent, rec)
    return runs


def _fcd(path):
    """{vehicle: {time: (x, y, speed)}} of an FCD file."""
    out: dict[str, dict[float, tuple[float, float, float]]] = {}
    fields = ["id", "x", "y", "speed"]
    for ts, v in sumolib.xml.parse_fast_nested(str(path), "timestep", ["time"], "vehicle", fields):
        out.setdefault(v.id, {})[float(ts.time)] = (float(v.x), float(v.y), float(v.speed))
    return out


@pytest.mark.parametrize("controller", ["mpc", "sumo:idm"])
def test_vehicles_far_ahead_drive_as_in_the_reference(batch, controller):
    ref_dir, ref = batch[("free", "reference")]
    run_dir, run = batch[("free", controller)]
    t0 = run["placement"]["t0_sumo_s"]
    assert ref["placement"]["t0_sumo_s"] == t0  # the same start, the same warm-up
    a, b = _fcd(ref_dir / "fcd.xml"), _fcd(run_dir / "fcd.xml")
    leader_x = a["leader"][t0][0]
    ahead = [vid for vid, track in a.items() if t0 in track and track[t0][0] - leader_x > AHEAD_M]
    assert len(ahead) > 40
    for vid in ahead:  # every position and speed of every step, to SUMO's printed digits
        assert b[vid] == a[vid], vid


def test_the_window_kpis_see_a_crawling_platoon(batch):
    free = batch[("free", "mpc")][1]["traffic"]
    crawl = batch[("crawl", "mpc")][1]["traffic"]
    # the window's: five vehicles at 5 m/s for 40 s instead of ~33 m/s (desired 33.3 m/s for
    # the leader, 40 m/s for the followers: speedFactor 1.2) lose about 34 + 4 x 35 = 174 s
    # instead of about 30 s themselves (measured: +154 s in all, 2026-12-25)
    assert crawl["window"]["time_loss_s"] - free["window"]["time_loss_s"] > 100.0
    assert crawl["window"]["mean_speed_mps"] < free["window"]["mean_speed_mps"] - 1.0
    assert free["platoon_in_window"] == 5 and "warnings" not in free
