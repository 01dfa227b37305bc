"""Signal states recorded from SUMO during a run (issue 19, item 6): ``signals.xml`` (SUMO's
SaveTLSSwitchStates output) in the run folder, listed in the record, and drawn by the road
time-space figure instead of the network's static programme, so an actuated light is drawn as
it switched."""

import json
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import numpy as np
import pandas as pd
import pytest
import sumolib

from perl_sumo.analysis import report_figures
from perl_sumo.analysis.lights import route_signals
from perl_sumo.analysis.road import read_network, road_along
from perl_sumo.analysis.signal_states import RecordedSignal
from perl_sumo.cli import main

pytestmark = pytest.mark.sumo

ACTUATED = (
    '<additional><tlLogic id="L" type="actuated" programID="act" offset="0">'
    '<phase duration="6" minDur="4" maxDur="30" state="Gr"/><phase duration="3" state="yr"/>'
    '<phase duration="6" minDur="4" maxDur="30" state="rG"/><phase duration="3" state="ry"/>'
    "</tlLogic></additional>"
)
"""An actuated programme for L, loaded over the network's static one (10 s G, 3 s y, 12 s r,
offset 7): each green lasts from 4 s (no vehicle) to 30 s (vehicles keep arriving)."""


def _network(folder: Path) -> Path:
    """A two-lane road d (A-L, ~300 m) - e (L-E) with the light L at the end of d: link 0 from
    lane 0, link 1 from lane 1; the static programme of the network as in
    tests/test_road_time_space.py, the actuated one in the configuration's additional file."""
    (folder / "n.nod.xml").write_text(
        '<nodes><node id="A" x="0" y="0"/><node id="L" x="300" y="0" type="traffic_light"/>'
        '<node id="E" x="600" y="0"/></nodes>'
    )
    (folder / "n.edg.xml").write_text(
        '<edges><edge id="d" from="A" to="L" numLanes="2" speed="14"/>'
        '<edge id="e" from="L" to="E" numLanes="2" speed="14"/></edges>'
    )
    (folder / "n.tll.xml").write_text(
        '<tlLogics><tlLogic id="L" type="static" programID="0" offset="7">'
        '<phase duration="10" state="Gr"/><phase duration="3" state="yr"/>'
        '<phase duration="12" state="rG"/></tlLogic></tlLogics>'
    )
    subprocess.run(
        [sumolib.checkBinary("netconvert"), "-n", "n.nod.xml", "-e", "n.edg.xml", "-i",
         "n.tll.xml", "-o", "n.net.xml", "--no-turnarounds"],
        cwd=folder, check=True, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    (folder / "act.add.xml").write_text(ACTUATED)
    (folder / "n.rou.xml").write_text(
        '<routes><vType id="cav" length="5" minGap="2.5" accel="3" decel="5" '
        'emergencyDecel="9" sigma="0" speedFactor="1" speedDev="0"/>'
        '<route id="platoon_route" edges="d e"/></routes>'
    )
    (folder / "n.sumocfg").write_text(
        '<configuration><input><net-file value="n.net.xml"/><route-files value="n.rou.xml"/>'
        '<additional-files value="act.add.xml"/></input><processing>'
        '<step-method.ballistic value="true"/></processing></configuration>'
    )
    return folder / "n.sumocfg"


def test_an_actuated_lights_recorded_states_are_drawn_not_its_static_programme(tmp_path):
    sumocfg = _network(tmp_path)
    yaml = tmp_path / "s.yaml"
    yaml.write_text(f"""scenarios:
  lights:
    duration_s: 40.0
    followers: 2
    spacing_m: 15.0
    leader: {{profile: sumo, speed_mps: 13.0}}
    sumo: {{sumocfg: {sumocfg}}}
""")
    out = tmp_path / "o"
    args = ["run", str(yaml), "--scenario", "lights", "--controller", "mpc", "--error", "none"]
    assert main([*args, "--out", str(out)]) == 0
    record = json.loads((out / "record.json").read_text())
    assert record["outputs"]["signals"] == "signals.xml"
    recorded = [
        (float(e.get("time")), e.get("programID"), e.get("state"))
        for e in ET.parse(out / "signals.xml").getroot()
        if e.tag == "tlsState" and e.get("id") == "L"
    ]
    assert recorded[0][0] == 0.0 and {p for _, p, _ in recorded} == {"act"}  # the actuated one
    link0 = [(t, s[0]) for t, _, s in recorded]
    # the static programme would have switched at 7, 17, 20, 32, ... s: the actuated one did not
    net = read_network(tmp_path / "n.net.xml")
    road = road_along(net, ("d", "e"))
    (static,) = route_signals(net, road, {"d": 0})
    assert static.phases == ((10.0, "G"), (3.0, "y"), (12.0, "r"))
    t = np.array([t for t, _ in link0])
    assert (static.states(t + 0.05) != np.array([s for _, s in link0])).any()
    # the figure code draws the recorded states
    steps = pd.read_parquet(out / "steps.parquet")
    _, _, signals = report_figures.runs_on_road({"mpc": (out, record, steps)}, [tmp_path])
    (drawn,) = signals["mpc"]
    assert isinstance(drawn, RecordedSignal)
    assert (drawn.tls, drawn.link_index) == ("L", 0)
    assert drawn.road_pos_m == pytest.approx(static.road_pos_m)
    assert drawn.switches == tuple(link0)
    between = np.r_[t + 0.05, t[1:] - 0.05]  # just after each switch, and just before the next
    expected = [s for _, s in link0] + [s for _, s in link0[:-1]]
    assert "".join(drawn.states(between)) == "".join(expected)
    figure = report_figures.road_time_space_of_runs(
        {"mpc": (out, record, steps)}, "t", tmp_path / "f.png", [tmp_path]
    )
    assert figure.stat().st_size > 10_000


def test_a_run_on_a_network_without_lights_writes_no_signal_states(tmp_path):
    straight = Path(__file__).resolve().parents[1] / "sumo_scenarios" / "straight"
    yaml = tmp_path / "s.yaml"
    yaml.write_text(f"""scenarios:
  road:
    duration_s: 2.0
    leader: {{profile: constant, speed_mps: 20.0}}
    sumo: {{sumocfg: {straight / "straight.sumocfg"}}}
""")
    args = ["run", str(yaml), "--scenario", "road", "--controller", "mpc", "--error", "none"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 0
    record = json.loads((tmp_path / "o" / "record.json").read_text())
    assert "signals" not in record["outputs"]
    assert not (tmp_path / "o" / "signals.xml").exists()
