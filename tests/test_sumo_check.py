"""Validation of a user's own SUMO corridor before SUMO starts: one exact message per failure."""

import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import sumolib

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.check import check_sumo_scenario as check
from perl_sumo.sim.sumo.demand import Demand, flow_vehicle, matching_indices, read_demand
from perl_sumo.sim.sumo.files import parse_time

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "sumo_scenarios"
DATA = Path(__file__).resolve().parent / "data" / "user_corridor"
W = "s.yaml: scenarios.mine.sumo"


@pytest.fixture(scope="session")
def uc(tmp_path_factory):
    """A copy of tests/data/user_corridor with uc.net.xml built by netconvert."""
    folder = tmp_path_factory.mktemp("user_corridor").resolve()
    for src in DATA.iterdir():
        shutil.copy(src, folder / src.name)
    cmd = [
        sumolib.checkBinary("netconvert"),
        "-n",
        "uc.nod.xml",
        "-e",
        "uc.edg.xml",
        "-x",
        "uc.con.xml",
        "--no-turnarounds",
        "true",
        "--xml-validation",
        "never",
        "-o",
        "uc.net.xml",
    ]
    subprocess.run(cmd, cwd=folder, check=True, capture_output=True, timeout=60)
    return folder


def _bad(uc, n=3, length=0.0, **fields):
    """Check ``fields`` against uc_bad.sumocfg; return the message."""
    with pytest.raises(ConfigError) as info:
        check(SumoScenario(sumocfg="uc_bad.sumocfg", **fields), uc, n, W, platoon_length_m=length)
    message = str(info.value)
    assert "\n" not in message and message.startswith(W + ".")
    return message


def _cfg(folder, text):
    path = folder / "my.sumocfg"
    path.write_text(f"<configuration>{text}</configuration>")
    return path


# ---------------------------------------------------------------------------------- passing


def test_shipped_scenarios_pass():
    for name in ("straight", "corridor"):
        files = check(
            SumoScenario(sumocfg=f"{name}/{name}.sumocfg"),
            SCENARIOS,
            4,
            W,
            platoon_length_m=4 * 20.0 + 10.0,
        )
        assert files.sumocfg == SCENARIOS / name / f"{name}.sumocfg"
        assert files.net == SCENARIOS / name / f"{name}.net.xml"
        assert files.route_files == (SCENARIOS / name / f"{name}.rou.xml",)
        assert (files.begin_s, files.end_s) == (0.0, None)
        assert (files.leader, files.followers) == ("", ())


def test_shipped_corridor_takeover_of_flow_vehicles():
    # main_car: 2340 veh/h, so main_car.k is due at k * 1.538 s; main_car.7 at 10.8 s
    sumo = SumoScenario(
        sumocfg="corridor/corridor.sumocfg",
        leader="main_car.3",
        follower_prefix="main_car",
        depart_s=30.0,
    )
    files = check(sumo, SCENARIOS, 4, W)
    assert files.leader == "main_car.3"
    assert files.followers == ("main_car.4", "main_car.5", "main_car.6", "main_car.7")
    sumo = SumoScenario(
        sumocfg="corridor/corridor.sumocfg",
        leader="main_car.0",
        followers=("main_truck.0", "ramp_car.2"),
        depart_s=15.0,
    )
    assert check(sumo, SCENARIOS, 2, W).followers == ("main_truck.0", "ramp_car.2")


