"""SUMO-native outputs: the step log joins SUMO's FCD by (time, id); FCD of the platoon only."""

import dataclasses
from pathlib import Path

import pandas as pd
import pytest
import sumolib

from perl_sumo.experiments.runner import run
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.schema import ERROR_PRESETS
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.plant import SumoPlant

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]


def _fcd(path):
    rows = []
    fields = ["id", "speed", "pos", "lane"]
    for ts, v in sumolib.xml.parse_fast_nested(str(path), "timestep", ["time"], "vehicle", fields):
        rows.append((float(ts.time), v.id, float(v.speed), float(v.pos), v.lane))
    return pd.DataFrame(rows, columns=["time", "id", "speed", "pos", "fcd_lane"])


def test_step_log_joins_fcd_by_time_and_id(tmp_path):
    base = load_config(ROOT / "scenarios.yaml").scenario("paper-s1")
    # inserted after 3 s of SUMO time, so SUMO time and plant time differ
    sumo = SumoScenario(sumocfg="sumo_scenarios/straight/straight.sumocfg", depart_s=3.0)
    scenario = dataclasses.replace(base, duration_s=5.0, sumo=sumo)
    outputs = SumoRun(fcd_output=tmp_path / "fcd.xml")
    result = run(
        scenario,
        "mpc",
        ERROR_PRESETS["none"],
        plant=SumoPlant.from_scenario(scenario, ROOT, outputs),
    )
    assert result.status == "ok"
    steps, fcd = result.steps, _fcd(tmp_path / "fcd.xml")
    assert set(fcd["id"]) == {"leader", "f1", "f2", "f3", "f4"}  # fcd: platoon, the default
    assert result.plant_info["t0_sumo_s"] == pytest.approx(3.0)
    assert steps["sumo_time_s"].min() == pytest.approx(3.0)
    steps = steps.assign(time=steps["sumo_time_s"].round(3))
    joined = steps.merge(fcd, left_on=["time", "vehicle_id"], right_on=["time", "id"])
    assert len(joined) == len(steps) == 51 * 5  # every logged state is in the FCD
    assert (
        (joined["lane"] == joined["fcd_lane"]).all()
        and (joined["lane"] == "road_0").all()
        and (joined["edge"] == "road").all()
    )
    # SUMO writes 2 decimals: speeds and lane positions agree to that
    assert (joined["v_mps"] - joined["speed"]).abs().max() <= 0.005 + 1e-9
    assert (joined["road_pos_m"] - joined["pos"]).abs().max() <= 0.005 + 1e-9  # one edge
