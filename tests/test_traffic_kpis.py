"""Traffic KPIs from SUMO's own outputs, checked against hand-computed values and the raw XML."""

import math
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pytest
import sumolib

from perl_sumo.analysis.traffic import compare_kpis, mean_data_table, trip_kpis, trip_table
from perl_sumo.analysis.traffic_window import measurement_window, window_kpis, window_trip_ids
from perl_sumo.errors import ConfigError
from perl_sumo.sim.sumo.traffic_outputs import (
    TrafficOutputs,
    sumo_options,
    traffic_files,
    write_additional,
)

pytestmark = pytest.mark.sumo

ARTERIAL = Path(__file__).resolve().parent.parent / "sumo_scenarios" / "arterial"

LENGTH_M = 1000.0
SPEED_MPS = 20.0
DT_S = 0.1
HEADWAY_S = 10.0
N_FLOW = 10


def _straight_road(folder: Path) -> Path:
    """A 1 km one-lane road at 20 m/s, built by netconvert."""
    (folder / "road.nod.xml").write_text(
        f'<nodes><node id="a" x="0" y="0"/><node id="b" x="{LENGTH_M}" y="0"/></nodes>'
    )
    (folder / "road.edg.xml").write_text(
        f'<edges><edge id="road" from="a" to="b" numLanes="1" speed="{SPEED_MPS}"/></edges>'
    )
    net = folder / "road.net.xml"
    cmd = [sumolib.checkBinary("netconvert"), "-n", "road.nod.xml", "-e", "road.edg.xml"]
    subprocess.run([*cmd, "-o", str(net)], cwd=folder, check=True, capture_output=True)
    return net


def _run(folder: Path, net: Path, routes: Path, request: TrafficOutputs, end_s: float, *extra):
    files = traffic_files(folder / "run", request)
    cmd = [sumolib.checkBinary("sumo"), "-n", str(net), "-r", str(routes), "--no-step-log"]
    cmd += ["--step-length", str(DT_S), "--end", str(end_s), *sumo_options(request, files)]
    additional = write_additional(request, files)
    if additional is not None:
        cmd += ["--additional-files", str(additional)]
    subprocess.run([*cmd, *extra], cwd=folder, check=True, capture_output=True, timeout=60)
    return files


@pytest.fixture(scope="module")
def road_run(tmp_path_factory):
    """Ten identical cars, one every 10 s from 0 s, at a constant 20 m/s on the empty road, and a
    car departing at 280 s that has not arrived at the end (300 s)."""
    folder = tmp_path_factory.mktemp("road")
    net = _straight_road(folder)
    routes = folder / "road.rou.xml"
    routes.write_text(
        '<routes><vType id="ideal" sigma="0" speedFactor="1" speedDev="0"/>'
        '<route id="r" edges="road"/>'
        f'<flow id="f" type="ideal" route="r" begin="0" period="{HEADWAY_S}" number="{N_FLOW}"'
        ' departPos="0" departSpeed="max"/>'
        '<vehicle id="late" type="ideal" route="r" depart="280" departPos="0"'
        ' departSpeed="max"/></routes>'
    )
    request = TrafficOutputs(edges=("road",), lanes=True, begin_s=0.0, end_s=200.0)
    emissions = folder / "emissions.xml"
    files = _run(folder, net, routes, request, 300.0, "--emission-output", str(emissions))
    return files, emissions