def test_user_corridor_passes(uc):
    files = check(
        SumoScenario(sumocfg=str(uc / "uc.sumocfg"), route="main"),
        Path("/"),
        3,
        W,
        platoon_length_m=70.0,
    )
    assert files.route_files == (uc / "uc.rou.xml",) and (files.begin_s, files.end_s) == (0, 100)
    files = check(
        SumoScenario(
            sumocfg="uc_bad.sumocfg",
            leader="lead",
            followers=("p1", "p2", "t1", "fl.1", "rnd.2"),
            depart_s=10.0,
        ),
        uc,
        5,
        W,
    )
    assert files.route_files == (uc / "uc.rou.xml", uc / "uc_bad.rou.xml")
    assert files.followers == ("p1", "p2", "t1", "fl.1", "rnd.2")
    files = check(
        SumoScenario(sumocfg="uc.sumocfg", leader="fl.0", follower_prefix="fl", depart_s=35.0),
        uc,
        3,
        W,
    )
    assert files.followers == ("fl.1", "fl.2", "fl.3")
    files = check(
        SumoScenario(sumocfg="uc.sumocfg", leader="lead", follower_prefix="", followers=("rnd.0",)),
        uc,
        1,
        W,
    )  # random: its earliest departure
    assert files.followers == ("rnd.0",)


def test_user_corridor_takeover_by_vtype(uc):
    files = check(
        SumoScenario(sumocfg="uc.sumocfg", leader="lead", follower_vtype="cav", depart_s=10.0),
        uc,
        4,
        W,
    )
    assert files.followers == ("fl.0", "p1", "p2", "t1")  # not the coach c1 (1.5 s)
    files = check(
        SumoScenario(sumocfg="uc.sumocfg", leader="p2", follower_vtype="cav", depart_s=35.0),
        uc,
        4,
        W,
    )  # flow vehicles, in departure order
    assert files.followers == ("t1", "fl.1", "rnd.0", "fl.2")
    files = check(
        SumoScenario(sumocfg="uc.sumocfg", leader="lead", follower_vtype="coach", depart_s=10.0),
        uc,
        1,
        W,
    )
    assert files.followers == ("c1",)


# ---------------------------------------------------------------------------------- files


def test_missing_sumocfg(tmp_path):
    with pytest.raises(ConfigError) as info:
        check(SumoScenario(sumocfg="nope/my.sumocfg"), tmp_path, 3, W)
    assert str(info.value) == f"{W}.sumocfg: file not found: {tmp_path / 'nope' / 'my.sumocfg'}"


def test_sumocfg_not_xml(tmp_path):
    (tmp_path / "my.sumocfg").write_text("<configuration><input></configuration>")
    with pytest.raises(ConfigError) as info:
        check(SumoScenario(sumocfg="my.sumocfg"), tmp_path, 3, W)
    assert str(info.value) == (
        f"{W}.sumocfg: {tmp_path / 'my.sumocfg'} is not valid XML "
        f"(mismatched tag: line 1, column 24)"
    )


def test_sumocfg_without_net_file(tmp_path):
    cfg = _cfg(tmp_path, '<input><route-files value="a.rou.xml"/></input>')
    with pytest.raises(ConfigError) as info:
        check(SumoScenario(sumocfg="my.sumocfg"), tmp_path, 3, W)
    assert str(info.value) == f"{W}.sumocfg: {cfg} names no net-file"


def test_missing_net_file(tmp_path):
    cfg = _cfg(tmp_path, '<input><net-file value="sub/gone.net.xml"/></input>')
    with pytest.raises(ConfigError) as info:
        check(SumoScenario(sumocfg="my.sumocfg"), tmp_path, 3, W)
    assert str(info.value) == (
        f"{W}.sumocfg: net-file not found: {tmp_path / 'sub' / 'gone.net.xml'} (named in {cfg})"
    )


def test_missing_route_file(uc, tmp_path):
    cfg = _cfg(
        tmp_path,
        f'<net-file value="{uc / "uc.net.xml"}"/>'
        f'<route-files value="{uc / "uc.rou.xml"},gone.rou.xml"/>',
    )
    with pytest.raises(ConfigError) as info:
        check(SumoScenario(sumocfg=str(cfg)), uc, 3, W)
    assert str(info.value) == (
        f"{W}.sumocfg: route-files not found: {tmp_path / 'gone.rou.xml'} (named in {cfg})"
    )


def test_missing_additional_file(uc, tmp_path):
    cfg = _cfg(
        tmp_path,
        f'<net-file value="{uc / "uc.net.xml"}"/><additional-files value="types.add.xml"/>',
    )
    with pytest.raises(ConfigError) as info:
        check(SumoScenario(sumocfg=str(cfg)), uc, 3, W)
    assert str(info.value) == (
        f"{W}.sumocfg: additional-files not found: {tmp_path / 'types.add.xml'} (named in {cfg})"
    )


