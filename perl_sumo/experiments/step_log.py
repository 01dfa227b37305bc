"""One platoon's step log: preallocated arrays written while it runs, then one table with a row
per vehicle (0 = leader, 1..I followers) and logged time, joinable with SUMO's FCD by
(``sumo_time_s``, ``vehicle_id``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np
import pandas as pd

from perl_sumo.control.mpc import MPCStep
from perl_sumo.platoon.state import PlatoonState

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
ROWS = ("p", "v", "a", "p_ref", "v_ref", "a_ref", "spacing", "u_mpc", "u_cmd", "u_applied")
"""The rows of one logged time's block, in order (then ``a_demanded``)."""
TIME_DECIMALS = 9
"""SUMO time stamps are rounded to this many decimals [s] (SUMO's steps are whole ms)."""


class LoggedReference(Protocol):
    """What the log needs of a platoon's reference: its values at the logged times."""

    def logged(self, leader: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The leader's reference (T, 3) and the followers' stacked references (T, 3I) for
        the logged leader states ``leader`` (T, 3)."""
        ...


class StepLog:
    """The step log of one platoon of ``n`` followers for ``steps`` steps (t_0..t_K).

    One preallocated block per logged time holds the state, its reference rows and the
    commands adjacent (:data:`ROWS`), so a step writes them in a few slices; :attr:`log` has a
    (K+1, I+1) view of each row (leader in column 0). The state measured at t_k and the
    commands computed from it are written as the loop runs; references and spacings follow
    from the logged states and are written once, by :meth:`derive`.
    """

    def __init__(self, steps: int, n: int):
        self.n = n
        self.block = np.full((steps + 1, len(ROWS) + 1, n + 1), np.nan)
        self.log = {key: self.block[:, i] for i, key in enumerate((*ROWS, "a_demanded"))}
        """(K+1, I+1) views of :attr:`block`'s rows, keyed as :data:`COLUMNS` plus
        ``a_demanded`` (the followers' accelerations before the limits)."""
        self.limited = np.zeros((steps + 1, n), dtype=bool)
        """Where a follower's vehicle limit bound over the step that ended at t_k."""
        self.solver = {
            "solver_status": np.full(steps + 1, "", dtype=object),
            "solve_time_s": np.full(steps + 1, np.nan),
            "qp_time_s": np.full(steps + 1, np.nan),
            "qp_iterations": np.zeros(steps + 1, dtype=int),
        }
        """Per step: the MPC's status, solve and QP times [s] and iterations."""
        self.lanes: list[list[str]] = [[] for _ in range(steps + 1)]
        """The vehicles' lanes at each logged time (empty: none known)."""
        self.logged = 0
        """The times logged so far (a prefix of the block's rows)."""

    def state(self, k: int, state: PlatoonState, lanes: Sequence[str]) -> None:
        """The measured ``state`` at t_k and the vehicles' ``lanes`` (leader first)."""
        if lanes:
            self.lanes[k] = list(lanes)
        rows = self.block[k]  # p, v, a, p_ref, v_ref, a_ref, spacing, ...: leader in column 0
        rows[:3, 0] = state.leader
        rows[0, 1:], rows[1, 1:], rows[2, 1:] = state.p, state.v, state.a
        self.logged = k + 1

    def commands(self, k: int, step: MPCStep, u_cmd: np.ndarray, u_applied: np.ndarray) -> None:
        """The commands computed from the state at t_k [m/s] and the MPC's solver figures."""
        rows = self.block[k]
        rows[7, 1:], rows[8, 1:], rows[9, 1:] = step.u, u_cmd, u_applied
        solver = self.solver
        solver["solver_status"][k], solver["solve_time_s"][k] = step.status, step.solve_time_s
        solver["qp_time_s"][k], solver["qp_iterations"][k] = step.qp_time_s, step.iterations

    def limits(self, k: int, a_demanded: np.ndarray, limited: np.ndarray) -> None:
        """The accelerations asked for [m/s^2] and where a limit bound, over the step to t_k."""
        self.log["a_demanded"][k, 1:] = a_demanded
        self.limited[k] = limited

    def derive(self, reference: LoggedReference) -> None:
        """Fill the logged times' reference rows (``reference.logged``, from the logged leader
        states) and spacings ``p_{i-1} - p_i`` (:attr:`PlatoonState.spacing`, the leader's
        position in column 0): the arithmetic of each step's, for all steps at once."""
        block, n = self.block[: self.logged], self.n
        lead_ref, x_ref = reference.logged(block[:, :3, 0])
        block[:, 3:6, 0] = lead_ref
        block[:, 3:6, 1:] = x_ref.reshape(-1, 3, n)
        np.subtract(block[:, 0, :-1], block[:, 0, 1:], out=block[:, 6, 1:])

    def table(
        self,
        rows: int,
        dt: float,
        per_follower: Mapping[str, np.ndarray],
        ids: Sequence[str],
        t0_sumo_s: float,
        road_offset_m: float,
    ) -> pd.DataFrame:
        """The first ``rows`` logged times as a DataFrame.

        ``per_follower`` (K+1, I) arrays beside :attr:`limited` (a link's losses and fallback)
        get a leader column of 0 / False; ``ids`` are the vehicles' ids (leader first; empty:
        ``leader``, ``f1``..); ``t0_sumo_s`` is the simulator's time of t_0 [s] and
        ``road_offset_m`` the offset of the road position from ``p`` [m].
        """
        n, log = self.n, self.log
        t = np.arange(rows) * dt
        frame = {"time_s": np.repeat(t, n + 1), "vehicle": np.tile(np.arange(n + 1), rows)}
        for key, name in COLUMNS.items():
            frame[name] = log[key][:rows].ravel()
        frame["residual_mps"] = frame["u_cmd_mps"] - frame["u_mpc_mps"]
        for name, values in self.solver.items():
            frame[name] = np.repeat(values[:rows], n + 1)
        frame["a_demanded_mps2"] = log["a_demanded"][:rows].ravel()
        for key, values in {"limited": self.limited, **per_follower}.items():
            full = np.zeros((rows, n + 1), dtype=values.dtype)  # the leader's column: 0 / False
            full[:, 1:] = values[:rows]
            frame[key] = full.ravel()
        names = list(ids) or ["leader", *(f"f{i}" for i in range(1, n + 1))]
        frame["sumo_time_s"] = np.repeat(np.round(t + t0_sumo_s, TIME_DECIMALS), n + 1)
        frame["vehicle_id"] = np.tile(np.array(names, dtype=object), rows)
        lanes = [row or [""] * (n + 1) for row in self.lanes[:rows]]
        frame["lane"] = np.array([lane for row in lanes for lane in row], dtype=object)
        frame["edge"] = np.array([lane.rpartition("_")[0] for lane in frame["lane"]], dtype=object)
        frame["road_pos_m"] = frame["p_m"] + road_offset_m
        return pd.DataFrame(frame)
