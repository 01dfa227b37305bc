"""Table 1's metrics and the safety counts against a hand-computed step log."""

import numpy as np
import pandas as pd
import pytest

from perl_sumo.analysis.metrics import gap, run_metrics
from perl_sumo.scenario.settings import Limits


def _log():
    # Two followers, three times; the leader (vehicle 0) must not count.
    rows = []
    data = {  # (t, vehicle): (p, p_ref, v, v_ref, spacing)
        (0.0, 1): (-20.0, -20.0, 15.0, 15.0, 20.0),
        (0.0, 2): (-40.0, -40.0, 15.0, 15.0, 20.0),
        (0.1, 1): (-18.0, -18.5, 15.2, 15.0, 18.0),
        (0.1, 2): (-39.0, -38.5, 14.7, 15.0, 21.0),
        (0.2, 1): (-16.0, -17.0, 15.5, 15.0, 16.0),
        (0.2, 2): (-29.0, -37.0, 15.0, 15.0, 13.0),
    }
    for (t, vid), (p, pr, v, vr, sp) in data.items():
        rows.append(
            dict(
                time_s=t,
                vehicle=vid,
                p_m=p,
                p_ref_m=pr,
                v_mps=v,
                v_ref_mps=vr,
                spacing_m=sp,
                solver_status="solved" if t < 0.2 else "",
                solve_time_s=0.001 * (1 + 10 * t) if t < 0.2 else np.nan,
            )
        )
        if vid == 1:
            rows.append(
                dict(
                    time_s=t,
                    vehicle=0,
                    p_m=99.0,
                    p_ref_m=0.0,
                    v_mps=99.0,
                    v_ref_mps=0.0,
                    spacing_m=np.nan,
                    solver_status=rows[-1]["solver_status"],
                    solve_time_s=rows[-1]["solve_time_s"],
                )
            )
    return pd.DataFrame(rows)


def test_metrics_by_hand():
    m = run_metrics(_log(), Limits(d_min_m=15.0, d_max_m=30.0))
    # |p - p*|: 0, 0, 0.5, 0.5, 1, 8  -> CAE 10, MAE 8
    assert m["CAE_p"] == pytest.approx(10.0)
    assert m["MAE_p"] == pytest.approx(8.0)
    # |v - v*|: 0, 0, 0.2, 0.3, 0.5, 0 -> CAE 1.0, MAE 0.5
    assert m["CAE_v"] == pytest.approx(1.0)
    assert m["MAE_v"] == pytest.approx(0.5)
    assert m["min_spacing_m"] == 13.0
    assert m["spacing_violations"] == 1
    assert m["solver_failures"] == 0
    assert m["solve_time_median_s"] == pytest.approx(0.0015)


def test_gap_matches_the_paper():
    assert gap(475.5, 62.2) == pytest.approx(86.92, abs=0.01)  # Table 1, S1 affine, CAE_p
    assert gap(68.7, 62.2) == pytest.approx(9.46, abs=0.01)  # paper prints 9.44 (rounding)
    assert gap(62.2, 62.2) == 0.0
    assert np.isnan(gap(0.0, 1.0))