def test_route_file_not_xml(uc, tmp_path):
    (tmp_path / "a.rou.xml").write_text("<routes><vType id='x'></routes>")
    cfg = _cfg(tmp_path, f'<net-file value="{uc / "uc.net.xml"}"/><route-files value="a.rou.xml"/>')
    with pytest.raises(ConfigError) as info:
        check(SumoScenario(sumocfg=str(cfg)), uc, 3, W)
    assert str(info.value) == (
        f"{W}.sumocfg: {tmp_path / 'a.rou.xml'} is not valid XML "
        f"(mismatched tag: line 1, column 24)"
    )


def test_depart_s_outside_the_configuration(uc):
    assert _bad(uc, depart_s=100.0) == (
        f"{W}.depart_s: 100 s is outside the time range [0, 100) s of {uc / 'uc_bad.sumocfg'}"
    )


# ---------------------------------------------------------------------------------- insertion


def test_unknown_route(uc):
    assert _bad(uc, route="mian") == (
        f"{W}.route: route 'mian' is not defined in uc.rou.xml, uc_bad.rou.xml "
        f"(did you mean 'main'?)"
    )


def test_unknown_vtype(uc):
    assert _bad(uc, route="main", vtype="bus") == (
        f"{W}.vtype: vType 'bus' is not defined in uc.rou.xml, uc_bad.rou.xml (defined: cav, coach)"
    )


def test_route_edge_not_in_network(uc):
    assert _bad(uc, route="ghost_edge") == (
        f"{W}.route: edge 'nowhere' of route 'ghost_edge' is not in the network {uc / 'uc.net.xml'}"
    )


def test_route_edge_disallows_the_vclass(uc):
    assert _bad(uc, route="to_bus_only") == (
        f"{W}.route: edge 'bus_only' of route 'to_bus_only' does not allow vClass 'passenger' "
        f"(vType 'cav')"
    )
    # a bus may use it
    check(SumoScenario(sumocfg="uc_bad.sumocfg", route="to_bus_only", vtype="coach"), uc, 3, W)


def test_route_edges_not_connected(uc):
    assert _bad(uc, route="gap") == (
        f"{W}.route: edges 'ab' and 'island' of route 'gap' are not connected"
    )


def test_route_needs_a_lane_change(uc):
    assert _bad(uc, route="lanes") == (
        f"{W}.route: with lane changes off the platoon cannot leave edge 'two' for edge 'one' "
        f"of route 'lanes': no connection from lane two_0 (reached from lane 0 of 'two') for "
        f"vClass 'passenger'"
    )
    check(SumoScenario(sumocfg="uc_bad.sumocfg", route="lanes"), uc, 3, W, depart_lane=1)


def test_first_edge_too_short(uc):
    assert _bad(uc, route="main", length=310.0) == (
        f"{W}.route: first edge 'ab' of route 'main' is 300.0 m long, shorter than the platoon "
        f"(310.0 m)"
    )


def test_depart_pos_beyond_first_edge(uc):
    assert _bad(uc, route="main", depart_pos_m=400.0) == (
        f"{W}.depart_pos_m: 400 m is beyond the end of edge 'ab' (300.0 m), the first edge of "
        f"route 'main'"
    )


# ---------------------------------------------------------------------------------- take-over


def test_unknown_leader(uc):
    assert _bad(uc, leader="leed", follower_prefix="p") == (
        f"{W}.leader: vehicle 'leed' is not defined in uc.rou.xml, uc_bad.rou.xml (no "
        f"<vehicle>, <trip> or <flow> makes it) (did you mean 'lead'?)"
    )


