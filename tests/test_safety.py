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
    #   e1 = s1 - 20 = 0, -2, 2, 0   -> max 2, RMS sqrt(8/4) = sqrt(2)
    #   e2 = s2 - 22 = -2, -3, -6, 3 -> max 6, RMS sqrt(58/4) = sqrt(14.5)
    #   e3 = s3 - 20 = 0, 1, 0, -1   -> max 1, RMS sqrt(2/4) = sqrt(0.5)
    # floor: 1% of the median reference spacing 20 m = 0.2 m, below every denominator here.
    e = safety.spacing_error_m(log_a)
    assert e[2].tolist() == [-2.0, -3.0, -6.0, 3.0]
    assert safety.max_spacing_errors_m(log_a).to_dict() == {1: 2.0, 2: 6.0, 3: 1.0}
    assert safety.reference_spacing_m(log_a) == 20.0
    g = safety.string_gains(log_a)
    assert g[["from", "to"]].values.tolist() == [[1, 2], [2, 3], [1, 3]]
    np.testing.assert_allclose(g["linf"], [3.0, 1 / 6, 0.5], rtol=1e-12)
    np.testing.assert_allclose(g["l2"], [math.sqrt(7.25), math.sqrt(1 / 29), 0.5], rtol=1e-12)
    assert safety.string_stability(log_a) == {
        "string_gain_l2": pytest.approx(math.sqrt(7.25)),
        "string_gain_linf": pytest.approx(3.0),
        "string_gain_l2_head_tail": pytest.approx(0.5),
        "string_gain_linf_head_tail": pytest.approx(0.5),
    }


def _sinusoid_log(amplitudes_m, lags_s=None):
    """Followers whose spacing errors are amplitude x sin(pi t / 2 - pi lag / 2) (period 4 s),
    sampled every 0.5 s over 5 whole periods (peaks on the grid); reference spacing 20 m."""
    t = np.arange(40) * DT
    lags_s = lags_s or [0.0] * len(amplitudes_m)
    err = [a * np.sin(np.pi * (t - lag) / 2) for a, lag in zip(amplitudes_m, lags_s, strict=True)]
    n = len(amplitudes_m)
    p_ref = 10.0 * t[:, None] - 20.0 * np.arange(n + 1)
    s = np.column_stack([np.full(t.size, NAN), *(20.0 + e for e in err)])
    return make_log(DT, p=p_ref, v=np.full((t.size, n + 1), 10.0), s=s, p_ref=p_ref)


def test_string_gains_of_sinusoids_are_their_amplitude_ratios():
    # e2 = 2 e1 half a second later, e3 = e2 / 4 another half second later: whatever the lag,
    # the l2 (RMS) and peak gains are the amplitude ratios 2, 1/4, and 1/2 head to tail.
    log = _sinusoid_log([1.0, 2.0, 0.5], [0.0, 0.5, 1.0])
    g = safety.string_gains(log)
    np.testing.assert_allclose(g["l2"], [2.0, 0.25, 0.5], rtol=1e-12)
    np.testing.assert_allclose(g["linf"], [2.0, 0.25, 0.5], rtol=1e-12)
    m = safety.string_stability(log)
    assert m["string_gain_l2"] == pytest.approx(2.0) and m["string_gain_linf"] == pytest.approx(2.0)
    assert m["string_gain_l2_head_tail"] == pytest.approx(0.5)


@pytest.mark.parametrize("tiny", [1e-6, 0.0])
def test_a_tiny_error_does_not_blow_the_gain_up(tiny):
    # Follower 1 tracks (nearly) perfectly, follower 2 is off by 0.1 m peak. The ratio of the
    # raw norms would be 1e5 (or inf); the denominator's floor, 1% of 20 m = 0.2 m, gives
    # 0.1 / 0.2 = 0.5 peak to peak and (0.1 / sqrt(2)) / 0.2 = 0.354 in RMS (l2).
    g = safety.string_gains(_sinusoid_log([tiny, 0.1]))
    assert g["linf"].tolist() == [pytest.approx(0.5)]
    assert g["l2"].tolist() == [pytest.approx(0.1 / math.sqrt(2) / 0.2)]
    m = safety.string_stability(_sinusoid_log([tiny, 0.1]))  # two followers: head to tail 1 -> 2
    assert m["string_gain_linf_head_tail"] == pytest.approx(0.5)


