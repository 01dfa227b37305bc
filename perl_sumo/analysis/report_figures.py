"""Figures of ``perl-sumo report``, drawn from saved step logs only (never from a simulation).

Per test (scenario, error [, parameters]): the time-space diagram (one panel per controller),
the velocity and spacing errors over time per vehicle, and the spacing-error amplification along
the platoon (string stability); for SUMO runs the time-space diagram in road position with the
background traffic of the FCD output and the road's marks (:func:`road_time_space`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.transforms as mtransforms
import numpy as np
import pandas as pd
from matplotlib.collections import LineCollection
from matplotlib.ticker import MaxNLocator

from perl_sumo import io
from perl_sumo.analysis import figures, safety
from perl_sumo.analysis.fcd import fcd_on_road, run_fcd
from perl_sumo.analysis.lights import Signal, redefined_lights, route_signals
from perl_sumo.analysis.platoon_zoom import draw_zoom, zoom_ticks
from perl_sumo.analysis.plot_style import (
    controller_label,
    legend_everywhere,
    time_axis,
    vehicle_color,
    vehicle_label,
)
from perl_sumo.analysis.road import Road, RunFiles, leader_edges, run_files, run_road
from perl_sumo.analysis.signal_states import RecordedSignal, recorded_signals

GAP_FACTOR = 1.5
"""Consecutive FCD records of a vehicle further apart than this many periods are not joined
in the road figure (the vehicle left the recorded area) [-]."""
TIME_TOL_S = 1e-9
"""Rounding allowed in FCD time stamps [s]."""


def _save(fig: plt.Figure, path: Path) -> None:
    io.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)


def time_space(logs: Mapping[str, pd.DataFrame], title: str, path: Path) -> Path:
    """Trajectories over references per controller (top) and p - p* (bottom); one panel per
    controller (:func:`perl_sumo.analysis.figures.time_space`)."""
    figures.time_space(dict(logs), title, path)
    return path


def errors_over_time(logs: Mapping[str, pd.DataFrame], title: str, path: Path) -> Path:
    """:func:`errors_over_time_figure` into the PNG file ``path``."""
    _save(errors_over_time_figure(logs, title), path)
    return path


def errors_over_time_figure(logs: Mapping[str, pd.DataFrame], title: str) -> plt.Figure:
    """Velocity error v - v* [m/s] (top) and spacing error s - s* [m] (bottom) against time,
    one line per follower, one column per controller."""
    fig, axes = plt.subplots(
        2, len(logs), figsize=(4 * len(logs), 6.0), sharex=True, sharey="row", squeeze=False
    )
    for j, (ctrl, steps) in enumerate(logs.items()):
        top, bottom = axes[0, j], axes[1, j]
        t_col, t_label = time_axis(steps)
        spacing_error = safety.spacing_error_m(steps)
        lead = steps[steps["vehicle"] == 0]
        times = pd.Series(lead[t_col].to_numpy(), index=lead["time_s"].to_numpy())
        for vid, veh in steps[steps["vehicle"] >= 1].groupby("vehicle"):
            color, label = vehicle_color(vid), vehicle_label(vid)
            error = veh["v_mps"] - veh["v_ref_mps"]
            top.plot(veh[t_col], error, color=color, lw=1.0, label=label)
            t = times.reindex(spacing_error.index).to_numpy()
            bottom.plot(t, spacing_error[vid].to_numpy(), color=color, lw=1.0, label=label)
        for ax in (top, bottom):
            ax.axhline(0.0, color="k", lw=0.6, ls="--")
        top.set_title(controller_label(ctrl))
        bottom.set_xlabel(t_label)
    axes[0, 0].set_ylabel("velocity error v - v* [m/s]")
    axes[1, 0].set_ylabel("spacing error s - s* [m]")
    legend_everywhere(fig, fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def spacing_amplification(max_errors: Mapping[str, pd.DataFrame], title: str, path: Path) -> Path:
    """max_t |s_i - s*_i| against follower index i, one line per controller (mean over seeds,
    bars: min to max over seeds, said on the axis). ``max_errors[ctrl]``: one row per seed,
    columns 1..I. A line that rises along the platoon is string-unstable."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for ctrl, frame in max_errors.items():
        idx = np.asarray(frame.columns, float)
        mean = frame.mean(axis=0).to_numpy()
        lo, hi = frame.min(axis=0).to_numpy(), frame.max(axis=0).to_numpy()
        ax.errorbar(
            idx,
            mean,
            yerr=np.vstack([mean - lo, hi - mean]),
            marker="o",
            lw=1.2,
            capsize=3,
            label=f"{controller_label(ctrl)} ({len(frame)} seed{'s' if len(frame) > 1 else ''})",
        )
    ax.set_xlabel("follower index i")
    ax.set_ylabel("max |spacing error| [m]\n(mean over seeds; bars: min to max)")
    ax.set_ylim(bottom=0.0)
    locator = ax.xaxis.get_major_locator()  # the axis's AutoLocator, whole followers only
    if isinstance(locator, MaxNLocator):
        locator.set_params(integer=True)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    _save(fig, path)
    return path


