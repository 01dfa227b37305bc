"""The penetration study's numbers against hand values: platoon positions, the air-drag energy,
the 95% confidence interval, and the share table's reference point."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from perl_sumo.analysis.penetration import (
    GRAVITY_MPS2,
    DragModel,
    ci95,
    platoon_positions,
    section_flow,
    share_table,
)


def test_platoon_positions_rank_members_front_first_and_leave_others_out():
    steps = pd.DataFrame(
        {
            "time_s": [0.0] * 5 + [0.1],
            "vehicle_id": ["a", "b", "c", "d", "e", "a"],
            "platoon_id": ["P", "P", "P", "", "Q", "P"],
            "role": ["leader", "follower", "follower", "free", "leader", "leader"],
            "p_m": [100.0, 60.0, 80.0, 10.0, 5.0, 101.0],
        }
    )
    # b is behind c (60 < 80); d is free; e leads a platoon of one; a alone at 0.1 s
    assert platoon_positions(steps).tolist() == [0, 2, 1, -1, -1, -1]


def test_default_drag_reductions_are_the_measured_ones_at_20_m():
    # Zabat et al. 1995 (PATH) at 20 m spacing: 0, 2, 6, 7 % for the first to fourth car
    assert DragModel().reduction(np.array([-1, 0, 1, 2, 3, 9])).tolist() == pytest.approx(
        [0.0, 0.0, 0.02, 0.06, 0.07, 0.07]
    )


def test_drag_reduction_by_position():
    drag = DragModel(leader_reduction=0.1, follower_reductions=(0.3, 0.4))
    assert drag.reduction(np.array([-1, 0, 1, 2, 5])).tolist() == [0.0, 0.1, 0.3, 0.4, 0.4]


def test_energy_at_constant_speed_is_rolling_plus_air_drag():
    drag = DragModel()
    v = np.full(10, 20.0)
    a = np.zeros(10)
    rolling = drag.mass_kg * GRAVITY_MPS2 * drag.rolling_resistance * 20.0
    air = 0.5 * 1.2 * 0.35 * 2.6 * 20.0**3  # SUMO's Energy model's c_d and A
    alone = drag.energy_j(v, a, np.zeros(10), 0.1)
    assert alone == pytest.approx((rolling + air) * 1.0)
    follower = drag.energy_j(v, a, np.full(10, 0.3), 0.1)
    assert alone - follower == pytest.approx(0.3 * air * 1.0)
    # braking recovers nothing: a hard deceleration costs 0, not a negative energy
    assert drag.energy_j(v, np.full(10, -5.0), np.zeros(10), 0.1) == 0.0


@pytest.mark.parametrize("bad", [{"follower_reductions": ()}, {"leader_reduction": 1.0}])
def test_drag_model_refuses_bad_factors(bad):
    with pytest.raises(ValueError, match="DragModel"):
        DragModel(**bad)


def test_ci95_by_hand():
    mean, half, n = ci95([1.0, 2.0, 3.0, math.nan])
    # t(0.975, 2) = 4.302653; sd 1; n 3
    assert (mean, n) == (2.0, 3) and half == pytest.approx(4.302653 / math.sqrt(3), rel=1e-6)
    assert math.isnan(ci95([5.0])[1]) and ci95([])[2] == 0


def test_section_flow_is_the_named_edges():
    traffic = {
        "edges": [{"edge": "b", "flow_veh_per_h": 900.0}, {"edge": "a", "flow_veh_per_h": 1.0}]
    }
    assert section_flow(traffic, "b") == 900.0 and math.isnan(section_flow(traffic, "z"))


def test_the_reference_run_is_every_controllers_share_0_point():
    base = {"scenario": "s", "demand": 1.0, "error": "affine", "status": "ok"}
    kpis = dict.fromkeys(
        (
            "time_loss_s_per_km",
            "mean_speed_mps",
            "section_flow_veh_per_h",
            "co2_g_per_km",
            "energy_kj_per_km",
            "drag_saving_pct",
            "platoon_time_share",
            "collisions",
            "near_miss_steps",
        ),
        0.0,
    )
    rows = pd.DataFrame(
        [
            base
            | kpis
            | {
                "controller": "reference",
                "share": 0.0,
                "seed": 0,
                "platoons_formed": 0,
                "time_loss_s_per_km": 100.0,
            },
            base
            | kpis
            | {
                "controller": "reference",
                "share": 0.0,
                "seed": 1,
                "platoons_formed": 0,
                "time_loss_s_per_km": 110.0,
            },
            base
            | kpis
            | {
                "controller": "mpc",
                "share": 0.5,
                "seed": 0,
                "platoons_formed": 3,
                "time_loss_s_per_km": 90.0,
            },
            base
            | kpis
            | {
                "controller": "mpc",
                "share": 0.5,
                "seed": 1,
                "platoons_formed": 0,
                "time_loss_s_per_km": 96.0,
                "status": "collision",
            },
            base
            | kpis
            | {
                "controller": "sumo:acc",
                "share": 0.5,
                "seed": 0,
                "platoons_formed": 0,
                "time_loss_s_per_km": 99.0,
            },
        ]
    )
    table = share_table(rows).set_index(["controller", "share"])
    assert table.loc[("mpc", 0.0), "time_loss_s_per_km"] == 105.0
    assert table.loc[("sumo:acc", 0.0), "time_loss_s_per_km"] == 105.0
    mpc = table.loc[("mpc", 0.5)]
    # a collision run is counted and its KPIs kept
    assert (mpc["runs"], mpc["collision_runs"], mpc["formed_runs"], mpc["n"]) == (2, 1, 1, 2)
    assert mpc["time_loss_s_per_km"] == 93.0
    assert mpc["time_loss_s_per_km_ci"] == pytest.approx(
        12.706205 * 3.0, rel=1e-6
    )  # sd 3 sqrt(2), n 2
    # paired with the same seed's reference: 90 - 100 and 96 - 110 -> -10, -14: mean -12, sd
    # 2 sqrt(2), n 2; the share-0 row pairs the reference with itself (0)
    assert (mpc["n_vs_ref"], mpc["time_loss_s_per_km_vs_ref"]) == (2, -12.0)
    assert mpc["time_loss_s_per_km_vs_ref_ci"] == pytest.approx(12.706205 * 2.0, rel=1e-6)
    acc = table.loc[("sumo:acc", 0.5)]
    assert (acc["n_vs_ref"], acc["time_loss_s_per_km_vs_ref"]) == (1, -1.0)
    assert math.isnan(acc["time_loss_s_per_km_vs_ref_ci"])


def test_run_row_reads_the_measurement_window(tmp_path):
    from perl_sumo.analysis.penetration import run_row

    record = {
        "scenario": "s",
        "controller": "mpc+q",
        "error": "affine",
        "seed": 3,
        "status": "ok",
        "params": {"sumo.demand_scale": 0.7, "sumo.cavs.share": 0.25},
        "config": {"scenario": {"sumo": {"kpi_edges": ["a", "b"]}}},
        "traffic": {
            # tripinfo's arrivals over the whole run: not what the study reads
            "all": {"vehicles": 9, "mean_travel_time_s": 1.0, "co2_g": 1.0, "distance_km": 1.0},
            "window": {
                "time_loss_s": 300.0,
                "distance_km": 120.0,
                "mean_speed_mps": 25.0,
                "co2_g": 24000.0,
            },
            "edges": [{"edge": "b", "flow_veh_per_h": 1800.0}],
        },
        "metrics": {"platoons_formed": 2, "collisions": 0},
    }
    row = run_row(tmp_path, record)
    assert row["time_loss_s_per_km"] == 2.5  # 300 s over 120 vehicle-km
    assert row["co2_g_per_km"] == 200.0 and row["mean_speed_mps"] == 25.0
    assert row["section_flow_veh_per_h"] == 1800.0  # the last kpi edge
    assert (row["demand"], row["share"], row["seed"]) == (0.7, 0.25, 3)
    old = run_row(tmp_path, record | {"traffic": {"all": record["traffic"]["all"]}})
    assert math.isnan(old["time_loss_s_per_km"]) and math.isnan(old["co2_g_per_km"])