def test_constant_speed_trips_against_kinematics(road_run):
    files, _ = road_run
    flow = [f"f.{k}" for k in range(N_FLOW)]
    table = trip_table(files.tripinfo)
    assert set(table.index) == {*flow, "late"}
    done = table.loc[flow]
    assert done["finished"].all()
    # travel time = length / speed, to one step; no time lost on the empty road
    assert done["travel_time_s"].to_numpy() == pytest.approx(LENGTH_M / SPEED_MPS, abs=DT_S)
    assert done["time_loss_s"].max() < 2 * DT_S
    assert done["route_length_m"].to_numpy() == pytest.approx(LENGTH_M)
    assert done["arrival_s"].to_numpy() == pytest.approx(
        [HEADWAY_S * k + LENGTH_M / SPEED_MPS for k in range(N_FLOW)], abs=DT_S
    )
    late = table.loc["late"]
    assert not late["finished"] and math.isnan(late["arrival_s"])
    assert late["travel_time_s"] == pytest.approx(20.0, abs=DT_S)  # driving for 20 s so far

    kpis = trip_kpis(files.tripinfo, flow)
    assert (kpis.vehicles, kpis.arrived) == (N_FLOW, N_FLOW)
    assert kpis.mean_travel_time_s == pytest.approx(50.0, abs=DT_S)
    assert kpis.mean_time_loss_s < 2 * DT_S
    assert kpis.distance_km == pytest.approx(N_FLOW * LENGTH_M / 1000.0)
    # arrivals at 50, 60, ..., 140 s: six in [45, 105) s, i.e. 360 veh/h
    assert trip_kpis(files.tripinfo, window_s=(45.0, 105.0)).throughput_veh_per_h == 360.0
    # without a window: first departure (0 s) to last arrival (~140 s), all ten arrivals
    assert kpis.window_s[1] == pytest.approx(140.0, abs=DT_S)
    assert kpis.throughput_veh_per_h == pytest.approx(N_FLOW / 140.0 * 3600.0, rel=1e-3)

    everyone = trip_kpis(files.tripinfo)
    assert (everyone.vehicles, everyone.arrived) == (N_FLOW + 1, N_FLOW)
    assert everyone.distance_km == pytest.approx(kpis.distance_km + 0.4, abs=SPEED_MPS * DT_S)


def test_emissions_are_sumo_device_totals_in_grams(road_run):
    files, emission_output = road_run
    kpis = trip_kpis(files.tripinfo)
    # independently: SUMO's per-step emission output [mg/s] integrated over the steps
    co2_mg = fuel_mg = 0.0
    for vehicle in ET.parse(emission_output).getroot().iter("vehicle"):
        co2_mg += float(vehicle.get("CO2")) * DT_S
        fuel_mg += float(vehicle.get("fuel")) * DT_S
    assert kpis.co2_g == pytest.approx(co2_mg / 1000.0, rel=1e-3)
    assert kpis.fuel_g == pytest.approx(fuel_mg / 1000.0, rel=1e-3)
    # a petrol car at 20 m/s emits on the order of 100-250 g CO2 per km
    assert 100.0 < kpis.co2_g / kpis.distance_km < 250.0
    assert kpis.electricity_wh == 0.0


def test_edge_and_lane_data_against_hand_values(road_run):
    files, _ = road_run
    edges = mean_data_table(files.edgedata)
    assert list(edges["edge"]) == ["road"]
    row = edges.iloc[0]
    assert (row["begin_s"], row["end_s"]) == (0.0, 200.0)
    # ten cars drive the whole kilometre in the 200 s window: 10 / 200 s = 180 veh/h; each
    # spends 50 s on it: density = 10 x 50 s / (200 s x 1 km) = 2.5 veh/km
    assert row["flow_veh_per_h"] == pytest.approx(180.0, rel=1e-3)
    assert row["speed_mps"] == pytest.approx(SPEED_MPS, rel=1e-3)
    assert row["density_veh_per_km"] == pytest.approx(2.5, rel=2e-3)
    # they depart and arrive on this edge: SUMO counts them as departed and arrived there
    assert (row["departed"], row["arrived"], row["entered"], row["left"]) == (N_FLOW, N_FLOW, 0, 0)
    lanes = mean_data_table(files.lanedata)
    assert list(lanes["lane"]) == ["road_0"]
    assert lanes.iloc[0]["flow_veh_per_h"] == pytest.approx(180.0, rel=1e-3)


def _raw_tripinfo(path):
    out = {}
    for trip in ET.parse(path).getroot().iter("tripinfo"):
        em = trip.find("emissions")
        out[trip.get("id")] = {
            "arrival": float(trip.get("arrival")),
            "duration": float(trip.get("duration")),
            "timeLoss": float(trip.get("timeLoss")),
            "routeLength": float(trip.get("routeLength")),
            "CO2": float(em.get("CO2_abs")),
            "fuel": float(em.get("fuel_abs")),
        }
    return out


