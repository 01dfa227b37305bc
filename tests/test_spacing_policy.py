"""Spacing policies: the configuration, the MPC's time-gap references and the policy metrics,
against hand-computed values."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from perl_sumo.analysis.spacing import common_rules, policy_metrics, spacing_error_m
from perl_sumo.control.reference import MeasuredLeaderReference, ProfileReference, make_reference
from perl_sumo.errors import ConfigError
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import LeaderConfig
from perl_sumo.scenario.settings import SpacingPolicy
from perl_sumo.scenario.spacing import SpacingRule

TG = SpacingRule("time_gap", 20.0, s0_m=2.0, time_gap_s=1.0, vehicle_length_m=5.0)


def test_desired_spacing_by_hand():
    assert TG.desired_m(0.0) == pytest.approx(7.0)
    np.testing.assert_allclose(TG.desired_m(np.array([10.0, 33.0])), [17.0, 40.0])
    np.testing.assert_allclose(SpacingRule("constant", 20.0).desired_m(np.array([0.0, 9.0])), 20)


@pytest.mark.parametrize(
    ("block", "message"),
    [
        ("{kind: timegap}", "kind must be one of constant, time_gap; got 'timegap'"),
        ("{kind: time_gap, time_gap_s: 0}", "time_gap_s must be > 0"),
        ("{kind: time_gap, s0_m: -1}", "s0_m must be >= 0"),
        ("{kind: time_gap, gap_s: 1}", "gap_s"),
        # 2.5 + 5 + 1.0 x 33 = 40.5 m lies outside the default bounds [15, 30]
        ("{kind: time_gap}", r"time-gap spacing at the leader's speed_mps \(40.5 m\)"),
    ],
)
def test_bad_policies_are_one_line_config_errors(tmp_path, block, message):
    path = tmp_path / "s.yaml"
    path.write_text(
        "scenarios:\n  x:\n    leader: {profile: constant, speed_mps: 33.0}\n"
        f"    spacing_policy: {block}\n"
    )
    with pytest.raises(ConfigError, match=message) as info:
        load_config(path)
    assert "\n" not in str(info.value)


def test_shipped_time_gap_scenarios_load():
    cfg = load_config("scenarios.yaml")
    rule = cfg.scenario("corridor-tg").spacing_rule
    assert (rule.kind, rule.s0_m, rule.time_gap_s, rule.vehicle_length_m) == (
        "time_gap",
        3.0,
        1.0,
        5.0,
    )
    assert cfg.scenario("corridor").spacing_rule.constant
    exp = cfg.experiments["compare"]
    assert set(exp.scenarios) == {"corridor", "corridor-tg", "arterial", "arterial-tg"}
    assert set(exp.errors) == {"none", "affine", "quadratic"} and len(exp.seeds) == 5
    assert {"mpc", "mpc+q", "mpc+nn", "sumo:krauss", "sumo:idm", "sumo:acc", "sumo:cacc"} <= set(
        exp.controllers
    )


def test_profile_time_gap_references_by_hand():
    # the paper's scenario 2: 15 m/s for 2 s, then -2 m/s^2; at t = 4 s the leader is at
    # 15 x 4 - 0.5 x 2 x 2^2 = 56 m past its start, at 11 m/s
    leader = LeaderConfig(profile="phases", speed_mps=15.0, phases=((2.0, 0.0), (5.5, -2.0)))
    profile = make_profile(leader, 20.0)
    ref = ProfileReference(profile, 2, TG, 0.1, horizon=5, steps=100)
    lead0, _ = ref.now(0, None)
    lead, x = ref.now(40, None)
    np.testing.assert_allclose(lead, [lead0[0] + 56.0, 11.0, -2.0])
    # spacing s0 + L + h v = 2 + 5 + 11 = 18 m to each predecessor; the leader's speed and
    # acceleration for both followers
    np.testing.assert_allclose(x, [lead[0] - 18.0, lead[0] - 36.0, 11.0, 11.0, -2.0, -2.0])
    x_h, lead_h = ref.horizon(39, None)
    np.testing.assert_allclose(x_h[0], x)
    np.testing.assert_allclose(lead_h[0], lead[0])
    # at 15 m/s: 22 m
    _, x0 = ref.now(0, None)
    np.testing.assert_allclose(x0[:2], [lead0[0] - 22.0, lead0[0] - 44.0])


def test_measured_leader_time_gap_references_by_hand():
    ref = MeasuredLeaderReference(n=2, policy=TG, dt_s=0.5, horizon=2)
    state = PlatoonState(
        0.0, np.array([100.0, 10.0, 2.0]), np.array([80.0, 60.0]), np.full(2, 9.0), np.zeros(2)
    )
    x, lead = ref.horizon(0, state)
    # leader predicted at 0.5 s: 105.25 m, 11 m/s -> gaps 7 + 11 = 18 m; at 1 s: 111 m, 12 m/s
    np.testing.assert_allclose(lead, [105.25, 111.0])
    np.testing.assert_allclose(x[0], [87.25, 69.25, 11.0, 11.0, 2.0, 2.0])
    np.testing.assert_allclose(x[1], [92.0, 73.0, 12.0, 12.0, 2.0, 2.0])
    lead_now, x_now = ref.now(0, state)  # the measured leader, at 10 m/s: 17 m gaps
    np.testing.assert_allclose(lead_now, [100.0, 10.0, 2.0])
    np.testing.assert_allclose(x_now, [83.0, 66.0, 10.0, 10.0, 2.0, 2.0])


def test_make_reference_follows_the_scenario_policy():
    cfg = load_config("scenarios.yaml")
    s2 = cfg.scenario("paper-s2")
    ref = make_reference(s2)  # constant: 20 m apart
    lead, x = ref.now(0, None)
    np.testing.assert_allclose(x[:4], lead[0] - 20.0 * np.arange(1, 5))
    tg = dataclasses.replace(
        s2, spacing_policy=SpacingPolicy(kind="time_gap", s0_m=2.0, time_gap_s=0.8)
    )
    lead, x = make_reference(tg).now(0, None)  # 2 + 5 + 0.8 x 15 = 19 m
    np.testing.assert_allclose(x[:4], lead[0] - 19.0 * np.arange(1, 5))
    assert isinstance(
        make_reference(load_config("scenarios.yaml").scenario("corridor-tg")),
        MeasuredLeaderReference,
    )


def _log():
    """Two followers behind a leader, two logged times, one NaN row (a run that ended)."""
    return pd.DataFrame(
        {
            "time_s": [0.0, 0.0, 0.0, 0.1, 0.1, 0.1, 0.2, 0.2, 0.2],
            "vehicle": [0, 1, 2] * 3,
            "spacing_m": [np.nan, 20.0, 22.0, np.nan, 19.0, 25.0, np.nan, np.nan, np.nan],
            "v_mps": [10.0, 10.0, 10.0, 12.0, 12.0, 15.0, np.nan, np.nan, np.nan],
        }
    )


def test_policy_metrics_on_a_hand_made_log():
    constant = SpacingRule("constant", 20.0)
    # constant 20 m: errors 0, 2, -1, 5; time gap 2 + 5 + v: desired 17, 17, 19, 22 -> 3, 5, 0, 3
    np.testing.assert_allclose(spacing_error_m(_log(), constant)[:4], [0.0, 2.0, -1.0, 5.0])
    assert policy_metrics(_log(), constant, TG) == pytest.approx(
        {
            "CAE_s_constant": 8.0,
            "MAE_s_constant": 5.0,
            "CAE_s_time_gap": 11.0,
            "MAE_s_time_gap": 5.0,
        }
    )
    with pytest.raises(ValueError, match="two constant policies"):
        policy_metrics(_log(), constant, SpacingRule("constant", 25.0))


def test_common_rules_score_against_both_policies():
    cfg = load_config("scenarios.yaml")
    constant, tg = common_rules(cfg.scenario("arterial-tg"))
    assert (constant.kind, constant.spacing_m) == ("constant", 20.0)
    assert tg.desired_m(10.0) == pytest.approx(18.0)


def test_time_gap_references_keep_each_predecessors_own_length():
    # a 12 m truck as follower 1: follower 2 keeps s0 + 12 + h v behind it, not s0 + 5 + h v
    truck = SpacingRule("time_gap", 20.0, s0_m=2.0, time_gap_s=1.0, lengths_m=(5.0, 12.0, 5.0))
    ref = MeasuredLeaderReference(n=2, policy=truck, dt_s=0.5, horizon=1)
    state = PlatoonState(
        0.0, np.array([100.0, 10.0, 0.0]), np.array([80.0, 60.0]), np.full(2, 10.0), np.zeros(2)
    )
    _, x = ref.now(0, state)
    np.testing.assert_allclose(x[:2], [100.0 - 17.0, 100.0 - 17.0 - 24.0])
    np.testing.assert_allclose(truck.desired_m(10.0, np.array([5.0, 12.0])), [17.0, 24.0])
    # the policy metric scores each follower against its own predecessor's length
    log = pd.DataFrame(
        {
            "vehicle": [0, 1, 2],
            "v_mps": [10.0, 10.0, 10.0],
            "spacing_m": [np.nan, 17.0, 25.0],
        }
    )
    np.testing.assert_allclose(spacing_error_m(log, truck), [0.0, 1.0])


def test_a_constant_spacing_shorter_than_a_vehicle_is_a_one_line_error(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(
        "scenarios:\n  x:\n    followers: 3\n    spacing_m: 20.0\n"
        "    vehicles: [{follower: 1, length_m: 25.0}]\n"
    )
    with pytest.raises(ConfigError, match=r"follower 2's predecessor \(25 m\)") as info:
        load_config(path)
    assert "\n" not in str(info.value)
    path.write_text("scenarios:\n  x:\n    spacing_m: 20.0\n    vehicle_length_m: 25.0\n")
    with pytest.raises(ConfigError, match=r"spacing_m \(20\) must exceed"):
        load_config(path)
