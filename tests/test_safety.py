"""Each metric of perl_sumo.analysis.safety against a small step log whose values are computed by
hand."""

import math

import numpy as np
import pandas as pd
import pytest

from perl_sumo.analysis import safety

DT = 0.5
L = 5.0  # vehicle length [m]


def make_log(dt, **per_vehicle):
    """A step log from (time x vehicle) lists: p, v, a, s (spacing), p_ref; status, solve."""
    p = np.array(per_vehicle["p"], float)
    times, n = p.shape
    status = per_vehicle.get("status", ["solved"] * (times - 1) + [""])
    solve = per_vehicle.get("solve", [0.001] * (times - 1) + [np.nan])
    zeros = np.zeros((times, n))
    frame = {
        "time_s": np.repeat(np.arange(times) * dt, n),
        "vehicle": np.tile(np.arange(n), times),
        "p_ref_m": np.array(per_vehicle.get("p_ref", p), float).ravel(),
        "v_ref_mps": zeros.ravel(),
        "a_ref_mps2": zeros.ravel(),
        "p_m": p.ravel(),
        "v_mps": np.array(per_vehicle["v"], float).ravel(),
        "a_mps2": np.array(per_vehicle.get("a", zeros), float).ravel(),
        "spacing_m": np.array(per_vehicle["s"], float).ravel(),
    }
    for col in ("u_mpc_mps", "u_cmd_mps", "u_applied_mps", "residual_mps"):
        frame[col] = zeros.ravel()
    frame["solver_status"] = np.repeat(np.array(status, dtype=object), n)
    frame["solve_time_s"] = np.repeat(np.array(solve, float), n)
    # shuffle the rows: no metric may depend on the row order
    return pd.DataFrame(frame).sample(frac=1.0, random_state=3).reset_index(drop=True)


NAN = np.nan
# Log A: leader + 3 followers, 4 logged times t = 0, 0.5, 1.0, 1.5 s (dt = 0.5 s).
# columns: vehicle 0 (leader), 1, 2, 3; rows: time.
V = [[10, 10, 10, 10], [10, 12, 14, 10], [10, 8, 9, 10], [10, 10, 0, 10]]
S = [[NAN, 20, 20, 20], [NAN, 18, 19, 21], [NAN, 22, 16, 20], [NAN, 20, 25, 19]]
A = [[0, 0, 0.5, 0], [0, 1, 0.5, 0], [0, -1, 0.5, 0], [0, 0, 0.5, 2]]
LEAD_REF = np.array([0.0, 5.0, 10.0, 15.0])
# references: follower 1 20 m behind the leader's, 2 22 m behind 1's, 3 20 m behind 2's
P_REF = np.c_[LEAD_REF, LEAD_REF - 20, LEAD_REF - 42, LEAD_REF - 62]
P = LEAD_REF[:, None] - np.cumsum(np.nan_to_num(S), axis=1)  # consistent with S
STATUS = ["solved", "inaccurate", "max_iter", ""]
SOLVE = [0.01, 0.03, 0.02, NAN]


@pytest.fixture
def log_a():
    return make_log(DT, p=P, v=V, a=A, s=S, p_ref=P_REF, status=STATUS, solve=SOLVE)


def test_min_spacing(log_a):
    # min of the followers' spacings: 16 (follower 2 at t = 1.0)
    assert safety.min_spacing_m(log_a) == 16.0


def test_min_time_gap(log_a):
    # (s - 5) / v for v > 0.1:
    #   follower 1: 15/10 = 1.5, 13/12 = 1.083, 17/8 = 2.125, 15/10 = 1.5
    #   follower 2: 15/10 = 1.5, 14/14 = 1.0,  11/9 = 1.222, (v = 0: skipped)
    #   follower 3: 15/10 = 1.5, 16/10 = 1.6,  15/10 = 1.5,  14/10 = 1.4
    assert safety.min_time_gap_s(log_a, L) == pytest.approx(1.0)
    # with 10 m vehicles: follower 2 at t = 0.5 gives (19 - 10) / 14 = 0.642857
    assert safety.min_time_gap_s(log_a, 10.0) == pytest.approx(9 / 14)


