"""Figures drawn from recorded step logs only (never from a live simulation)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from perl_sumo import io
from perl_sumo.analysis.plot_style import (
    PLANT_TIME,
    controller_label,
    legend_everywhere,
    time_axis,
    vehicle_color,
    vehicle_label,
)
from perl_sumo.scenario.schema import PaperExperiment

Logs = dict[tuple[str, str, str, int], pd.DataFrame]


def _save(fig: plt.Figure, path: Path) -> None:
    io.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)


def time_space(logs: dict[str, pd.DataFrame], title: str, path: Path) -> None:
    """:func:`time_space_figure` into the PNG file ``path``."""
    _save(time_space_figure(logs, title), path)


def time_space_figure(logs: dict[str, pd.DataFrame], title: str) -> plt.Figure:
    """Top: trajectories (solid) over references (dashed) per controller; bottom: p - p*.
    One colour per vehicle (:mod:`perl_sumo.analysis.plot_style`), a legend on every panel."""
    fig, axes = plt.subplots(
        2, len(logs), figsize=(4 * len(logs), 6.5), sharex=True, sharey="row", squeeze=False
    )
    for j, (ctrl, steps) in enumerate(logs.items()):
        top, bottom = axes[0, j], axes[1, j]
        t_col, t_label = time_axis(steps)
        for vid, veh in steps.groupby("vehicle"):
            color, label = vehicle_color(vid), vehicle_label(vid)
            top.plot(veh[t_col], veh["p_m"], color=color, lw=1.2, label=label)
            top.plot(veh[t_col], veh["p_ref_m"], color="k", lw=0.7, ls="--")
            if vid > 0:
                error = veh["p_m"] - veh["p_ref_m"]
                bottom.plot(veh[t_col], error, color=color, lw=1.0, label=label)
        top.set_title(controller_label(ctrl))
        bottom.axhline(0.0, color="k", lw=0.6, ls="--")
        bottom.set_xlabel(t_label)
    axes[0, 0].set_ylabel("position [m] (dashed: reference)")
    axes[1, 0].set_ylabel("position error p - p* [m]")
    legend_everywhere(fig, fontsize=7, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def velocity_error(tests: dict[str, dict[str, pd.DataFrame]], path: Path) -> None:
    """Mean velocity error over the followers against time, one panel per test."""
    ncol = 2
    nrow = (len(tests) + 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(11, 3.6 * nrow), sharex=True, squeeze=False)
    t_label = PLANT_TIME[1]
    for ax, (test, logs) in zip(axes.flat, tests.items(), strict=False):
        for ctrl, steps in logs.items():
            t_col, t_label = time_axis(steps)
            f = steps[steps["vehicle"] >= 1]
            err = (f["v_mps"] - f["v_ref_mps"]).groupby(f[t_col]).mean()
            ax.plot(err.index, err.to_numpy(), lw=1.1, label=controller_label(ctrl))
        ax.axhline(0.0, color="k", lw=0.6, ls="--")
        ax.set_title(test)
        ax.set_ylabel("mean v - v* [m/s]")
    for ax in axes[-1]:
        ax.set_xlabel(t_label)
    for ax in list(axes.flat)[len(tests) :]:
        ax.set_visible(False)
    legend_everywhere(fig, fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def write_paper_figures(logs: Logs, exp: PaperExperiment, seed: int, out: Path) -> None:
    """Fig. 4 (time-space, the scenario with a varying leader, first error) and Fig. 5."""
    out = Path(out)
    s2 = exp.scenarios[-1]  # the paper's Scenario 2 is the last of its scenarios
    err = exp.errors[0]
    ts = {c: logs[(s2, err, c, seed)] for c in exp.controllers if (s2, err, c, seed) in logs}
    if ts:
        time_space(ts, f"{s2} with the {err} error (seed {seed})", out / "fig4_time_space.png")
    tests = {}
    for scen in exp.scenarios:
        for e in exp.errors:
            t = {c: logs[(scen, e, c, seed)] for c in exp.controllers if (scen, e, c, seed) in logs}
            if t:
                tests[f"{scen} / {e} (seed {seed})"] = t
    if tests:
        velocity_error(tests, out / "fig5_velocity_error.png")