def test_string_stability_degenerate():
    # one follower: no pair, every gain NaN
    one = make_log(DT, p=[[0, -20]] * 2, v=[[10, 10]] * 2, s=[[NAN, 21]] * 2, p_ref=[[0, -20]] * 2)
    assert safety.string_gains(one).empty
    assert all(np.isnan(v) for v in safety.string_stability(one).values())
    # a sample missing in one follower (NaN) is left out of both norms of its pairs:
    # e1 = 1, 1, (2 missing in e2), e2 = 2, 2, NaN -> gains 2
    log = make_log(
        DT,
        p=[[0, -20, -40]] * 3,
        v=[[10] * 3] * 3,
        s=[[NAN, 21, 22], [NAN, 21, 22], [NAN, 22, NAN]],
        p_ref=[[0, -20, -40]] * 3,
    )
    g = safety.string_gains(log)
    assert g["l2"].tolist() == [pytest.approx(2.0)] and g["linf"].tolist() == [pytest.approx(2.0)]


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
        "soft_steps": 0,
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
        "near_miss_steps": 1,  # the default 1.5 s TTC: follower 3 at t3 (1.4 s)
        "near_misses": 1,
        "string_gain_l2": pytest.approx(math.sqrt(7.25)),
        "string_gain_linf": pytest.approx(3.0),
        "string_gain_l2_head_tail": pytest.approx(0.5),
        "string_gain_linf_head_tail": pytest.approx(0.5),
        "rms_jerk_mps3": pytest.approx(math.sqrt(40 / 9)),
        "control_effort_m2ps3": pytest.approx(1.375),
        "solver_failures": 1,
        "fallback_steps": 0,
        "soft_steps": 0,
        "solve_time_median_s": pytest.approx(0.02),
        "solve_time_p95_s": pytest.approx(0.029),
        "solve_time_max_s": pytest.approx(0.03),
    }
    assert safety.log_dt_s(log_a) == DT


def test_fallback_steps_are_failures_and_soft_steps_are_counted_apart():
    log = make_log(
        DT,
        p=[[0, -20]] * 4,
        v=[[10, 10]] * 4,
        s=[[NAN, 20]] * 4,
        status=["solved", "fallback", "soft", ""],
        solve=[0.01, 0.02, 0.03, NAN],
    )
    stats = safety.solver_stats(log)
    # a fallback has no solver's plan: a failure; a soft step is the soft QP's optimum: counted,
    # not a failure
    assert (stats["solver_failures"], stats["fallback_steps"], stats["soft_steps"]) == (1, 1, 1)


def test_spacing_violations():
    # follower spacings 20, 14.9, 30 + 2e-10 (rounding, not a violation), 31, NaN
    log = make_log(
        DT,
        p=[[0, -20]] * 5,
        v=[[10, 10]] * 5,
        s=[[NAN, 20], [NAN, 14.9], [NAN, 30 + 2e-10], [NAN, 31], [NAN, NAN]],
    )
    assert safety.spacing_violations(log, 15.0, 30.0) == 2


def test_near_misses_by_hand(log_a):
    # gaps s - L: follower 1: 15, 13, 17, 15; 2: 15, 14, 11, 20; 3: 15, 16, 15, 14 m.
    # TTC while closing in: f1 at t1 13 / 2 = 6.5 s, f2 at t1 7 s and t2 11 s, f3 at t2 15 s
    # and t3 14 / 10 = 1.4 s
    assert safety.near_misses(log_a, L, gap_m=12.0, ttc_s_max=1.5) == {
        "near_miss_steps": 2,  # f2 at t2 (gap 11 m), f3 at t3 (TTC 1.4 s)
        "near_misses": 2,
    }
    # gap below 14.5 m only: f1 at t1; f2 at t1 and t2 (one episode); f3 at t3
    assert safety.near_misses(log_a, L, gap_m=14.5, ttc_s_max=0.0) == {
        "near_miss_steps": 4,
        "near_misses": 3,
    }
    assert safety.near_misses(log_a, L, gap_m=0.0, ttc_s_max=0.0)["near_miss_steps"] == 0


def test_contact_is_a_collision_not_a_near_miss(log_a):
    touching = log_a.copy()
    touching.loc[(touching["vehicle"] == 1) & (touching["time_s"] == 0.5), "spacing_m"] = L
    counts = safety.near_misses(touching, L, gap_m=14.5, ttc_s_max=0.0)
    assert counts["near_miss_steps"] == 3  # f1's contact at t1 is no longer a near miss