def test_min_time_gap_standing_platoon_is_inf():
    log = make_log(DT, p=[[0, -20]] * 2, v=[[0, 0.05]] * 2, s=[[NAN, 20]] * 2)
    assert safety.min_time_gap_s(log) == math.inf


def test_min_ttc(log_a):
    # closing speed v_i - v_{i-1} (> 0 only), gap s - 5:
    #   follower 1: v1 - v0 = 0, 2, -2, 0      -> t=0.5: 13 / 2 = 6.5
    #   follower 2: v2 - v1 = 0, 2, 1, -10     -> t=0.5: 14 / 2 = 7; t=1.0: 11 / 1 = 11
    #   follower 3: v3 - v2 = 0, -4, 1, 10     -> t=1.0: 15 / 1 = 15; t=1.5: 14 / 10 = 1.4
    assert safety.min_ttc_s(log_a, L) == pytest.approx(1.4)
    ttc = safety.ttc_s(log_a, L)
    assert ttc.loc[0.5, 1] == pytest.approx(6.5) and ttc.loc[1.0, 2] == pytest.approx(11.0)
    assert np.isnan(ttc.loc[0.0, 1])  # not closing


def test_min_ttc_never_closing_is_inf():
    log = make_log(DT, p=[[0, -20, -40]] * 3, v=[[10, 10, 9]] * 3, s=[[NAN, 20, 20]] * 3)
    assert safety.min_ttc_s(log) == math.inf


def test_collisions_from_log():
    # follower 1: gap s - 5 = 5, 0, -2, 3, -1, NaN -> episodes {t1, t2} and {t4}: 2
    # follower 2: gap -1 at every time             -> one episode: 1
    s = [[NAN, 10, 4], [NAN, 5, 4], [NAN, 3, 4], [NAN, 8, 4], [NAN, 4, 4], [NAN, NAN, 4]]
    log = make_log(DT, p=np.zeros((6, 3)), v=np.full((6, 3), 10.0), s=s)
    assert safety.collisions_from_log(log, L) == 3
    # 3 m vehicles: follower 1 gaps 7, 2, 0, 5, 1 -> one episode ({t2}); follower 2 gap 1: none
    assert safety.collisions_from_log(log, 3.0) == 1
    assert safety.collisions_from_log(log, 0.5) == 0


def test_spacing_error_and_string_stability(log_a):
    # reference spacings: 20 (1 behind the leader), 22 (2 behind 1), 20 (3 behind 2)
    #   e1 = s1 - 20 = 0, -2, 2, 0   -> M1 = 2
    #   e2 = s2 - 22 = -2, -3, -6, 3 -> M2 = 6
    #   e3 = s3 - 20 = 0, 1, 0, -1   -> M3 = 1
    e = safety.spacing_error_m(log_a)
    assert e[2].tolist() == [-2.0, -3.0, -6.0, 3.0]
    assert safety.max_spacing_errors_m(log_a).to_dict() == {1: 2.0, 2: 6.0, 3: 1.0}
    ratios = safety.string_stability_ratios(log_a)
    assert ratios == {1: pytest.approx(3.0), 2: pytest.approx(1 / 6)}
    assert safety.string_stability_ratio(log_a) == pytest.approx(3.0)


def test_string_stability_degenerate():
    # one follower: no ratio
    one = make_log(DT, p=[[0, -20]] * 2, v=[[10, 10]] * 2, s=[[NAN, 21]] * 2, p_ref=[[0, -20]] * 2)
    assert safety.string_stability_ratios(one) == {}
    assert np.isnan(safety.string_stability_ratio(one))
    # follower 1 exactly on its reference, follower 2 off by 1 m: M2 / M1 = 1 / 0 = inf
    two = make_log(
        DT,
        p=[[0, -20, -41]] * 2,
        v=[[10] * 3] * 2,
        s=[[NAN, 20, 21]] * 2,
        p_ref=[[0, -20, -40]] * 2,
    )
    assert safety.string_stability_ratio(two) == math.inf


