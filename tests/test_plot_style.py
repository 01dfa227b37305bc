"""What a reader of every figure relies on: a legend on every panel, one colour per vehicle in
every panel and figure, the controllers named as the tables name them, one time base."""

import matplotlib
import pandas as pd
import pytest

import perl_sumo as ps
from perl_sumo.analysis.figures import time_space_figure
from perl_sumo.analysis.plot_style import controller_label, time_axis, vehicle_label
from perl_sumo.analysis.report_figures import errors_over_time_figure

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "s.yaml"
    path.write_text("""scenarios:
  flat:
    duration_s: 3.0
    leader: {profile: constant, speed_mps: 15.0}
""")
    cfg = ps.load_config(path)
    return {c: ps.run(cfg, "flat", c, "affine", seed=0).steps for c in ("mpc", "mpc+q")}


def _lines(fig):
    """(panel, label, colour) of every labelled line of ``fig``."""
    out = []
    for k, ax in enumerate(fig.axes):
        for line in ax.get_lines():
            if not line.get_label().startswith("_"):
                out.append((k, line.get_label(), matplotlib.colors.to_hex(line.get_color())))
    return out


def test_every_panel_has_a_legend_and_each_vehicle_one_colour(logs):
    figures = [time_space_figure(logs, "t"), errors_over_time_figure(logs, "t")]
    colours: dict[str, set[str]] = {}
    for fig in figures:
        for ax in fig.axes:
            assert ax.get_legend() is not None, ax.get_title()
        for _, label, colour in _lines(fig):
            colours.setdefault(label, set()).add(colour)
    assert set(colours) == {"leader", "follower 1", "follower 2", "follower 3", "follower 4"}
    assert {label: len(c) for label, c in colours.items()} == dict.fromkeys(colours, 1)
    # vehicle i is C<i> whether or not the leader is drawn in the panel
    cycle = [
        matplotlib.colors.to_hex(c)
        for c in matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    ]
    assert colours["follower 1"] == {cycle[1]} and colours["leader"] == {cycle[0]}
    assert [ax.get_title() for ax in figures[1].axes[:2]] == ["mpc (M)", "mpc+q (M+Q)"]
    assert figures[1].axes[-1].get_xlabel() == "time [s]"


def test_names_and_time_base():
    assert controller_label("mpc+q") == "mpc+q (M+Q)" and controller_label("sumo:idm") == "sumo:idm"
    assert vehicle_label(0) == "leader" and vehicle_label(2, "f2") == "follower 2"
    assert vehicle_label(2, "car.7") == "car.7 (follower 2)"
    sumo = pd.DataFrame({"edge": ["E0", "E0"], "time_s": [0, 0.1], "sumo_time_s": [60, 60.1]})
    assert time_axis(sumo) == ("sumo_time_s", "SUMO time [s]")
    assert time_axis(sumo.assign(edge="")) == ("time_s", "time [s]")
