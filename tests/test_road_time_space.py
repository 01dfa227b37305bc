"""The road along the leader's route (edge starts, marks), FCD records placed on it, and the
time-space diagram in road position drawn by ``perl-sumo report`` and the corridor example."""

import dataclasses
import gzip
import json
import math
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import numpy as np
import pandas as pd
import pytest
import sumolib

from perl_sumo.analysis import report_figures
from perl_sumo.analysis.fcd import fcd_on_road, run_fcd
from perl_sumo.analysis.lights import redefined_lights, route_signals
from perl_sumo.analysis.report import write_report
from perl_sumo.analysis.road import Mark, leader_edges, read_network, road_along, run_road
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.batch import expand
from perl_sumo.experiments.execute import execute
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.schema import Experiment
from perl_sumo.sim.sumo.files import read_sumocfg

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
CORRIDOR = ROOT / "sumo_scenarios" / "corridor"
ROUTE = ("a", "b", "c", "d", "e")


@pytest.fixture(scope="module")
def tiny_net(tmp_path_factory):
    """A road a-b-c-d-e of given lengths 500, 400, 300, 300, 300 m (no internal lanes, so the
    edge starts are the sums of the lengths): 2 lanes, a 1-lane on-ramp joining at the start
    of b (3 lanes), b drops to 2 lanes at its end, an off-ramp leaves at the end of c, and a
    traffic light (L) stands at the end of d."""
    folder = tmp_path_factory.mktemp("tiny")
    (folder / "t.nod.xml").write_text(
        '<nodes><node id="A" x="0" y="0"/><node id="M" x="500" y="0"/>'
        '<node id="D" x="900" y="0"/><node id="K" x="1200" y="0"/>'
        '<node id="L" x="1500" y="0" type="traffic_light"/><node id="E" x="1800" y="0"/>'
        '<node id="R" x="200" y="-100"/><node id="Y" x="1400" y="-100"/></nodes>'
    )
    edge = '<edge id="{}" from="{}" to="{}" numLanes="{}" length="{}" speed="30"/>'
    (folder / "t.edg.xml").write_text(
        "<edges>"
        + edge.format("a", "A", "M", 2, 500)
        + edge.format("ramp", "R", "M", 1, 320)
        + edge.format("b", "M", "D", 3, 400)
        + edge.format("c", "D", "K", 2, 300)
        + edge.format("exit", "K", "Y", 1, 250)
        + edge.format("d", "K", "L", 2, 300)
        + edge.format("e", "L", "E", 2, 300)
        + "</edges>"
    )
    (folder / "t.con.xml").write_text(
        '<connections><connection from="c" to="exit" fromLane="0" toLane="0"/>'
        '<connection from="c" to="d" fromLane="0" toLane="0"/>'
        '<connection from="c" to="d" fromLane="1" toLane="1"/></connections>'
    )
    subprocess.run(
        [
            sumolib.checkBinary("netconvert"),
            "-n", "t.nod.xml", "-e", "t.edg.xml", "-x", "t.con.xml", "-o", "t.net.xml",
            "--no-internal-links", "--no-turnarounds",
        ],
        cwd=folder,
        check=True,
        stdout=subprocess.DEVNULL,
    )  # fmt: skip
    return folder / "t.net.xml"


def test_edge_starts_and_marks_of_a_tiny_network(tiny_net):
    road = road_along(read_network(tiny_net), ROUTE)
    assert road.starts_m == pytest.approx((0.0, 500.0, 900.0, 1200.0, 1500.0))
    assert road.end_m == pytest.approx(1800.0)
    assert road.marks == (
        Mark("on-ramp", pytest.approx(500.0), "b", "from ramp"),
        Mark("lane gain", pytest.approx(500.0), "a", "2 -> 3 lanes"),
        Mark("lane drop", pytest.approx(900.0), "b", "3 -> 2 lanes"),
        Mark("off-ramp", pytest.approx(1200.0), "c", "to exit"),
        Mark("traffic light", pytest.approx(1500.0), "d", "tls L"),
    )
    assert road.road_pos("b_2", 12.5) == pytest.approx(512.5)
    assert math.isnan(road.road_pos("ramp_0", 12.5))
    # the edges before the leader's first one count by their lane 0, as the plant counts them
    later = road_along(read_network(tiny_net), ROUTE, start_index=2, first_start_m=-7.0)
    assert later.starts_m == pytest.approx((-7.0, 493.0, 893.0, 1193.0, 1493.0))


def test_bad_routes_name_the_edge(tiny_net):
    net = read_network(tiny_net)
    with pytest.raises(ConfigError, match=r"edge 'bb' is not in the network.*'b'"):
        road_along(net, ("a", "bb"))
    with pytest.raises(ConfigError, match="edge 'a' has no connection to the next edge 'c'"):
        road_along(net, ("a", "c"))
    with pytest.raises(ConfigError, match="network not found"):
        read_network(tiny_net.with_name("missing.net.xml"))