def test_rms_jerk(log_a):
    # forward differences of a over dt = 0.5:
    #   follower 1: (1-0, -1-1, 0+1) / 0.5 = 2, -4, 2
    #   follower 2: 0, 0, 0
    #   follower 3: 0, 0, (2-0) / 0.5 = 4
    # squares 4 + 16 + 4 + 16 = 40 over 9 samples: sqrt(40 / 9) = 2.108185
    assert safety.rms_jerk_mps3(log_a, DT) == pytest.approx(math.sqrt(40 / 9))


def test_control_effort(log_a):
    # a^2 over steps k = 0, 1, 2 (t_K = 1.5 s starts no step):
    #   follower 1: 0 + 1 + 1 = 2; follower 2: 3 x 0.25 = 0.75; follower 3: 0
    # (2 + 0.75) x 0.5 s = 1.375 m^2/s^3
    assert safety.control_effort(log_a, DT) == pytest.approx(1.375)


def test_solver_stats(log_a):
    # statuses per step: solved, inaccurate, max_iter, "" (t_K: no solve) -> 1 failure,
    # counted once although every vehicle's row carries it.
    # solve times 0.01, 0.03, 0.02: median 0.02; p95 = 0.02 + 0.9 x (0.03 - 0.02) = 0.029
    assert safety.solver_stats(log_a) == {
        "solver_failures": 1,
        "fallback_steps": 0,
        "solve_time_median_s": pytest.approx(0.02),
        "solve_time_p95_s": pytest.approx(0.029),
        "solve_time_max_s": pytest.approx(0.03),
    }


def test_solver_stats_without_solver():
    log = make_log(
        DT,
        p=[[0, -20]] * 3,
        v=[[10, 10]] * 3,
        s=[[NAN, 20]] * 3,
        status=[None, "", None],
        solve=[NAN] * 3,
    )
    stats = safety.solver_stats(log)
    assert stats["solver_failures"] == 0
    assert all(
        np.isnan(stats[k]) for k in ("solve_time_median_s", "solve_time_p95_s", "solve_time_max_s")
    )


def test_extended_metrics(log_a):
    m = safety.extended_metrics(log_a, DT, L)
    assert m == {
        "min_spacing_m": 16.0,
        "min_time_gap_s": pytest.approx(1.0),
        "min_ttc_s": pytest.approx(1.4),
        "collisions_log": 0,
        "string_stability_ratio": pytest.approx(3.0),
        "rms_jerk_mps3": pytest.approx(math.sqrt(40 / 9)),
        "control_effort_m2ps3": pytest.approx(1.375),
        "solver_failures": 1,
        "fallback_steps": 0,
        "solve_time_median_s": pytest.approx(0.02),
        "solve_time_p95_s": pytest.approx(0.029),
        "solve_time_max_s": pytest.approx(0.03),
    }
    assert safety.log_dt_s(log_a) == DT


def test_fallback_steps_are_failures_counted_apart():
    log = make_log(
        DT,
        p=[[0, -20]] * 4,
        v=[[10, 10]] * 4,
        s=[[NAN, 20]] * 4,
        status=["solved", "fallback", "soft", ""],
        solve=[0.01, 0.02, 0.03, NAN],
    )
    stats = safety.solver_stats(log)
    assert (stats["solver_failures"], stats["fallback_steps"]) == (2, 1)  # fallback and soft


def test_spacing_violations():
    # follower spacings 20, 14.9, 30 + 2e-10 (rounding, not a violation), 31, NaN
    log = make_log(
        DT,
        p=[[0, -20]] * 5,
        v=[[10, 10]] * 5,
        s=[[NAN, 20], [NAN, 14.9], [NAN, 30 + 2e-10], [NAN, 31], [NAN, NAN]],
    )
    assert safety.spacing_violations(log, 15.0, 30.0) == 2
