"""Figures of ``perl-sumo report``, drawn from saved step logs only (never from a simulation).

Per test (scenario, error [, parameters]): the time-space diagram (one panel per controller),
the velocity and spacing errors over time per vehicle, and the spacing-error amplification along
the platoon (string stability).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from perl_sumo import io
from perl_sumo.analysis import figures, safety
from perl_sumo.scenario.controllers import LABELS


def _save(fig: plt.Figure, path: Path) -> None:
    io.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)


def _label(ctrl: str) -> str:
    return LABELS.get(ctrl, ctrl)


def time_space(logs: Mapping[str, pd.DataFrame], title: str, path: Path) -> Path:
    """Trajectories over references per controller (top) and p - p* (bottom); one panel per
    controller (:func:`perl_sumo.analysis.figures.time_space`)."""
    figures.time_space(dict(logs), title, path)
    return path


def errors_over_time(logs: Mapping[str, pd.DataFrame], title: str, path: Path) -> Path:
    """Velocity error v - v* [m/s] (top) and spacing error s - s* [m] (bottom) against time,
    one line per follower, one column per controller."""
    fig, axes = plt.subplots(
        2, len(logs), figsize=(4 * len(logs), 6.0), sharex=True, sharey="row", squeeze=False
    )
    for j, (ctrl, steps) in enumerate(logs.items()):
        top, bottom = axes[0, j], axes[1, j]
        spacing_error = safety.spacing_error_m(steps)
        for vid, veh in steps[steps["vehicle"] >= 1].groupby("vehicle"):
            color = f"C{vid}"
            top.plot(
                veh["time_s"],
                veh["v_mps"] - veh["v_ref_mps"],
                color=color,
                lw=1.0,
                label=f"follower {vid}",
            )
            bottom.plot(spacing_error.index, spacing_error[vid].to_numpy(), color=color, lw=1.0)
        for ax in (top, bottom):
            ax.axhline(0.0, color="k", lw=0.6, ls="--")
        top.set_title(_label(ctrl))
        bottom.set_xlabel("time [s]")
    axes[0, 0].set_ylabel("velocity error v - v* [m/s]")
    axes[1, 0].set_ylabel("spacing error s - s* [m]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)
    return path


def spacing_amplification(max_errors: Mapping[str, pd.DataFrame], title: str, path: Path) -> Path:
    """max_t |s_i - s*_i| against follower index i, one line per controller (mean over seeds,
    bars: min to max over seeds). ``max_errors[ctrl]``: one row per seed, columns 1..I.
    A line that rises along the platoon is string-unstable."""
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
            label=f"{_label(ctrl)} ({len(frame)} seed{'s' if len(frame) > 1 else ''})",
        )
    ax.set_xlabel("follower index i")
    ax.set_ylabel("max |spacing error| [m]")
    ax.set_ylim(bottom=0.0)
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    _save(fig, path)
    return path