@pytest.fixture(scope="module")
def arterial_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("arterial")
    request = TrafficOutputs(edges=("east_1", "east_2", "n2_in"), begin_s=100.0, period_s=150.0)
    net, routes = ARTERIAL / "arterial.net.xml", ARTERIAL / "arterial.rou.xml"
    return _run(folder, net, routes, request, 400.0, "--seed", "1")


def test_arterial_kpis_match_raw_xml(arterial_run):
    files = arterial_run
    raw = _raw_tripinfo(files.tripinfo)
    done = {k: v for k, v in raw.items() if v["arrival"] >= 0}
    assert len(done) > 100 and len(done) < len(raw)  # vehicles still driving at 400 s
    kpis = trip_kpis(files.tripinfo, window_s=(200.0, 400.0))
    assert (kpis.vehicles, kpis.arrived) == (len(raw), len(done))
    mean = lambda key: sum(v[key] for v in done.values()) / len(done)  # noqa: E731
    assert kpis.mean_travel_time_s == pytest.approx(mean("duration"))
    assert kpis.mean_time_loss_s == pytest.approx(mean("timeLoss"))
    assert kpis.mean_time_loss_s > 10.0  # the lights delay traffic
    assert kpis.total_time_loss_s == pytest.approx(sum(v["timeLoss"] for v in raw.values()))
    assert kpis.co2_g == pytest.approx(sum(v["CO2"] for v in raw.values()) / 1000.0)
    assert kpis.fuel_g == pytest.approx(sum(v["fuel"] for v in raw.values()) / 1000.0)
    arrivals = sum(200.0 <= v["arrival"] < 400.0 for v in done.values())
    assert kpis.throughput_veh_per_h == pytest.approx(arrivals / 200.0 * 3600.0)
    # a subset (a platoon, say): the same KPIs over those vehicles only
    some = sorted(done)[:5]
    sub = trip_kpis(files.tripinfo, some)
    assert sub.vehicles == 5
    assert sub.mean_travel_time_s == pytest.approx(sum(raw[v]["duration"] for v in some) / 5)
    assert sub.co2_g == pytest.approx(sum(raw[v]["CO2"] for v in some) / 1000.0)


def test_arterial_edge_data_match_raw_xml(arterial_run):
    table = mean_data_table(arterial_run.edgedata)
    raw = [
        (float(i.get("begin")), e.get("id"), e.attrib)
        for i in ET.parse(arterial_run.edgedata).getroot().iter("interval")
        for e in i.iter("edge")
    ]
    assert sorted({b for b, _, _ in raw}) == [100.0, 250.0]  # periods from begin_s
    assert set(table["edge"]) == {"east_1", "east_2", "n2_in"}
    assert len(table) == len(raw)
    for (begin, edge, attrs), (_, row) in zip(raw, table.iterrows(), strict=True):
        assert (row["begin_s"], row["edge"]) == (begin, edge)
        assert row["flow_veh_per_h"] == float(attrs["flow"])
        assert row["speed_mps"] == float(attrs["speed"])
        assert row["density_veh_per_km"] == float(attrs["density"])
    east = table[table["edge"] == "east_1"]
    assert (east["speed_mps"] < 13.89).all()  # slowed by the lights


def test_compare_kpis_against_hand_values():
    table = compare_kpis(
        {"a": 12.0, "b": 0.0, "c": 5.0, "only_run": 1.0}, {"a": 10.0, "b": 0.0, "c": 0.0}
    )
    assert list(table.index) == ["a", "b", "c"]
    assert table.loc["a", "difference"] == 2.0
    assert table.loc["a", "relative_difference"] == pytest.approx(0.2)
    assert table.loc["b", "relative_difference"] == 0.0
    assert math.isnan(table.loc["c", "relative_difference"])
    with pytest.raises(ConfigError, match="share no KPI"):
        compare_kpis({"a": 1.0}, {"b": 1.0})


