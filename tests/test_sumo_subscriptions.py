"""The state the SUMO plant reads through its subscriptions is, step by step and to the last bit,
what SUMO's own getters say: positions, speeds, accelerations, lanes, the vehicle directly ahead
of each follower (cut-ins included) and the emergency-braking count; and the baselines' speeds
with the vTypes' limits read once are those with every getter asked each step."""

from pathlib import Path

import numpy as np
import pytest

from perl_sumo import load_config, run
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.plant import SumoPlant
from perl_sumo.sim.sumo.setup import baseline_options

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]


class GetterCheckedPlant(SumoPlant):
    """A SUMO plant that, after every step, reads the same quantities through the getters."""

    checked = 0
    foreign_ahead = 0
    brakes = 0

    def step(self, u_actuated):
        before = np.r_[self.platoon.state.leader[1], self.platoon.state.v]
        state = super().step(u_actuated)
        veh = self.backend.api.vehicle
        ids = self.ids
        p = np.array([veh.getDistance(vid) for vid in ids]) + self.platoon.p0
        v = np.array([veh.getSpeed(vid) for vid in ids])
        a = np.array([veh.getAcceleration(vid) for vid in ids])
        assert np.r_[state.leader[0], state.p].tobytes() == p.tobytes()
        assert np.r_[state.leader[1], state.v].tobytes() == v.tobytes()
        assert state.leader[2] == a[0]  # a free leader's a is SUMO's
        assert self.lanes == [veh.getLaneID(vid) for vid in ids]
        assert all(veh.getRoadID(vid) for vid in ids)
        want = np.full((self.n, 3), np.nan)
        for i, vid in enumerate(ids[1:]):
            leader = veh.getLeader(vid, self.sumo.lookahead_m)
            if leader and leader[0] and leader[0] != ids[i]:
                other, gap = leader
                front = p[i + 1] + gap + veh.getMinGap(vid) + veh.getLength(other)
                want[i] = (front, veh.getSpeed(other), veh.getAcceleration(other))
                self.foreign_ahead += 1
        assert state.ahead.tobytes() == want.tobytes()
        decel = (before - v) / self.model.dt_s
        limit = np.array([veh.getEmergencyDecel(vid) for vid in ids]) + 1e-9
        self.brakes += int(sum(d > b for d, b in zip(decel.tolist(), limit.tolist(), strict=True)))
        assert self.counters.emergency_brakes == self.brakes
        self.checked += 1
        return state


def test_subscribed_state_is_the_getters_state_step_by_step():
    cfg = load_config(ROOT / "scenarios.yaml")
    scenario = cfg.scenario("corridor")
    plant = GetterCheckedPlant.from_scenario(scenario, ROOT, SumoRun(seed=0))
    result = run(scenario, "mpc", cfg.error("none"), 0, "none", plant=plant)
    assert result.status == "ok"
    assert plant.checked == round(scenario.duration_s / scenario.dt_s)
    assert plant.foreign_ahead > 0  # a vehicle cut in: the ahead rows were compared too
    assert plant.counters.cutins >= 1


class FollowCheckedPlant(SumoPlant):
    """A SUMO plant whose baseline speeds are recomputed with every getter called each step."""

    checked = 0

    def follow_speeds(self, state=None):
        out = super().follow_speeds(state)
        s = self.platoon.state if state is None else state
        veh, dt = self.backend.api.vehicle, self.model.dt_s
        want = []
        for i, vid in enumerate(self.ids[1:]):
            v = max(float(s.v[i]), 0.0)
            leader = veh.getLeader(vid, self.sumo.lookahead_m)
            if leader and leader[0]:
                lid, gap = leader
                args = (gap, veh.getSpeed(lid), veh.getApparentDecel(lid), lid)
            else:
                args = (1.0e6, veh.getAllowedSpeed(vid), veh.getDecel(vid), "")
            speed = veh.getFollowSpeed(vid, v, *args)
            v_max = min(veh.getAllowedSpeed(vid), veh.getMaxSpeed(vid), v + veh.getAccel(vid) * dt)
            v_min = min(v - veh.getEmergencyDecel(vid) * dt, v_max)
            want.append(max(min(speed, v_max), v_min, 0.0))
        assert out.tobytes() == np.array(want).tobytes()
        self.checked += 1
        return out


def test_baseline_speeds_with_cached_vtype_limits_are_the_getters_speeds():
    """IDM (no state of its own in getFollowSpeed, so asking twice is harmless)."""
    cfg = load_config(ROOT / "scenarios.yaml")
    scenario = cfg.scenario("corridor")
    run_opts = SumoRun(seed=0, **baseline_options(scenario, "sumo:idm"))
    plant = FollowCheckedPlant.from_scenario(scenario, ROOT, run_opts)
    result = run(scenario, "sumo:idm", cfg.error("none"), 0, "none", plant=plant)
    assert result.status == "ok"
    assert plant.checked == round(scenario.duration_s / scenario.dt_s)