def test_corridor_counts_the_junction_lanes():
    """The shipped corridor (lane lengths from its net file): each edge start adds the edge's
    length and its connection's internal lane (3.0, 8.0, 8.2, 3.0 m)."""
    road = road_along(read_network(CORRIDOR / "corridor.net.xml"), _CORRIDOR_ROUTE)
    assert road.starts_m == pytest.approx((0.0, 1001.5, 1304.0, 2754.2, 3001.7))
    assert [(m.kind, m.road_pos_m) for m in road.marks] == [
        ("lane gain", pytest.approx(998.5)),
        ("on-ramp", pytest.approx(1001.5)),
        ("lane drop", pytest.approx(1296.0)),
        ("lane gain", pytest.approx(2746.0)),
        ("off-ramp", pytest.approx(2998.7)),
        ("speed limit", pytest.approx(2998.7)),  # main_2: 27.78 m/s after 33.33
    ]
    assert road.marks[-1].detail == "120 -> 100 km/h"
    assert road.road_pos(":merge_0_1", 1.25) == pytest.approx(999.75)
    assert road.road_pos("main_1_2", 0.0) == pytest.approx(1304.0)


_CORRIDOR_ROUTE = ("main_0", "main_accel", "main_1", "main_decel", "main_2")

_FCD = """<fcd-export>
<timestep time="1.00">
  <vehicle id="x" speed="20.0" pos="10.00" lane="b_1"/>
  <vehicle id="y" speed="15.0" pos="12.00" lane="ramp_0"/>
  <vehicle id="leader" speed="25.0" pos="3.00" lane="a_0"/>
</timestep>
<timestep time="1.10">
  <vehicle id="x" speed="20.0" pos="12.00" lane="b_1"/>
  <vehicle id="y" speed="15.0" pos="13.50" lane="ramp_0"/>
  <person id="p" pos="1.00" edge="a"/>
</timestep>
<timestep time="1.20">
  <vehicle id="x" speed="20.0" pos="5.50" lane="e_0"/>
</timestep>
</fcd-export>
"""


@pytest.mark.parametrize("gzipped", [False, True])
def test_fcd_records_on_the_road(tiny_net, tmp_path, gzipped):
    path = tmp_path / "fcd.xml"
    with gzip.open(path, "wt") if gzipped else open(path, "w") as fh:
        fh.write(_FCD)
    road = road_along(read_network(tiny_net), ROUTE)
    on = fcd_on_road(path, road, t_from_s=1.0, t_to_s=1.2, exclude={"leader"})
    assert on.frame["road_pos_m"].tolist() == pytest.approx([510.0, 512.0, 1505.5])
    assert on.frame["sumo_time_s"].tolist() == pytest.approx([1.0, 1.1, 1.2])
    assert list(on.frame["vehicle_id"].astype(str)) == ["x", "x", "x"]
    assert (on.vehicles, on.off_route_records, on.off_route_vehicles) == (2, 2, 1)
    window = fcd_on_road(path, road, t_from_s=1.05, t_to_s=1.15)
    assert window.frame["road_pos_m"].tolist() == pytest.approx([512.0])


def test_bad_fcd_names_the_culprit(tiny_net, tmp_path):
    road = road_along(read_network(tiny_net), ROUTE)
    with pytest.raises(ConfigError, match="fcd: file not found"):
        fcd_on_road(tmp_path / "none.xml", road)
    (tmp_path / "bad.xml").write_text(_FCD.replace('pos="10.00"', 'pos="ten"'))
    with pytest.raises(ConfigError, match="vehicle 'x' pos: 'ten' is not a number"):
        fcd_on_road(tmp_path / "bad.xml", road)


def test_figure_without_background_says_so(tiny_net, tmp_path):
    road = road_along(read_network(tiny_net), ROUTE)
    steps = pd.DataFrame(
        {
            "vehicle": [0, 1, 0, 1],
            "vehicle_id": ["leader", "f1", "leader", "f1"],
            "sumo_time_s": [0.0, 0.0, 10.0, 10.0],
            "road_pos_m": [450.0, 430.0, 750.0, 730.0],
        }
    )
    path = report_figures.road_time_space(
        {"mpc": steps}, {"mpc": road}, {"mpc": None}, "t", tmp_path / "f.png"
    )
    assert path.stat().st_size > 10_000