MARK_COLORS = {
    "on-ramp": "tab:green",
    "off-ramp": "tab:purple",
    "lane drop": "tab:orange",
    "lane gain": "tab:cyan",
    "speed limit": "tab:brown",
    "traffic light": "tab:red",
}
"""Line colour of each kind of road mark."""

NOT_RECORDED = "background traffic not recorded (fcd: all records it)"
"""Title note of a road time-space diagram whose FCD output holds only the platoon."""


def _background_segments(frame: pd.DataFrame) -> np.ndarray:
    """(N, 2, 2) segments joining each vehicle's consecutive records (no gap longer than 1.5
    times the FCD's period)."""
    if len(frame) < 2:
        return np.zeros((0, 2, 2))
    f = frame.sort_values(["vehicle_id", "sumo_time_s"], kind="stable")
    t, y = f["sumo_time_s"].to_numpy(float), f["road_pos_m"].to_numpy(float)
    ids = f["vehicle_id"].astype(str).to_numpy()
    dt = np.diff(t)
    period = np.median(dt[dt > 0]) if (dt > 0).any() else 0.0
    keep = (ids[1:] == ids[:-1]) & (dt > 0) & (dt <= GAP_FACTOR * period + TIME_TOL_S)
    return np.stack([np.c_[t[:-1], y[:-1]], np.c_[t[1:], y[1:]]], axis=1)[keep]


def _draw_marks(ax: plt.Axes, road: Road, lo: float, hi: float, labels: bool = True) -> None:
    """The marks within [lo, hi] as horizontal lines; with ``labels``, their labels outside the
    panel on its right (never over the data), joined where they would overlap."""
    shown = [m for m in road.marks if lo <= m.road_pos_m <= hi]
    groups: list[list] = []
    for m in shown:
        if groups and m.road_pos_m - groups[-1][0].road_pos_m < 0.025 * (hi - lo):
            groups[-1].append(m)
        else:
            groups.append([m])
    trans = mtransforms.blended_transform_factory(ax.transAxes, ax.transData)
    for group in groups:
        for m in group:
            ax.axhline(m.road_pos_m, color=MARK_COLORS[m.kind], lw=0.9, ls="--", zorder=1)
        if not labels:
            continue
        ax.text(
            1.01,
            group[0].road_pos_m,
            "\n".join(f"{m.kind} ({m.detail})" for m in group),
            transform=trans,
            ha="left",
            va="center",
            fontsize=6.5,
            color=MARK_COLORS[group[0].kind],
            clip_on=False,
        )


Lights = Signal | RecordedSignal
"""A signal drawn on its stop line: recorded in the run, or a fixed-time schedule (older runs)."""

STATE_COLORS = {"G": "tab:green", "g": "tab:green", "y": "gold", "Y": "gold", "u": "gold"}
"""Colour of a signal's state character (the others, red and off: red / grey)."""


def _draw_signals(ax: plt.Axes, signals: Sequence[Lights], t0: float, t1: float) -> None:
    """Each signal's state over [t0, t1] as a thick line on its stop line."""
    times = np.linspace(t0, t1, max(int((t1 - t0) / 0.1) + 1, 2))
    for signal in signals:
        states = signal.states(times)
        cuts = np.flatnonzero(states[1:] != states[:-1]) + 1
        for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(times) - 1], strict=True):
            color = STATE_COLORS.get(states[lo], "0.5" if states[lo] in "oO" else "tab:red")
            ax.hlines(signal.road_pos_m, times[lo], times[hi], colors=color, lw=3.0, zorder=3)


