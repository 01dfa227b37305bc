"""The penetration study's figures: each KPI against the CAV share with 95% confidence intervals,
the platoons over time (count and size distribution), and a time-space diagram coloured by
platoon. Pure functions of a study's tables (:mod:`perl_sumo.analysis.penetration`), step logs
and SUMO's FCD on the road (:func:`perl_sumo.analysis.fcd.fcd_on_road`)."""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.collections import LineCollection

from perl_sumo.analysis.penetration import KPIS, platoon_positions
from perl_sumo.analysis.plot_style import controller_label

DEMAND_STYLES = ("--", "-", ":", "-.")
"""Line styles of the demand levels, lowest first."""
BACKGROUND_GREY = "0.75"
FREE_CAV = "0.2"
"""Colours of the background vehicles and of CAVs not in a platoon."""


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def kpis_against_share(table: pd.DataFrame, scenario: str, path: Path) -> Path:
    """One panel per KPI of :data:`KPIS`: mean over seeds against the share, the 95% CI as error
    bars, a colour per controller and a line style per demand level (``table``:
    :func:`~perl_sumo.analysis.penetration.share_table`)."""
    rows = table[table["scenario"] == scenario]
    kpis = list(KPIS)
    ncol = 4
    nrow = -(-len(kpis) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow), squeeze=False)
    demands = sorted(rows["demand"].unique())
    controllers = list(dict.fromkeys(rows["controller"]))
    for ax, kpi in zip(axes.flat, kpis, strict=False):
        for i, ctrl in enumerate(controllers):
            for j, demand in enumerate(demands):
                part = rows[(rows["controller"] == ctrl) & (rows["demand"] == demand)]
                part = part.sort_values("share")
                ax.errorbar(
                    part["share"],
                    part[kpi],
                    yerr=part[f"{kpi}_ci"].fillna(0.0),
                    color=f"C{i}",
                    linestyle=DEMAND_STYLES[j % len(DEMAND_STYLES)],
                    marker="o",
                    markersize=3,
                    capsize=2,
                    label=f"{controller_label(ctrl)}, demand x{demand:g}",
                )
        ax.set_title(KPIS[kpi], fontsize=9)
        ax.set_xlabel("CAV share")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(kpis) :]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower right", fontsize=7, ncol=2)
    fig.suptitle(f"{scenario}: KPIs against the CAV share (mean, 95% CI over seeds)")
    fig.tight_layout(rect=(0, 0.06, 1, 0.96))
    return _save(fig, path)


def platoon_sizes(steps: pd.DataFrame) -> pd.DataFrame:
    """Per step: the platoons (two or more members), and the CAVs in platoons of each size."""
    member = steps[platoon_positions(steps) >= 0]
    sizes = member.groupby(["time_s", "platoon_id"]).size().rename("size").reset_index()
    return sizes


def platoons_over_time(logs: Mapping[float, pd.DataFrame], title: str, path: Path) -> Path:
    """Left: the number of platoons over time, one line per share (``logs``: share -> step
    log). Right: the size distribution, the share of platoon-steps of each size."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4))
    width = 0.8 / max(len(logs), 1)
    for i, (share, steps) in enumerate(sorted(logs.items())):
        sizes = platoon_sizes(steps)
        times = np.unique(steps["time_s"])
        count = sizes.groupby("time_s").size().reindex(times, fill_value=0)
        left.plot(count.index, count.to_numpy(), color=f"C{i}", lw=1, label=f"share {share:g}")
        if len(sizes):
            dist = sizes["size"].value_counts(normalize=True).sort_index()
            right.bar(
                dist.index + (i - len(logs) / 2 + 0.5) * width,
                dist.to_numpy(),
                width=width,
                color=f"C{i}",
                label=f"share {share:g}",
            )
    left.set_xlabel("SUMO time [s]")
    left.set_ylabel("platoons (2 or more vehicles)")
    right.set_xlabel("platoon size (vehicles, leader counted)")
    right.set_ylabel("share of platoon-steps")
    for ax in (left, right):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def platoon_color(platoon_id: str) -> str:
    """A platoon's colour (the same id, the same colour, in every figure)."""
    return f"C{zlib.crc32(platoon_id.encode()) % 10}"


def _segments(frame: pd.DataFrame, x: str = "sumo_time_s", y: str = "road_pos_m") -> list:
    """Each vehicle's polyline, broken where it leaves the road or skips a step."""
    out = []
    for _, car in frame.groupby("vehicle_id", observed=True, sort=False):
        car = car.sort_values(x)
        t, p = car[x].to_numpy(float), car[y].to_numpy(float)
        if len(t) < 2:
            continue
        cut = np.flatnonzero(np.diff(t) > 1.5 * np.median(np.diff(t))) + 1
        for tt, pp in zip(np.split(t, cut), np.split(p, cut), strict=True):
            if len(tt) > 1:
                out.append(np.column_stack([tt, pp]))
    return out


def time_space_by_platoon(fcd: pd.DataFrame, steps: pd.DataFrame, title: str, path: Path) -> Path:
    """Road position against SUMO time: the background vehicles of the FCD on the road
    (:func:`~perl_sumo.analysis.fcd.fcd_on_road`'s frame) in grey, the CAVs coloured by the
    platoon they are in at each step (:func:`platoon_color`), dark grey while free, joining or
    leaving (``steps``: the CAV step log; its ``time_s`` is SUMO time)."""
    fig, ax = plt.subplots(figsize=(12, 6))
    cav_ids = set(steps["vehicle_id"])
    vid = fcd["vehicle_id"].astype(str)
    background = fcd[~vid.isin(cav_ids)]
    ax.add_collection(LineCollection(_segments(background), colors=BACKGROUND_GREY, linewidths=0.4))
    cavs = fcd[vid.isin(cav_ids)].assign(vehicle_id=lambda f: f["vehicle_id"].astype(str))
    keyed = steps.assign(position=platoon_positions(steps))[
        ["time_s", "vehicle_id", "platoon_id", "position"]
    ]
    cavs = cavs.assign(time_s=cavs["sumo_time_s"].round(6))
    keyed = keyed.assign(time_s=keyed["time_s"].round(6))
    cavs = cavs.merge(keyed, on=["time_s", "vehicle_id"], how="left")
    free = cavs["position"].fillna(-1) < 0
    cavs = cavs.assign(group=np.where(free, "", cavs["platoon_id"].fillna("")))
    ax.add_collection(
        LineCollection(_segments(cavs[free]), colors=FREE_CAV, linewidths=0.6, label="free CAV")
    )
    in_platoon = cavs[~free]
    for pid, part in in_platoon.groupby("group", sort=False):
        key = part.assign(vehicle_id=part["vehicle_id"] + "@" + str(pid))
        ax.add_collection(
            LineCollection(_segments(key), colors=platoon_color(str(pid)), linewidths=1.4)
        )
    ax.plot([], [], color="C0", lw=1.4, label="CAV in a platoon (a colour per platoon)")
    ax.plot([], [], color=BACKGROUND_GREY, lw=0.6, label="background vehicle")
    ax.autoscale()
    ax.set_xlabel("SUMO time [s]")
    ax.set_ylabel("road position along the route [m]")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)