def test_compare_run_with_itself_is_zero(arterial_run):
    kpis = trip_kpis(arterial_run.tripinfo).as_dict()
    table = compare_kpis(kpis, kpis)
    assert (table["difference"] == 0).all() and (table["relative_difference"] == 0).all()


def test_unknown_vehicle_is_named(road_run):
    files, _ = road_run
    with pytest.raises(ConfigError, match=r"'f\.99'"):
        trip_kpis(files.tripinfo, ["f.0", "f.99"])


def test_requests_and_files(tmp_path):
    request = TrafficOutputs(edges=("e1", "e2"), lanes=True, begin_s=10.0, end_s=70.0, period_s=30)
    files = traffic_files(tmp_path / "x", request)
    assert files.tripinfo == tmp_path / "x.tripinfo.xml"
    assert files.outputs() == (files.tripinfo, files.edgedata, files.lanedata)
    network = TrafficOutputs(network=True, period_s=5.0)
    net_files = traffic_files(tmp_path / "n", network)
    assert net_files.outputs() == (net_files.tripinfo, net_files.netdata, net_files.netemissions)
    defs = ET.parse(write_additional(network, net_files)).getroot().findall("edgeData")
    assert [d.get("edges") for d in defs] == [None, None]  # every edge
    assert [d.get("type") for d in defs] == [None, "emissions"]
    options = sumo_options(request, files)
    assert options[options.index("--device.emissions.probability") + 1] == "1"
    assert options[options.index("--tripinfo-output") + 1] == str(files.tripinfo)
    add = ET.parse(write_additional(request, files)).getroot()
    edge_data = add.find("edgeData")
    assert edge_data.get("edges") == "e1 e2" and float(edge_data.get("period")) == 30.0
    assert Path(edge_data.get("file")).is_absolute()
    assert add.find("laneData") is not None
    none = TrafficOutputs(tripinfo=False)
    assert sumo_options(none, traffic_files(tmp_path / "y", none)) == []
    assert traffic_files(tmp_path / "y", none).outputs() == ()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"edges": "east_1"}, "list of edge ids"),
        ({"edges": ("a b",)}, "has a space"),
        ({"lanes": True}, "lanes needs edges"),
        ({"edges": ("a",), "begin_s": 50.0, "end_s": 10.0}, "end_s"),
        ({"edges": ("a",), "period_s": 0.0}, "period_s"),
    ],
)
def test_bad_requests_give_one_line(kwargs, message):
    with pytest.raises(ConfigError, match=message) as info:
        TrafficOutputs(**kwargs)
    assert "\n" not in str(info.value)


STRAIGHT_CFG = Path(__file__).resolve().parents[1] / "sumo_scenarios/straight/straight.sumocfg"


