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


def test_cut_ins_are_found_in_the_followers_lane_between_it_and_its_predecessor():
    from perl_sumo.analysis.platoon_zoom import cut_ins, relative

    t = [0.0, 0.1, 0.2]
    steps = pd.DataFrame(
        {
            "vehicle": [0, 1, 2] * 3,
            "vehicle_id": ["leader", "f1", "f2"] * 3,
            "sumo_time_s": [x for x in t for _ in range(3)],
            "lane": ["a_0"] * 9,
            "road_pos_m": [100.0, 80.0, 60.0, 101.0, 81.0, 61.0, 102.0, 82.0, 62.0],
        }
    )
    others = pd.DataFrame(
        {
            "vehicle_id": ["x", "x", "x", "y", "y", "z"],
            "sumo_time_s": [0.0, 0.1, 0.2, 0.1, 0.2, 0.2],
            "lane": ["a_1", "a_0", "a_0", "a_1", "a_1", "a_0"],
            # x moves into f2's gap at 0.1 s; y stays in the other lane; z is ahead of the leader
            "road_pos_m": [70.0, 71.0, 72.0, 90.0, 91.0, 150.0],
        }
    )
    found = cut_ins(steps, others)
    assert found.to_dict("records") == [
        {"vehicle_id": "x", "follower": 2, "sumo_time_s": 0.1, "rel_m": pytest.approx(-30.0)}
    ]
    assert relative(others, steps)["rel_m"].tolist() == pytest.approx([-30, -30, -30, -11, -11, 48])
    assert cut_ins(steps, None).empty


def test_road_figure_has_a_zoom_with_a_legend_on_every_panel():
    from perl_sumo.analysis import report_figures
    from perl_sumo.analysis.road import Mark, Road

    steps = pd.DataFrame(
        {
            "vehicle": [0, 1, 0, 1],
            "vehicle_id": ["leader", "f1", "leader", "f1"],
            "sumo_time_s": [0.0, 0.0, 10.0, 10.0],
            "lane": ["a_0"] * 4,
            "road_pos_m": [450.0, 430.0, 750.0, 730.0],
        }
    )
    marks = (Mark("speed limit", 600.0, "a", "120 -> 100 km/h"),)
    road = Road(("a",), (0.0,), {"a_0": 0.0}, marks, 4000.0)
    fig = report_figures.road_time_space_figure({"mpc": steps}, {"mpc": road}, {"mpc": None}, "t")
    assert len(fig.axes) == 2 and all(ax.get_legend() is not None for ax in fig.axes)
    assert fig.axes[1].get_ylabel() == "position relative to the leader [m]"
    labels = [t.get_text() for t in fig.axes[0].texts]
    assert labels == ["speed limit (120 -> 100 km/h)"]
    assert fig.axes[0].texts[0].get_position()[0] > 1.0  # right of the panel, not on the data
