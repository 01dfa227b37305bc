"""Followers obey traffic lights: a light that turns yellow then red between the leader and f2."""

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sumolib

from perl_sumo.experiments.runner import run
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import ERROR_PRESETS, LeaderConfig
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.plant import SumoPlant

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]


def _light_network(tmp_path):
    """A 1.5 km one-lane road, a traffic light (id J, always green by its program) at 300 m."""
    (tmp_path / "s.nod.xml").write_text(
        '<nodes><node id="A" x="0" y="0"/><node id="J" x="300" y="0" type="traffic_light"/>'
        '<node id="B" x="1500" y="0"/></nodes>'
    )
    (tmp_path / "s.edg.xml").write_text(
        '<edges><edge id="AJ" from="A" to="J" numLanes="1" speed="20"/>'
        '<edge id="JB" from="J" to="B" numLanes="1" speed="20"/></edges>'
    )
    (tmp_path / "s.tll.xml").write_text(
        '<tlLogics><tlLogic id="J" type="static" programID="0" offset="0">'
        '<phase duration="1000" state="G"/></tlLogic></tlLogics>'
    )
    subprocess.run(
        [
            sumolib.checkBinary("netconvert"),
            "-n", "s.nod.xml", "-e", "s.edg.xml", "-i", "s.tll.xml", "-o", "s.net.xml",
        ],
        cwd=tmp_path,
        check=True,
        stdout=subprocess.DEVNULL,
    )  # fmt: skip
    (tmp_path / "s.rou.xml").write_text(
        '<routes><vType id="cav" length="5" minGap="2.5" accel="3" decel="5" sigma="0"/>'
        '<route id="platoon_route" edges="AJ JB"/></routes>'
    )
    (tmp_path / "s.sumocfg").write_text(
        '<configuration><input><net-file value="s.net.xml"/><route-files value="s.rou.xml"/>'
        "</input></configuration>"
    )
    return tmp_path / "s.sumocfg"


class _Light(SumoPlant):
    """Light J turns yellow when the leader is 10 m before it, red 3 s later, green after 20 s
    of red; records (SUMO time, J's state, each platoon vehicle's edge and lane position)."""

    def step(self, u):
        api = self.backend.api
        now = api.simulation.getTime()
        lead = api.vehicle.getLanePosition("leader")
        if not hasattr(self, "yellow_at") and lead >= self.line_m - 10.0:
            self.yellow_at = now
        if hasattr(self, "yellow_at"):
            since = now - self.yellow_at
            state = "y" if since < 3.0 - 1e-9 else "r" if since < 23.0 - 1e-9 else "G"
            api.trafficlight.setRedYellowGreenState("J", state)
        state = super().step(u)
        self.trace = getattr(self, "trace", [])
        self.trace.append(
            (
                api.simulation.getTime() - self.model.dt_s,
                api.trafficlight.getRedYellowGreenState("J"),
                [(api.vehicle.getRoadID(v), api.vehicle.getLanePosition(v)) for v in self.ids],
            )
        )
        return state


@pytest.mark.slow
def test_followers_stop_at_a_red_light_and_go_on_after_green(tmp_path):
    cfg = _light_network(tmp_path)
    base = load_config(ROOT / "scenarios.yaml").scenario("paper-s1")
    scenario = dataclasses.replace(
        base,
        duration_s=45.0,
        leader=LeaderConfig(profile="constant", speed_mps=15.0),
        sumo=SumoScenario(sumocfg=cfg.name),
    )
    plant = _Light.from_scenario(scenario, tmp_path)
    line_m = sumolib.net.readNet(str(tmp_path / "s.net.xml")).getLane("AJ_0").getLength()
    plant.line_m = line_m
    assert plant.capabilities.traffic  # the light needs the MPC's obstacle rows
    result = run(scenario, "mpc", ERROR_PRESETS["none"], plant=plant)
    assert result.status == "ok"
    red = [(t, where) for t, light, where in plant.trace if light == "r"]
    assert len(red) == 200  # 20 s of red
    # f1 (about 30 m from the line at the yellow: it needs 0.5 v + v^2/9 = 32.5 m) goes on
    # yellow; f2..f4 (>= 50 m) stop with their fronts at or before the line
    assert all(where[1][0] == "JB" for _, where in red)
    for j in (2, 3, 4):
        edges = {where[j][0] for _, where in red}
        assert edges == {"AJ"}
        # the obstacle holds the front 1 m before the line; the soft QP may give up to that 1 m
        assert max(where[j][1] for _, where in red) <= line_m
    front = max(where[2][1] for _, where in red)
    assert front > line_m - 1.5  # f2 waits right at the line
    steps = result.steps
    f2 = steps[steps["vehicle_id"] == "f2"]
    assert f2["v_mps"].min() == pytest.approx(0.0, abs=1e-6)  # stopped
    # after green they all cross and drive on
    assert plant.trace[-1][2][4][0] == "JB"
    assert result.metrics["red_light_violations"] == 0 == result.plant_info["red_light_violations"]
    assert np.isfinite(steps["p_m"]).all()


@pytest.mark.parametrize(
    ("dynamics", "lag_s"),
    [
        (Dynamics(tau_s=0.5, accel_model="paper"), 0.5),  # gain dt / tau: 1 / gain is 5 s
        (Dynamics(tau_s=0.7), 0.7),  # gain 1 / tau
        ([Dynamics(tau_s=0.5, accel_model="paper"), Dynamics(tau_s=1.0, accel_model="paper")], 1.0),
    ],
)
def test_the_yellow_rule_lag_is_tau_in_seconds_for_either_reading(tmp_path, dynamics, lag_s):
    """The yellow rule's ``v tau + v^2 / (2 b)`` takes the actuator's time constant in seconds
    (the slowest follower's), whichever reading of the acceleration row the plant has."""
    n = 1 if isinstance(dynamics, Dynamics) else len(dynamics)
    profile = make_profile(LeaderConfig(profile="constant", speed_mps=15.0), 10.0)
    sumo = SumoScenario(sumocfg=str(_light_network(tmp_path)))
    with SumoPlant(sumo, profile, n, 20.0, 0.1, dynamics) as plant:
        plant.reset()
        signals = plant.platoon.observation.signals
        assert signals is not None  # the network has a light
        assert signals.tau_s == lag_s