@pytest.mark.sumo
def test_a_run_writes_tripinfo_and_edgedata_and_records_their_kpis(tmp_path):
    """`perl-sumo run` on the straight road: tripinfo.xml and edgedata.xml in the run folder,
    and record["traffic"] equal to sums read from SUMO's XML by hand (ElementTree)."""
    import json

    from perl_sumo.cli import main

    cfg = tmp_path / "s.yaml"
    cfg.write_text(f"""scenarios:
  s2:
    duration_s: 15.0
    leader: {{profile: constant, speed_mps: 15.0}}
    sumo: {{sumocfg: {STRAIGHT_CFG}, kpi_edges: [road]}}
""")
    out = tmp_path / "run"
    assert (
        main(["run", str(cfg), "--scenario", "s2", "--controller", "mpc", "--out", str(out)]) == 0
    )
    record = json.loads((out / "record.json").read_text())
    assert record["outputs"]["tripinfo"] == "tripinfo.xml"
    assert record["outputs"]["edgedata"] == "edgedata.xml"
    assert not (out / "run.traffic.add.xml").exists()
    trips = ET.parse(out / "tripinfo.xml").getroot().findall("tripinfo")
    assert len(trips) == 5  # leader and 4 followers, still driving at the end (unfinished)
    traffic = record["traffic"]
    assert traffic["all"]["vehicles"] == 5 and traffic["platoon"]["vehicles"] == 5
    co2_g = sum(float(t.find("emissions").get("CO2_abs")) for t in trips) / 1000.0
    loss_s = sum(float(t.get("timeLoss")) for t in trips)
    km = sum(float(t.get("routeLength")) for t in trips) / 1000.0
    assert traffic["all"]["co2_g"] == pytest.approx(co2_g, rel=1e-12) and co2_g > 0
    assert traffic["all"]["total_time_loss_s"] == pytest.approx(loss_s, abs=1e-9)
    # 5 vehicles at about 15 m/s for 15 s (the leader starts 4 x 20 m ahead): ~1.1 km in all
    assert km == pytest.approx(traffic["all"]["distance_km"]) and 0.9 < km < 1.3
    # edgeData on the 1 s grid; the record's row: the window's intervals (from the first
    # boundary at or after control start), SUMO's flow weighted by the intervals' lengths
    window = traffic["window"]
    assert record["placement"]["t0_sumo_s"] <= window["begin_s"]
    assert window["begin_s"] < record["placement"]["t0_sumo_s"] + 1.0
    flow_s = span_s = 0.0
    for interval in ET.parse(out / "edgedata.xml").getroot().findall("interval"):
        begin, end = float(interval.get("begin")), float(interval.get("end"))
        if begin >= window["begin_s"] - 1e-9 and end <= window["end_s"] + 1e-9:
            (edge,) = interval.findall("edge")
            assert edge.get("id") == "road"
            flow_s += float(edge.get("flow", 0.0)) * (end - begin)
            span_s += end - begin
    assert span_s == pytest.approx(window["end_s"] - window["begin_s"])
    assert traffic["edges"][0]["edge"] == "road"
    assert traffic["edges"][0]["flow_veh_per_h"] == pytest.approx(flow_s / span_s)
    assert traffic["platoon_in_window"] == 5 and traffic["background_collisions"] == 0


@pytest.mark.sumo
def test_batch_with_reference_run(tmp_path):
    """reference_run: true adds one no-platoon reference per seed: the followers driven by
    SUMO's Krauss natively (no command ever sent), its tripinfo KPIs in the record."""
    import json

    from perl_sumo.cli import main

    cfg = tmp_path / "s.yaml"
    cfg.write_text(f"""scenarios:
  s2:
    duration_s: 10.0
    leader: {{profile: constant, speed_mps: 15.0}}
    sumo: {{sumocfg: {STRAIGHT_CFG}}}
experiments:
  ref: {{scenarios: [s2], controllers: [mpc], errors: [affine], seeds: [0, 1], reference_run: true}}
""")
    out = tmp_path / "out"
    assert main(["batch", str(cfg), "--out", str(out)]) == 0
    records = [json.loads(p.read_text()) for p in sorted(out.glob("runs/*/record.json"))]
    refs = [r for r in records if r["controller"] == "reference"]
    assert sorted(r["seed"] for r in refs) == [0, 1] and len(records) == 4
    for ref in refs:
        assert ref["status"] == "ok" and ref["error"] == "none"
        # SUMO's defaults, with the followers' speedFactor of every controller
        assert ref["baseline_vtype"] == {"carFollowModel": "Krauss", "speedFactor": "1.2"}
        trips = ET.parse(out / "runs" / ref["run_id"] / "tripinfo.xml").getroot()
        vtypes = {t.get("id"): t.get("vType") for t in trips.findall("tripinfo")}
        assert len(vtypes) == 5 and sum(v == "perl_Krauss" for v in vtypes.values()) == 4
        assert ref["traffic"]["all"]["vehicles"] == 5
    assert main(["report", str(out)]) == 0
    assert (out / "report" / "traffic.md").exists()


# The measurement window (from control start): every-edge edgeData, hand-computed values.

PERIOD_S = 5.0
CONTROL_START_S = 24.0  # the window begins at the next 5 s boundary: 25 s
WINDOW_S = 91.0  # and ends at the last boundary by 24 + 91 = 115 s