def test_unknown_follower(uc):
    assert _bad(uc, leader="lead", followers=("p1", "zz9"), n=2, depart_s=5.0) == (
        f"{W}.followers[1]: vehicle 'zz9' is not defined in uc.rou.xml, uc_bad.rou.xml (no "
        f"<vehicle>, <trip> or <flow> makes it) (defined: bus_rider, c1, fl.N, late, lead, p1, "
        f"p2, rnd.N, stranded, t1)"
    )


def test_flow_vehicle_never_made(uc):
    assert _bad(uc, leader="fl.5", follower_prefix="p") == (
        f"{W}.leader: vehicle 'fl.5' is never made: flow 'fl' makes 5 vehicles (fl.0 to fl.4) "
        f"in uc.rou.xml"
    )
    assert _bad(uc, leader="rnd.3", follower_prefix="p") == (
        f"{W}.leader: vehicle 'rnd.3' is never made: flow 'rnd' makes 3 vehicles (rnd.0 to "
        f"rnd.2) in uc.rou.xml"
    )


def test_follower_departs_after_the_end(uc):
    assert _bad(uc, leader="lead", followers=("p1", "late"), n=2, depart_s=10.0) == (
        f"{W}.followers[1]: vehicle 'late' never departs: it departs at 150 s, not before the "
        f"end 100 s of uc_bad.sumocfg"
    )


def test_follower_departs_after_the_takeover(uc):
    assert _bad(uc, leader="lead", followers=("p1", "fl.2"), n=2, depart_s=10.0) == (
        f"{W}.followers[1]: vehicle 'fl.2' (flow 'fl') departs at 20 s, after the take-over time "
        f"depart_s = 10 s"
    )


def test_vehicle_before_the_begin_is_discarded(uc, tmp_path):
    cfg = _cfg(
        tmp_path,
        f'<net-file value="{uc / "uc.net.xml"}"/>'
        f'<route-files value="{uc / "uc.rou.xml"}"/><begin value="0:20"/>',
    )
    with pytest.raises(ConfigError) as info:
        check(
            SumoScenario(sumocfg=str(cfg), leader="fl.0", followers=("p1",), depart_s=25.0),
            uc,
            1,
            W,
        )
    assert str(info.value) == (
        f"{W}.followers[0]: vehicle 'p1' departs at 1 s, before the "
        f"begin 20 s of my.sumocfg, so SUMO discards it and it never "
        f"departs"
    )


def test_too_few_prefix_matches(uc):
    assert _bad(uc, leader="lead", follower_prefix="p", n=3, depart_s=10.0) == (
        f"{W}.follower_prefix: 2 vehicles other than the leader start with 'p' and depart "
        f"between the leader (0 s) and depart_s (10 s); need 3 followers"
    )


def test_too_few_vtype_matches(uc):
    assert _bad(uc, leader="lead", follower_vtype="coach", n=2, depart_s=10.0) == (
        f"{W}.follower_vtype: 1 vehicle other than the leader has vType 'coach' and departs "
        f"between the leader (0 s) and depart_s (10 s); need 2 followers"
    )
    assert _bad(uc, leader="c1", follower_vtype="coach", n=1, depart_s=10.0) == (
        f"{W}.follower_vtype: 0 vehicles other than the leader have vType 'coach' and depart "
        f"between the leader (1.5 s) and depart_s (10 s); need 1 followers"
    )


def test_unknown_follower_vtype(uc, tmp_path):
    assert _bad(uc, leader="lead", follower_vtype="caw", n=2, depart_s=10.0) == (
        f"{W}.follower_vtype: vType 'caw' is not defined in uc.rou.xml, uc_bad.rou.xml (did you "
        f"mean 'cav'?)"
    )
    (tmp_path / "mix.rou.xml").write_text(
        '<routes><vTypeDistribution id="mix"><vType id="m1"/></vTypeDistribution></routes>'
    )
    cfg = _cfg(
        tmp_path,
        f'<net-file value="{uc / "uc.net.xml"}"/>'
        f'<route-files value="{uc / "uc.rou.xml"},mix.rou.xml"/>',
    )
    with pytest.raises(ConfigError) as info:
        check(SumoScenario(sumocfg=str(cfg), leader="lead", follower_vtype="mix"), uc, 1, W)
    assert str(info.value) == (
        f"{W}.follower_vtype: 'mix' is a vTypeDistribution: SUMO gives "
        f"each of its vehicles one of its member vTypes; name a vType"
    )


