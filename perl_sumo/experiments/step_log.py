"""The step log of one run as a table: the loop's preallocated arrays -> one row per vehicle
(0 = leader, 1..I followers) and logged time t_0..t_K, joinable with SUMO's FCD by
(``sumo_time_s``, ``vehicle_id``)."""

from __future__ import annotations

import numpy as np
import pandas as pd

COLUMNS = {
    "p_ref": "p_ref_m",
    "v_ref": "v_ref_mps",
    "a_ref": "a_ref_mps2",
    "p": "p_m",
    "v": "v_mps",
    "a": "a_mps2",
    "spacing": "spacing_m",
    "u_mpc": "u_mpc_mps",
    "u_cmd": "u_cmd_mps",
    "u_applied": "u_applied_mps",
}
"""The loop's per-vehicle arrays and their step-log column names (units in the names)."""


def step_table(
    rows: int,
    n: int,
    dt: float,
    log: dict[str, np.ndarray],
    solver: dict[str, np.ndarray],
    per_follower: dict[str, np.ndarray],
    lane_log: list,
    plant: object,
) -> pd.DataFrame:
    """The first ``rows`` logged times of a run as a DataFrame.

    ``log`` holds (K+1, I+1) arrays (leader first) keyed as :data:`COLUMNS` plus
    ``a_demanded``; ``solver`` per-step arrays (K+1,) repeated for every vehicle;
    ``per_follower`` (K+1, I) arrays whose leader column is 0 / False; ``lane_log`` one list of
    lane ids per logged time (empty: none known). The plant's ``ids``, ``t0_sumo_s`` and
    ``road_offset_m`` give the SUMO ids, time and along-road position where it has them.
    """
    t = np.arange(rows) * dt
    frame = {"time_s": np.repeat(t, n + 1), "vehicle": np.tile(np.arange(n + 1), rows)}
    for key, name in COLUMNS.items():
        frame[name] = log[key][:rows].ravel()
    frame["residual_mps"] = frame["u_cmd_mps"] - frame["u_mpc_mps"]
    for name, values in solver.items():
        frame[name] = np.repeat(values[:rows], n + 1)
    frame["a_demanded_mps2"] = log["a_demanded"][:rows].ravel()
    for key, values in per_follower.items():
        full = np.zeros((rows, n + 1), dtype=values.dtype)  # the leader's column: 0 / False
        full[:, 1:] = values[:rows]
        frame[key] = full.ravel()
    ids = list(getattr(plant, "ids", None) or ["leader", *(f"f{i}" for i in range(1, n + 1))])
    frame["sumo_time_s"] = np.repeat(np.round(t + getattr(plant, "t0_sumo_s", 0.0), 9), n + 1)
    frame["vehicle_id"] = np.tile(np.array(ids, dtype=object), rows)
    lanes = [row or [""] * (n + 1) for row in lane_log[:rows]]
    frame["lane"] = np.array([lane for row in lanes for lane in row], dtype=object)
    frame["edge"] = np.array([lane.rpartition("_")[0] for lane in frame["lane"]], dtype=object)
    frame["road_pos_m"] = frame["p_m"] + getattr(plant, "road_offset_m", 0.0)
    return pd.DataFrame(frame)
