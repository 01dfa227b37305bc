"""The platoon seen from its leader: the road time-space diagram's zoom on a long road, where the
platoon's lines would merge into one band, with the vehicles that cut in.

Positions are relative to the leader at the same SUMO time (``road_pos_m`` minus the leader's):
the leader on 0, follower i near ``-i x spacing``. A background vehicle (an FCD record on the
road, :func:`perl_sumo.analysis.fcd.fcd_on_road`) *cuts in* ahead of follower i when it is in
follower i's lane, ahead of it and behind its predecessor, at a time of the step log: each
(vehicle, follower) pair is marked once, where it first happened.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd

from perl_sumo.analysis.plot_style import vehicle_color, vehicle_label

TIME_DECIMALS = 6
"""SUMO times are matched after rounding to this many decimals [s] (SUMO's steps are whole ms)."""
MARGIN_M = 25.0
"""The zoom shows this much road ahead of the leader and behind the last follower [m]."""


def _timed(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.assign(t=frame["sumo_time_s"].round(TIME_DECIMALS))


def relative(frame: pd.DataFrame, steps: pd.DataFrame) -> pd.DataFrame:
    """``frame`` (``sumo_time_s``, ``road_pos_m``) at the step log's times, with ``rel_m``, its
    position relative to the leader (vehicle 0 of ``steps``) at the same time [m]."""
    lead = _timed(steps[steps["vehicle"] == 0])[["t", "road_pos_m"]]
    lead = lead.rename(columns={"road_pos_m": "lead_m"})
    out = _timed(frame).merge(lead, on="t", how="inner")
    return out.assign(rel_m=out["road_pos_m"] - out["lead_m"]).drop(columns=["t", "lead_m"])


def cut_ins(steps: pd.DataFrame, others: pd.DataFrame | None) -> pd.DataFrame:
    """The cut-ins of the background vehicles ``others`` (FCD records on the road, with
    ``lane``) into the platoon of ``steps``: one row per (``vehicle_id``, ``follower``), its
    first ``sumo_time_s`` and ``rel_m`` (module docstring); empty without background."""
    columns = ["vehicle_id", "follower", "sumo_time_s", "rel_m"]
    if others is None or not len(others) or "lane" not in steps:
        return pd.DataFrame(columns=columns)
    platoon = _timed(steps)[["t", "vehicle", "lane", "road_pos_m"]]
    ahead = platoon.assign(vehicle=platoon["vehicle"] + 1).rename(
        columns={"road_pos_m": "ahead_m"}
    )[["t", "vehicle", "ahead_m"]]
    followers = platoon[platoon["vehicle"] >= 1].merge(ahead, on=["t", "vehicle"])
    followers = followers.rename(columns={"road_pos_m": "own_m", "vehicle": "follower"})
    near = _timed(others).merge(followers, on=["t", "lane"])
    inside = near[(near["road_pos_m"] > near["own_m"]) & (near["road_pos_m"] < near["ahead_m"])]
    if not len(inside):
        return pd.DataFrame(columns=columns)
    first = inside.sort_values("t", kind="stable").groupby(["vehicle_id", "follower"]).head(1)
    rel = relative(first, steps)
    return rel[columns].reset_index(drop=True)


def draw_zoom(
    ax: plt.Axes, steps: pd.DataFrame, ids: list[str], others: pd.DataFrame | None
) -> int:
    """The platoon relative to its leader on ``ax``, the background vehicles near it in grey and
    each cut-in marked (x); returns the number of cut-ins."""
    rel = relative(steps, steps)
    lo = float(rel["rel_m"].min()) - MARGIN_M
    hi = float(rel["rel_m"].max()) + MARGIN_M
    if others is not None and len(others):
        near = relative(others, steps)
        near = near[(near["rel_m"] >= lo) & (near["rel_m"] <= hi)]
        for k, (_, car) in enumerate(near.groupby("vehicle_id", sort=False)):
            label = "background vehicle" if k == 0 else "_"
            ax.plot(car["sumo_time_s"], car["rel_m"], color="0.6", lw=0.6, label=label, zorder=2)
    for vid in ids:
        car = rel[rel["vehicle_id"] == vid]
        k = int(car["vehicle"].iloc[0])
        ax.plot(
            car["sumo_time_s"],
            car["rel_m"],
            color=vehicle_color(k),
            lw=1.3,
            label=vehicle_label(k, vid),
            zorder=3,
        )
    cuts = cut_ins(steps, others)
    if len(cuts):
        ax.plot(
            cuts["sumo_time_s"],
            cuts["rel_m"],
            "kx",
            ms=7,
            mew=1.5,
            label=f"cut-in ({len(cuts)})",
            zorder=4,
        )
    ax.set_ylim(lo, hi)
    return len(cuts)


def zoom_ticks(ax: plt.Axes) -> None:
    """Whole metres on the zoom's axis."""
    ax.yaxis.set_major_formatter(plt.FuncFormatter(lambda y, _: f"{y:.0f}"))
    ax.axhline(0.0, color="k", lw=0.5, ls=":", zorder=1)