def test_followers_route_disallows_the_vclass(uc):
    assert _bad(uc, leader="lead", followers=("bus_rider",), n=1, depart_s=5.0) == (
        f"{W}.followers[0]: edge 'bus_only' of route 'to_bus_only' does not allow vClass "
        f"'passenger' (vehicle 'bus_rider', type 'cav')"
    )


def test_followers_trip_has_no_path(uc):
    assert _bad(uc, leader="lead", followers=("stranded",), n=1, depart_s=5.0) == (
        f"{W}.followers[0]: no path from edge 'ab' to edge 'island' for vClass 'passenger' on "
        f"the trip of vehicle 'stranded' (type 'cav')"
    )


def test_vehicle_named_twice(uc):
    assert _bad(uc, leader="lead", followers=("p1", "lead"), n=2, depart_s=5.0) == (
        f"{W}.followers[1]: vehicle 'lead' is already in the platoon (leader)"
    )


# ---------------------------------------------------------------------------------- flow model

FLOWS = """<routes>
    <route id="main" edges="ab bc cd"/>
    <flow id="vph" route="main" begin="0" end="10" vehsPerHour="1200"/>
    <flow id="per" route="main" begin="1" end="10" period="3"/>
    <flow id="num" route="main" begin="2" end="40" number="4"/>
    <flow id="numper" route="main" begin="3" number="3" period="7"/>
    <flow id="open" route="main" begin="4" period="9"/>
    <flow id="late" route="main" begin="30" end="60" period="5"/>
</routes>"""


@pytest.mark.parametrize("begin", [0.0, 5.0])
def test_flow_model_matches_sumo(uc, tmp_path, begin):
    """The desired departures SUMO gives flow vehicles (depart - departDelay) are predicted."""
    (tmp_path / "f.rou.xml").write_text(FLOWS)
    trips = tmp_path / "trips.xml"
    cmd = [
        sumolib.checkBinary("sumo"),
        "-n",
        str(uc / "uc.net.xml"),
        "-r",
        "f.rou.xml",
        "--begin",
        str(begin),
        "--end",
        "45",
        "--no-step-log",
        "--xml-validation",
        "never",
        "--tripinfo-output",
        str(trips),
        "--tripinfo-output.write-unfinished",
    ]
    subprocess.run(cmd, cwd=tmp_path, check=True, capture_output=True, timeout=60)
    seen = {
        t.get("id"): float(t.get("depart")) - float(t.get("departDelay"))
        for t in ET.parse(trips).getroot().iter("tripinfo")
    }
    demand = Demand()
    read_demand(tmp_path / "f.rou.xml", demand, "k")
    predicted = {}
    for flow in demand.flows.values():
        for k in range(100):
            depart, _ = flow_vehicle(flow, k, begin, 45.0)
            if depart is None or depart >= 45.0:
                break
            predicted[f"{flow.id}.{k}"] = depart
    assert predicted == pytest.approx(seen, abs=1e-6)
    assert len(seen) >= 15


def test_sumo_times_and_prefix_indices():
    assert (
        parse_time("3600", "x") == parse_time("1:00:00", "x") == parse_time("60:00", "x") == 3600.0
    )
    assert parse_time("1:00:00:00", "x") == 86400.0
    with pytest.raises(ConfigError, match=r"^t: 'soon' is not a number$"):
        parse_time("soon", "t")
    gen = matching_indices("f", "f.1")
    assert [next(gen) for _ in range(13)] == [1, *range(10, 20), 100, 101]
    assert list(matching_indices("f", "f.0")) == [0]
    assert list(matching_indices("f", "f.x")) == list(matching_indices("g", "f")) == []
    gen = matching_indices("flow", "fl")
    assert [next(gen) for _ in range(3)] == [0, 1, 2]