def road_time_space(
    logs: Mapping[str, pd.DataFrame],
    roads: Mapping[str, Road],
    background: Mapping[str, pd.DataFrame | None],
    title: str,
    path: Path,
    signals: Mapping[str, Sequence[Lights]] | None = None,
) -> Path:
    """:func:`road_time_space_figure` into the PNG file ``path``."""
    _save(road_time_space_figure(logs, roads, background, title, signals), path)
    return path


def road_time_space_figure(
    logs: Mapping[str, pd.DataFrame],
    roads: Mapping[str, Road],
    background: Mapping[str, pd.DataFrame | None],
    title: str,
    signals: Mapping[str, Sequence[Lights]] | None = None,
) -> plt.Figure:
    """Road position (:mod:`perl_sumo.analysis.road`) against SUMO time, one panel per
    controller: the background vehicles of ``background[ctrl]`` (FCD records on the road,
    :func:`perl_sumo.analysis.fcd.fcd_on_road`; ``None`` or no row: not recorded) as thin grey
    lines, the platoon of the step log ``logs[ctrl]`` coloured and labelled by SUMO id, the
    marks of ``roads[ctrl]`` as dashed horizontal lines and, on the stop lines of
    ``signals[ctrl]`` (as the run recorded them, :mod:`perl_sumo.analysis.signal_states`, or
    fixed-time schedules, :mod:`perl_sumo.analysis.lights`), the light's state over time
    (green, yellow, red), the marks' labels outside the last panel; below each, the
    platoon zoomed: positions relative to the leader, the background vehicles near it and the
    cut-ins marked (:mod:`perl_sumo.analysis.platoon_zoom`)."""
    signals = signals or {}
    fig, axes = plt.subplots(
        2,
        len(logs),
        figsize=(6.5 * len(logs) + 1.5, 9.5),
        sharey="row",
        squeeze=False,
        height_ratios=(3, 2),
    )
    panels, values = [], []
    for ctrl, steps in logs.items():
        ids = list(dict.fromkeys(steps.sort_values("vehicle", kind="stable")["vehicle_id"]))
        others = background.get(ctrl)
        if others is not None:
            others = others[~others["vehicle_id"].astype(str).isin(ids)]
            values.append(others["road_pos_m"].to_numpy(float))
        values.append(steps["road_pos_m"].to_numpy(float))
        panels.append((ctrl, steps, ids, others))
    every = np.concatenate(values)
    lo, hi = float(np.nanmin(every)), float(np.nanmax(every))
    pad = 0.03 * max(hi - lo, 1.0)
    lo, hi = lo - pad, hi + pad
    recorded = False
    last = len(panels) - 1
    for j, (ctrl, steps, ids, others) in enumerate(panels):
        ax, zoom = axes[0, j], axes[1, j]
        n_bg = 0 if others is None else others["vehicle_id"].nunique()
        if n_bg:
            recorded = True
            segments = _background_segments(others)
            lines = LineCollection(list(segments), colors="0.6", linewidths=0.5, zorder=2)
            ax.add_collection(lines)
        for vid in ids:
            car = steps[steps["vehicle_id"] == vid]
            k = int(car["vehicle"].iloc[0])
            label = vehicle_label(k, vid)
            ax.plot(
                car["sumo_time_s"], car["road_pos_m"], color=vehicle_color(k), lw=1.3, label=label
            )
        t0, t1 = float(steps["sumo_time_s"].min()), float(steps["sumo_time_s"].max())
        ax.set_xlim(t0, t1)
        _draw_marks(ax, roads[ctrl], lo, hi, labels=j == last)
        shown = [s for s in signals.get(ctrl, ()) if lo <= s.road_pos_m <= hi]
        _draw_signals(ax, shown, t0, t1)
        name = controller_label(ctrl)
        ax.set_title(f"{name}: {n_bg} background vehicles" if n_bg else name)
        ax.legend(fontsize=7, loc="upper left", framealpha=0.85)
        cuts = draw_zoom(zoom, steps, ids, others)
        zoom_ticks(zoom)
        zoom.set_xlim(t0, t1)
        zoom.set_title(f"{name}: the platoon, zoomed ({cuts} cut-ins)", fontsize=10)
        zoom.set_xlabel("SUMO time [s]")
        zoom.legend(fontsize=7, loc="best", framealpha=0.85)
    axes[0, 0].set_ylim(lo, hi)
    axes[0, 0].set_ylabel("road position along the leader's route [m]")
    axes[1, 0].set_ylabel("position relative to the leader [m]")
    fig.suptitle(title if recorded else f"{title}: {NOT_RECORDED}")
    fig.tight_layout()
    return fig