@pytest.fixture(scope="module")
def corridor_batch(tmp_path_factory):
    """One 15 s run of the shipped corridor with every vehicle in the FCD (fcd: all), the
    leader inserted at 950 m on main_0: the platoon drives through the merge and the end of
    the acceleration lane (junction lanes of 3 and 8 m)."""
    cfg = load_config(ROOT / "scenarios.yaml")
    corridor = cfg.scenario("corridor")
    corridor = dataclasses.replace(
        corridor,
        duration_s=15.0,
        sumo=dataclasses.replace(corridor.sumo, fcd="all", depart_pos_m=950.0),
    )
    study = Experiment(scenarios=("corridor",), controllers=("mpc",), errors=("none",), seeds=(0,))
    cfg = dataclasses.replace(
        cfg, scenarios={**cfg.scenarios, "corridor": corridor}, experiments={"ts": study}
    )
    out = tmp_path_factory.mktemp("ts")
    (spec,) = expand(cfg, "ts")
    record = execute(spec, out / "runs")
    assert record["status"] == "ok"
    return out, out / "runs" / record["run_id"], record


def test_fcd_road_positions_match_the_step_log(corridor_batch, monkeypatch):
    monkeypatch.chdir(ROOT)  # the record's sumocfg is relative to the project's folder
    _, run_dir, record = corridor_batch
    steps = pd.read_parquet(run_dir / "steps.parquet")
    road = run_road(record, steps, [ROOT])
    assert road.edges == _CORRIDOR_ROUTE  # the step log's edges, extended to the whole route
    assert leader_edges(steps)[0][0] == "main_0"
    t = steps["sumo_time_s"]
    on = fcd_on_road(run_fcd(run_dir, record), road, float(t.min()), float(t.max()))
    both = steps.merge(on.frame, on=["sumo_time_s", "vehicle_id"], suffixes=("", "_fcd"))
    assert len(both) == len(steps)  # every platoon record is on the road
    assert set(steps["edge"]) >= {"main_0", ":merge_0", "main_accel", ":accel_end_0", "main_1"}
    # the FCD writes positions to 0.01 m
    assert (both["road_pos_m"] - both["road_pos_m_fcd"]).abs().max() <= 0.0051
    assert on.frame["vehicle_id"].nunique() > 20  # background traffic recorded
    assert on.off_route_records > 0  # the on-ramp's vehicles before they merge


def test_report_draws_the_road_time_space_diagram(corridor_batch, monkeypatch):
    out, _, _ = corridor_batch
    monkeypatch.chdir(ROOT)
    written = write_report(out)
    figure = out / "report" / "figures" / "corridor__none__road_time_space.png"
    assert figure in written and figure.stat().st_size > 20_000
    monkeypatch.chdir(out)  # elsewhere: the record's config_file still finds the inputs
    figure.unlink()
    assert figure in write_report(out) and figure.exists()
    for path in (out / "runs").glob("*/record.json"):  # a record without it (before 12-17)
        record = json.loads(path.read_text())
        del record["config_file"]
        path.write_text(json.dumps(record))
    figure.unlink()  # the configuration cannot be found: the other figures still come
    written = write_report(out)
    assert not figure.exists()
    assert (out / "report" / "figures" / "corridor__none__time_space.png") in written


def test_run_road_names_a_missing_configuration(tmp_path):
    record = {"run_id": "r1", "config": {"scenario": {"sumo": {"sumocfg": "no/where.sumocfg"}}}}
    steps = pd.DataFrame({"vehicle": [0], "edge": ["a"], "lane": ["a_0"]})
    with pytest.raises(ConfigError, match=r"run r1: sumo\.sumocfg: 'no/where\.sumocfg' not found"):
        run_road(record, steps, [tmp_path])


def test_leader_edges_in_order_of_first_appearance():
    steps = pd.DataFrame(
        {
            "vehicle": [0, 1, 0, 0, 0, 0],
            "edge": ["a", "z", "a", ":j_0", "b", "b"],
            "lane": ["a_0", "z_0", "a_1", ":j_0_0", "b_0", "b_2"],
        }
    )
    assert leader_edges(steps) == (("a", "b"), {"a": 1, "b": 2})
    with pytest.raises(ConfigError, match="step log: no edge, lane column"):
        leader_edges(steps[["vehicle"]])