@pytest.fixture(scope="module")
def window_run(tmp_path_factory):
    """The ten cars of test_traffic_kpis (one every 10 s from 0 s, 50 s on the road each at
    20 m/s) and a car departing at 280 s, still driving at the end (300 s)."""
    folder = tmp_path_factory.mktemp("window")
    net = _straight_road(folder)
    routes = folder / "road.rou.xml"
    routes.write_text(
        '<routes><vType id="ideal" sigma="0" speedFactor="1" speedDev="0"/>'
        '<route id="r" edges="road"/>'
        f'<flow id="f" type="ideal" route="r" begin="0" period="{HEADWAY_S}" number="{N_FLOW}"'
        ' departPos="0" departSpeed="max"/>'
        '<vehicle id="late" type="ideal" route="r" depart="280" departPos="0"'
        ' departSpeed="max"/></routes>'
    )
    request = TrafficOutputs(network=True, period_s=PERIOD_S)
    emissions = folder / "emissions.xml"
    files = _run(folder, net, routes, request, 300.0, "--emission-output", str(emissions))
    return files, emissions


def test_window_kpis_against_hand_values(window_run):
    files, emission_output = window_run
    window = measurement_window(mean_data_table(files.netdata), CONTROL_START_S, WINDOW_S)
    assert window == (25.0, 115.0)
    kpis = window_kpis(files.netdata, window, files.netemissions, sections=["road"])
    # car k is on the road during [10k, 10k + 50] s: its time inside [25, 115] is
    # 25, 35, 45, 50, 50, 50, 50, 45, 35, 25 s for k = 0..9: 410 vehicle-seconds
    assert kpis["time_spent_s"] == pytest.approx(410.0, abs=N_FLOW * DT_S)
    assert kpis["distance_km"] == pytest.approx(410.0 * SPEED_MPS / 1000.0, rel=2e-3)
    assert kpis["mean_speed_mps"] == pytest.approx(SPEED_MPS, rel=1e-3)
    assert kpis["time_loss_s"] < N_FLOW * DT_S  # the empty road loses no time
    # cars 0..6 reach the road's end at 50, 60, ..., 110 s: 7 in 90 s = 280 veh/h
    assert kpis["flow_road_veh_per_h"] == pytest.approx(7 / 90.0 * 3600.0)
    # CO2: SUMO's per-step emission output [mg/s] summed over the window's steps
    co2_mg = 0.0
    for step in ET.parse(emission_output).getroot().iter("timestep"):
        if window[0] <= float(step.get("time")) < window[1]:
            co2_mg += sum(float(v.get("CO2")) for v in step.iter("vehicle")) * DT_S
    assert kpis["co2_g"] == pytest.approx(co2_mg / 1000.0, rel=1e-2)
    # the window's trips: departed at or after 25 s (cars 3..9) or still driving (late)
    ids = window_trip_ids(trip_table(files.tripinfo), window[0])
    assert sorted(ids) == sorted([f"f.{k}" for k in range(3, N_FLOW)] + ["late"])


def test_whole_run_window_ends_at_the_last_interval(window_run):
    files, _ = window_run
    table = mean_data_table(files.netdata)
    assert measurement_window(table, 0.0, None) == (0.0, 300.0)
    kpis = window_kpis(files.netdata, (0.0, 300.0))
    # every car's whole trip: ten of 50 s and the late car's 20 s
    assert kpis["time_spent_s"] == pytest.approx(10 * LENGTH_M / SPEED_MPS + 20.0, abs=1.2)


def test_window_on_a_grid_by_hand():
    grid = pd.DataFrame({"begin_s": [0.0, 1.0, 2.0, 3.0], "end_s": [1.0, 2.0, 3.0, 3.4]})
    assert measurement_window(grid, 0.5, None) == (1.0, 3.4)  # to the close's partial interval
    assert measurement_window(grid, 1.0, 1.5) == (1.0, 2.0)
    with pytest.raises(ConfigError, match=r"at or after 3\.5 s"):
        measurement_window(grid, 3.5, None)
    with pytest.raises(ConfigError, match="no whole edgeData interval"):
        measurement_window(grid, 0.5, 0.2)