def runs_on_road(
    runs: Mapping[str, tuple[Path, dict, pd.DataFrame]], bases: Sequence[Path]
) -> tuple[dict[str, Road], dict[str, pd.DataFrame | None], dict[str, tuple[Lights, ...]]]:
    """Each saved SUMO run's road, background traffic and signals:
    ``runs[ctrl] = (run_dir, record, steps)``; the road from the run's configuration found under
    ``bases`` (:func:`perl_sumo.analysis.road.run_road`), the FCD records on it over the step
    log's SUMO times (``None``: no FCD output), the platoon's among them, the signals on the
    route in the states the run recorded (:func:`_run_signals`). A road not known to be on
    the plant's count (a leader taken over) is shifted by the median difference between the
    leader's step-log ``road_pos_m`` and its FCD records. ConfigError if a run's configuration
    or network is not found."""
    roads, background, signals = {}, {}, {}
    for ctrl, (run_dir, record, steps) in runs.items():
        files = run_files(record, bases)
        road = run_road(record, steps, bases, files)
        fcd = run_fcd(run_dir, record)
        t = steps["sumo_time_s"]
        frame = None
        if fcd is not None:
            frame = fcd_on_road(fcd, road, float(t.min()), float(t.max())).frame
        if frame is not None and not road.on_plant_count:
            lead = steps.loc[steps["vehicle"] == 0, ["sumo_time_s", "vehicle_id", "road_pos_m"]]
            both = lead.merge(
                frame.astype({"vehicle_id": str}), on=["sumo_time_s", "vehicle_id"], how="inner"
            )
            if len(both):
                shift = float(np.median(both["road_pos_m_x"] - both["road_pos_m_y"]))
                road = road.shifted(shift)
                frame = frame.assign(road_pos_m=frame["road_pos_m"] + shift)
        signals[ctrl] = _run_signals(run_dir, record, files, road, leader_edges(steps)[1])
        roads[ctrl], background[ctrl] = road, frame
    return roads, background, signals


def _run_signals(
    run_dir: Path, record: dict, files: RunFiles, road: Road, lanes_used: dict[str, int]
) -> tuple[Lights, ...]:
    """The run's signals on ``road``: as SUMO recorded them (its ``signals.xml``,
    :mod:`perl_sumo.analysis.signal_states`), else (a run saved without it) the fixed-time
    lights' schedule (:func:`perl_sumo.analysis.lights.route_signals`)."""
    where = f"run {record.get('run_id')}"
    named = (record.get("outputs") or {}).get("signals")
    if named and (Path(run_dir) / named).is_file():
        path = Path(run_dir) / named
        return recorded_signals(files.net, road, lanes_used, path, f"{where}: signals")
    skip = redefined_lights(files.config, f"{where}: sumo.sumocfg")
    return route_signals(files.net, road, lanes_used, skip)


def road_time_space_of_runs(
    runs: Mapping[str, tuple[Path, dict, pd.DataFrame]],
    title: str,
    path: Path,
    bases: Sequence[Path],
) -> Path:
    """:func:`road_time_space` of saved SUMO runs (:func:`runs_on_road`):
    ``runs[ctrl] = (run_dir, record, steps)``, their configurations found under ``bases``."""
    roads, background, signals = runs_on_road(runs, bases)
    logs = {ctrl: steps for ctrl, (_, _, steps) in runs.items()}
    return road_time_space(logs, roads, background, title, path, signals)
