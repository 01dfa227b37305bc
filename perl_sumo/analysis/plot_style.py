"""What every figure shares: one colour and name per vehicle, the controllers' names as the
tables print them, one time base, a legend on every panel.

- Vehicle ``i`` (0 the leader, 1..I the followers) is drawn in matplotlib's colour ``C<i>`` in
  every panel of every figure, whether or not the leader is in that panel, so a follower has
  the same colour in the speed, spacing, error and road figures.
- A controller is named as in the summary and corridor tables, with the paper's short name of
  Table 1 beside it: ``mpc+q (M+Q)``; a SUMO model as it is (``sumo:idm``).
- Time: SUMO time (``sumo_time_s``) for a run in SUMO, the plant time otherwise (the two are
  the same column for the point-mass plant), labelled accordingly.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd

from perl_sumo.scenario.controllers import LABELS

SUMO_TIME = ("sumo_time_s", "SUMO time [s]")
"""The time column and axis label of a run in SUMO."""
PLANT_TIME = ("time_s", "time [s]")
"""The time column and axis label of a run on the point-mass plant."""


def vehicle_color(index: int) -> str:
    """The colour of vehicle ``index`` (0 leader, 1..I followers) in every figure."""
    return f"C{int(index) % 10}"


def vehicle_label(index: int, vehicle_id: str | None = None) -> str:
    """``leader`` or ``follower i``, with SUMO's id where it is not the same name."""
    name = "leader" if int(index) == 0 else f"follower {int(index)}"
    if vehicle_id is None or str(vehicle_id) in ("leader", f"f{int(index)}"):
        return name
    return f"{vehicle_id} ({name})"


def controller_label(controller: str) -> str:
    """``mpc+q (M+Q)``: the tables' name, the paper's short name beside it."""
    short = LABELS.get(controller)
    return f"{controller} ({short})" if short else controller


def in_sumo(steps: pd.DataFrame) -> bool:
    """Whether the step log is of a run in SUMO (its vehicles have SUMO edges)."""
    return "edge" in steps and bool(steps["edge"].astype(str).str.len().gt(0).any())


def time_axis(steps: pd.DataFrame) -> tuple[str, str]:
    """The time column of ``steps`` to plot against, and its axis label."""
    return SUMO_TIME if in_sumo(steps) else PLANT_TIME


def legend_everywhere(fig: plt.Figure, **kwargs: object) -> None:
    """A legend on every panel of ``fig`` that has labelled lines."""
    for ax in fig.axes:
        _, labels = ax.get_legend_handles_labels()
        if any(not label.startswith("_") for label in labels):
            ax.legend(**kwargs)