def test_a_taken_over_leader_puts_the_road_on_the_step_log(tiny_net, tmp_path):
    """Take-over: the edges the leader drove before are unknown, so the road from its step-log
    edges (c, d) is shifted onto the step log's road_pos_m by the leader's FCD records."""
    cfg = tmp_path / "t.sumocfg"
    cfg.write_text(f'<configuration><input><net-file value="{tiny_net}"/></input></configuration>')
    (tmp_path / "fcd.xml").write_text(
        '<fcd-export><timestep time="1.00"><vehicle id="veh" pos="10.00" lane="c_0"/>'
        '<vehicle id="x" pos="40.00" lane="d_1"/></timestep>'
        '<timestep time="1.10"><vehicle id="veh" pos="290.00" lane="c_0"/></timestep>'
        '<timestep time="1.20"><vehicle id="veh" pos="1.00" lane="d_0"/></timestep></fcd-export>'
    )
    record = {
        "run_id": "r2",
        "config": {"scenario": {"sumo": {"sumocfg": str(cfg), "leader": "veh"}}},
        "outputs": {"fcd": "fcd.xml"},
    }
    steps = pd.DataFrame(
        {
            "vehicle": [0, 0, 0],
            "vehicle_id": ["veh"] * 3,
            "sumo_time_s": [1.0, 1.1, 1.2],
            "edge": ["c", "c", "d"],
            "lane": ["c_0", "c_0", "d_0"],
            "road_pos_m": [1010.0, 1290.0, 1301.0],  # the plant counted 1000 m before c
        }
    )
    assert not run_road(record, steps, [tmp_path]).on_plant_count
    roads, background, _ = report_figures.runs_on_road({"m": (tmp_path, record, steps)}, [])
    assert roads["m"].starts_m == pytest.approx((1000.0, 1300.0))
    assert [(m.kind, m.road_pos_m) for m in roads["m"].marks] == [
        ("off-ramp", pytest.approx(1300.0)),
        ("traffic light", pytest.approx(1600.0)),
    ]
    frame = background["m"]
    assert frame.loc[frame["vehicle_id"] == "x", "road_pos_m"].tolist() == pytest.approx([1340.0])


def test_fixed_time_signal_states_agree_with_sumo(tmp_path):
    """A light L with phases Gr 10 s, yr 3 s, rG 12 s and offset 7 s at the end of d: the
    route's link (from lane 0) is green from t = 7 (mod 25) s for 10 s, yellow 3 s, red 12 s,
    as SUMO switches it (its SaveTLSStates output)."""
    (tmp_path / "n.nod.xml").write_text(
        '<nodes><node id="A" x="0" y="0"/><node id="L" x="300" y="0" type="traffic_light"/>'
        '<node id="E" x="600" y="0"/></nodes>'
    )
    (tmp_path / "n.edg.xml").write_text(
        '<edges><edge id="d" from="A" to="L" numLanes="2" speed="20"/>'
        '<edge id="e" from="L" to="E" numLanes="2" speed="20"/></edges>'
    )
    (tmp_path / "n.tll.xml").write_text(
        '<tlLogics><tlLogic id="L" type="static" programID="0" offset="7">'
        '<phase duration="10" state="Gr"/><phase duration="3" state="yr"/>'
        '<phase duration="12" state="rG"/></tlLogic></tlLogics>'
    )
    netconvert = sumolib.checkBinary("netconvert")
    subprocess.run(
        [netconvert, "-n", "n.nod.xml", "-e", "n.edg.xml", "-i", "n.tll.xml", "-o", "n.net.xml",
         "--no-turnarounds"],
        cwd=tmp_path, check=True, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    net = read_network(tmp_path / "n.net.xml")
    road = road_along(net, ("d", "e"))
    (signal,) = route_signals(net, road, {})
    assert (signal.tls, signal.link_index, signal.offset_s) == ("L", 0, 7.0)
    assert signal.road_pos_m == pytest.approx(net.getLane("d_0").getLength())  # the stop line
    assert signal.phases == ((10.0, "G"), (3.0, "y"), (12.0, "r"))
    at = signal.states(np.array([5.0, 7.0, 16.9, 17.5, 20.5, 32.0, 45.0]))
    assert "".join(at) == "rGGyrGr"
    (tmp_path / "save.add.xml").write_text(
        '<additional><timedEvent type="SaveTLSStates" source="L" dest="tls.xml"/></additional>'
    )
    subprocess.run(
        [sumolib.checkBinary("sumo"), "-n", "n.net.xml", "-a", "save.add.xml", "--end", "80",
         "--no-step-log"],
        cwd=tmp_path, check=True, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    switches = [
        (float(e.get("time")), e.get("state")[signal.link_index])
        for e in ET.parse(tmp_path / "tls.xml").getroot()
        if e.tag == "tlsState"
    ]
    assert len(switches) >= 6
    for t, state in switches:
        assert signal.states(np.array([t, t + 0.5]))[0] == state, t
    # a program an additional file loads over the network's: no schedule (it is the run's)
    (tmp_path / "n.sumocfg").write_text(
        '<configuration><input><net-file value="n.net.xml"/>'
        '<additional-files value="n.tll.xml"/></input></configuration>'
    )
    skip = redefined_lights(read_sumocfg(tmp_path / "n.sumocfg"))
    assert skip == {"L"}
    assert route_signals(net, road, {}, skip) == ()
