"""Checks of the SUMO scenarios: nets up to date, network structure, and a short corridor run."""

import importlib.util
import itertools
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import sumolib

pytestmark = pytest.mark.sumo

SCENARIOS = Path(__file__).resolve().parent.parent / "sumo_scenarios"
STRAIGHT = SCENARIOS / "straight"
CORRIDOR = SCENARIOS / "corridor"
ARTERIAL = SCENARIOS / "arterial"


def _load_build():
    spec = importlib.util.spec_from_file_location("sumo_scenarios_build", SCENARIOS / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _routes(rou_file):
    return {r.get("id"): r.get("edges").split() for r in ET.parse(rou_file).getroot().iter("route")}


def _connected(net, edges):
    return all(net.getEdge(b) in net.getEdge(a).getOutgoing() for a, b in itertools.pairwise(edges))


def test_committed_nets_match_sources():
    assert _load_build().check() == []


def test_straight_network():
    net = sumolib.net.readNet(str(STRAIGHT / "straight.net.xml"))
    edges = net.getEdges()
    assert all(e.getLaneNumber() == 1 for e in edges)
    assert max(e.getLength() for e in edges) >= 2500
    assert all(e.getSpeed() == pytest.approx(36.0) for e in edges)
    assert not net.getTrafficLights()
    route = _routes(STRAIGHT / "straight.rou.xml")["platoon_route"]
    assert _connected(net, route)
    assert not list(ET.parse(STRAIGHT / "straight.rou.xml").getroot().iter("vehicle"))


def test_corridor_network():
    net = sumolib.net.readNet(str(CORRIDOR / "corridor.net.xml"))
    routes = _routes(CORRIDOR / "corridor.rou.xml")
    main = [net.getEdge(e) for e in routes["platoon_route"]]
    assert all(e.getLaneNumber() >= 3 for e in main)
    assert sum(e.getLength() for e in main) >= 3500
    assert len({round(e.getSpeed(), 2) for e in main}) >= 2
    assert all(_connected(net, edges) for edges in routes.values())
    on_ramp, off_ramp = net.getEdge("on_ramp"), net.getEdge("off_ramp")
    assert on_ramp.getLaneNumber() == off_ramp.getLaneNumber() == 1
    assert set(on_ramp.getOutgoing()) & set(main)  # on-ramp feeds the main carriageway
    path, _ = net.getShortestPath(main[0], off_ramp)
    assert path and path[-1] == off_ramp  # off-ramp reachable from the mainline start


def _run_corridor(out_dir, end=300):
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    out = {k: Path(out_dir) / f"{k}.xml" for k in ("stats", "lanechange", "tripinfo")}
    cmd = [
        sumolib.checkBinary("sumo"),
        "-c",
        "corridor.sumocfg",
        "--end",
        str(end),
        "--no-step-log",
        "--statistic-output",
        str(out["stats"]),
        "--lanechange-output",
        str(out["lanechange"]),
        "--tripinfo-output",
        str(out["tripinfo"]),
        "--tripinfo-output.write-unfinished",
    ]
    subprocess.run(cmd, cwd=CORRIDOR, check=True, capture_output=True, timeout=60)
    return {k: ET.parse(p).getroot() for k, p in out.items()}


def test_corridor_short_run(tmp_path):
    res = _run_corridor(tmp_path)
    stats = res["stats"]
    assert int(stats.find("vehicles").get("inserted")) > 200
    assert stats.find("teleports").get("total") == "0"
    assert stats.find("safety").get("collisions") == "0"
    trips = list(res["tripinfo"].iter("tripinfo"))
    assert {"car", "truck"} <= {t.get("vType") for t in trips}
    assert any(t.get("arrivalLane", "").startswith("off_ramp") for t in trips)
    changes = list(res["lanechange"].iter("change"))
    assert changes
    # ramp traffic merges from the acceleration lane into the main carriageway
    assert any(c.get("id").startswith("ramp_") and c.get("from") == "main_accel_0" for c in changes)


def test_corridor_run_is_deterministic(tmp_path):
    a = _run_corridor(tmp_path / "a", end=120)
    b = _run_corridor(tmp_path / "b", end=120)
    for key in ("tripinfo", "lanechange"):
        assert ET.tostring(a[key]) == ET.tostring(b[key])


def test_arterial_network():
    net = sumolib.net.readNet(str(ARTERIAL / "arterial.net.xml"), withPrograms=True)
    routes = _routes(ARTERIAL / "arterial.rou.xml")
    main = [net.getEdge(e) for e in routes["platoon_route"]]
    assert 2000 <= sum(e.getLength() for e in main) <= 3000
    assert all(e.getLaneNumber() == 2 for e in main)
    assert all(e.getSpeed() == pytest.approx(13.89) for e in main)
    assert all(_connected(net, edges) for edges in routes.values())
    # the platoon's lane 0 goes straight through every intersection
    for a, b in itertools.pairwise(main):
        assert b in {c.getTo() for c in a.getLane(0).getOutgoing()}
    lights = net.getTrafficLights()
    assert len(lights) == 4
    for tls in lights:
        (program,) = tls.getPrograms().values()
        assert 60 <= sum(p.duration for p in program.getPhases()) <= 90
        # side streets: every signalised junction has four approaches
        assert len({c[0].getEdge().getID() for c in tls.getConnections()}) == 4
    assert len({tls.getPrograms()["0"].getOffset() for tls in lights}) == 4  # coordinated offsets


def _run_arterial(out_dir, probe_depart_s=300.0, end=600):
    """The arterial with a ``cav`` probe on platoon_route where the platoon's leader starts."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    probe = Path(out_dir) / "probe.rou.xml"
    probe.write_text(
        f'<routes><vehicle id="probe" type="cav" route="platoon_route" depart="{probe_depart_s}"'
        ' departLane="0" departPos="90" departSpeed="max"/></routes>'
    )
    out = {k: Path(out_dir) / f"{k}.xml" for k in ("stats", "tripinfo")}
    cmd = [
        sumolib.checkBinary("sumo"),
        "-c",
        "arterial.sumocfg",
        "--route-files",
        f"arterial.rou.xml,{probe}",
        "--end",
        str(end),
        "--no-step-log",
        "--statistic-output",
        str(out["stats"]),
        "--tripinfo-output",
        str(out["tripinfo"]),
    ]
    subprocess.run(cmd, cwd=ARTERIAL, check=True, capture_output=True, timeout=60)
    return {k: ET.parse(p).getroot() for k, p in out.items()}


def test_arterial_run_leader_stops_at_red_lights(tmp_path):
    res = _run_arterial(tmp_path)
    stats = res["stats"]
    assert int(stats.find("vehicles").get("inserted")) > 300
    assert stats.find("teleports").get("total") == "0"
    assert stats.find("safety").get("collisions") == "0"
    trips = {t.get("id"): t for t in res["tripinfo"].iter("tripinfo")}
    assert {"car", "truck"} <= {t.get("vType") for t in trips.values()}
    assert any(vid.startswith("n2_") for vid in trips)  # side-street demand arrives
    probe = trips["probe"]  # arrived: it drove the whole arterial
    # SUMO counts a stop (speed < 0.1 m/s) as one waiting episode: it stopped and went again
    assert int(probe.get("waitingCount")) >= 2
    assert float(probe.get("waitingTime")) > 20.0
