"""CAV traffic in SUMO: the reference run at share 0, a route-file platoon that forms by
catching up, and a learner kept across platoon changes (SUMO 1.28 through libsumo)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from perl_sumo.experiments.cav_control import CavTraffic
from perl_sumo.experiments.cav_traffic import run_cav_traffic
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.sumo_block import CavConfig
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.cavs import baseline_vtype_file
from perl_sumo.sim.sumo.command import SumoRun, sumo_args

ROOT = Path(__file__).resolve().parents[1]
CORRIDOR = ROOT / "sumo_scenarios" / "corridor"
CONFIG = load_config(ROOT / "scenarios.yaml")


def corridor(cavs: CavConfig, depart_s: float, duration_s: float, sumocfg: Path | None = None):
    scenario = CONFIG.scenarios["corridor"]
    sumo = dataclasses.replace(
        scenario.sumo,
        sumocfg=str(sumocfg or CORRIDOR / "corridor.sumocfg"),
        depart_s=depart_s,
        cavs=cavs,
    )
    return dataclasses.replace(scenario, duration_s=duration_s, sumo=sumo)


def fcd_body(path: Path) -> list[str]:
    """The FCD output without its header (time stamp, file names)."""
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("<fcd-export"))
    return lines[start:]


def test_share_0_is_the_reference_run(tmp_path):
    scenario = corridor(CavConfig(share=0.0), 10.0, 10.0)
    result = run_cav_traffic(
        scenario, "mpc+q", CONFIG.errors["affine"], seed=3, fcd_path=tmp_path / "cav.xml"
    )
    assert result.status == "ok" and result.steps.empty and result.events.empty
    assert result.metrics["departed"] > 20 and result.metrics["cavs"] == 0
    backend = SumoBackend()  # SUMO alone, the same command line
    backend.start(
        sumo_args(Path(scenario.sumo.sumocfg), 0.1, SumoRun(seed=3), tmp_path / "ref.xml")
    )
    try:
        for _ in range(200):
            backend.step()
    finally:
        backend.close()
    assert fcd_body(tmp_path / "cav.xml") == fcd_body(tmp_path / "ref.xml")


ROUTES = """<routes>
  <vType id="car" vClass="passenger" sigma="0.5" speedDev="0.1"/>
  <vType id="rf" vClass="passenger" length="5.00" minGap="2.50" accel="3.00" decel="5.00"
         emergencyDecel="9.00" sigma="0" speedFactor="1" speedDev="0" color="red"/>
  <route id="through" edges="main_0 main_accel main_1 main_decel main_2"/>
  <flow id="bg" type="car" route="through" begin="0" end="200" vehsPerHour="1200"
        departLane="2" departSpeed="max"/>
{vehicles}
</routes>
"""


def route_file_platoon(tmp_path: Path) -> Path:
    """The corridor with five ``rf`` vehicles 2 s apart on the rightmost lane (gaps of 50 m
    and more, beyond the take-over's 25 m) beside background traffic on the left lane."""
    vehicles = "\n".join(
        f'  <vehicle id="p{i}" type="rf" route="through" depart="{2 * i + 20}" departLane="0" '
        f'departSpeed="25"/>'
        for i in range(5)
    )
    return route_file(tmp_path, ROUTES.format(vehicles=vehicles))


def route_file(tmp_path: Path, routes: str) -> Path:
    """A configuration of the corridor's network with ``routes``."""
    (tmp_path / "rf.rou.xml").write_text(routes)
    cfg = tmp_path / "rf.sumocfg"
    cfg.write_text(
        f"""<configuration><input><net-file value="{CORRIDOR / "corridor.net.xml"}"/>
        <route-files value="rf.rou.xml"/></input>
        <processing><step-method.ballistic value="true"/><time-to-teleport value="-1"/>
        </processing></configuration>"""
    )
    return cfg


def test_a_route_file_platoon_that_starts_unformed_forms(tmp_path):
    cavs = CavConfig(vtypes=("rf",), catchup_dist_m=100.0)
    scenario = corridor(cavs, 20.0, 80.0, route_file_platoon(tmp_path))
    result = run_cav_traffic(scenario, "mpc+q", CONFIG.errors["none"], seed=0)
    assert result.status == "ok" and result.metrics["cav_collisions"] == 0
    steps = result.steps
    first = steps[steps.time_s == steps.time_s.min() + 0.0]
    assert set(steps.vehicle_id) == {f"p{i}" for i in range(5)}
    last = steps[steps.time_s == steps.time_s.max()].set_index("vehicle_id")
    assert last.platoon_id.nunique() == 1 and last.platoon_id.iloc[0] != ""
    assert list(last.sort_values("p_m", ascending=False).index) == [f"p{i}" for i in range(5)]
    assert sorted(last.role) == ["follower"] * 4 + ["leader"]
    gaps = last.loc[[f"p{i}" for i in range(1, 5)], "gap_m"].to_numpy()
    desired = scenario.spacing_m - 5.0  # front-to-front spacing minus the rf length
    assert np.all(np.abs(gaps - desired) < 2.0), gaps
    assert len(first) >= 1 and first.role.iloc[0] == "free"  # it did not start formed
    kinds = result.events.kind.tolist()
    assert kinds.count("join") >= 4 and kinds.count("joined") >= 4


def two_platoons(tmp_path: Path) -> Path:
    """Platoon vehicles p0, p1 (at most 28 m/s) and, 10 s behind, q0, q1 (at most 33 m/s) on
    the rightmost lane, no other traffic: q0 + q1 catch up with p0 + p1 and join them."""
    vehicles = "\n".join(
        [
            '  <vType id="fast" vClass="passenger" length="5.00" minGap="2.50" accel="3.00"'
            ' decel="5.00" emergencyDecel="9.00" sigma="0" speedDev="0" maxSpeed="33"/>',
            *(
                f'  <vehicle id="{vid}" type="{vtype}" route="through" depart="{t}" '
                f'departLane="0" departSpeed="25"/>'
                for vid, vtype, t in (
                    ("p0", "rf", 20),
                    ("p1", "rf", 21),
                    ("q0", "fast", 30),
                    ("q1", "fast", 31),
                )
            ),
        ]
    )
    routes = ROUTES.replace('sigma="0" speedFactor', 'sigma="0" maxSpeed="28" speedFactor')
    no_traffic = routes.replace(routes[routes.index("  <flow") : routes.index("{vehicles}")], "")
    return route_file(tmp_path, no_traffic.format(vehicles=vehicles))


def test_a_learner_keeps_its_state_across_a_platoon_change(tmp_path):
    cavs = CavConfig(vtypes=("rf", "fast"), catchup_dist_m=100.0)
    scenario = corridor(cavs, 20.0, 100.0, two_platoons(tmp_path))
    backend = SumoBackend()
    cav = CavTraffic(scenario, "mpc+q", CONFIG.errors["affine"], 0, backend)
    backend.start(sumo_args(Path(scenario.sumo.sumocfg), 0.1, SumoRun(seed=0), None))
    seen: dict[str, tuple[str, int, np.ndarray]] = {}  # vehicle -> last platoon, learner, q
    carried = []
    try:
        for k in range(1200):
            cav.step(round(k * 0.1, 9))
            for vid, pid in cav.manager.of.items():
                own = cav.vehicles.get(vid)
                if own is None or cav.manager.role(vid) not in ("follower", "joining"):
                    continue
                q = own.residual.q.copy()
                before = seen.get(vid)
                if before is not None and before[0] != pid:
                    carried.append((vid, before, (pid, id(own.residual), q)))
                seen[vid] = (pid, id(own.residual), q)
            backend.step()
    finally:
        backend.close()
    assert [vid for vid, *_ in carried] == ["q1"]  # q1 moved with q0 into p0's platoon
    _, (pid_a, learner_a, q_a), (pid_b, learner_b, q_b) = carried[0]
    assert pid_a != pid_b and cav.manager.platoons[pid_b] == ["p0", "p1", "q0", "q1"]
    assert learner_a == learner_b  # the same learner object, keyed by vehicle
    assert np.any(q_a != 0.0)  # it had learnt in its first platoon ...
    assert np.array_equal(q_b, q_a) or np.any(q_b != 0.0)  # ... and kept it in the second
    # the joined platoon's coordinate: every spacing is SUMO's gap plus the predecessor's
    # length (q0's and q1's offsets were fixed again when they came into p0's platoon)
    steps, _ = cav.tables()
    last = steps[steps.time_s == steps.time_s.max()].set_index("vehicle_id")
    p_m = last.loc[["p0", "p1", "q0", "q1"], "p_m"].to_numpy()
    gaps = last.loc[["p1", "q0", "q1"], "gap_m"].to_numpy()
    assert np.allclose(p_m[:-1] - p_m[1:], gaps + 5.0, atol=1e-3)


def test_the_cacc_baseline_draws_the_same_cavs_and_drives_them_with_sumos_cacc(tmp_path):
    scenario = corridor(CavConfig(share=0.5), 0.0, 30.0)
    sumocfg = Path(scenario.sumo.sumocfg)
    drawn = {}
    for controller in ("mpc", "sumo:cacc"):
        backend = SumoBackend()
        cav = CavTraffic(scenario, controller, CONFIG.errors["none"], 4, backend)
        vtype_file = None
        if cav.baseline is not None:
            vtype_file = baseline_vtype_file(scenario, cav.baseline, sumocfg, tmp_path)
        backend.start(sumo_args(sumocfg, 0.1, SumoRun(seed=4), None, vtype_file))
        try:
            for k in range(300):
                cav.step(round(k * 0.1, 9))
                backend.step()
            types = {backend.api.vehicle.getTypeID(v) for v in cav.fleet.ids}
        finally:
            backend.close()
        drawn[controller] = (set(cav.fleet.drawn_ids), types, cav.manager.platoons)
        if controller == "sumo:cacc":
            assert types == {"perl_CACC"} and cav.manager.events == []
            assert 'carFollowModel="CACC"' in vtype_file.read_text()
    assert drawn["mpc"][0] == drawn["sumo:cacc"][0] and len(drawn["mpc"][0]) > 10
    assert drawn["mpc"][1] == {"cav"}


def test_a_member_leaves_at_the_off_ramp_and_the_one_behind_rejoins(tmp_path):
    """p0 and p2 drive through, p1 between them leaves at the off-ramp (no other traffic)."""
    vehicles = "\n".join(
        [
            '  <route id="exit" edges="main_0 main_accel main_1 main_decel off_ramp"/>',
            *(
                f'  <vehicle id="p{i}" type="rf" route="{route}" depart="{20 + i}" '
                f'departLane="0" departSpeed="25"/>'
                for i, route in enumerate(("through", "exit", "through"))
            ),
        ]
    )
    routes = ROUTES.replace(ROUTES[ROUTES.index("  <flow") : ROUTES.index("{vehicles}")], "")
    sumocfg = route_file(tmp_path, routes.format(vehicles=vehicles))
    scenario = corridor(CavConfig(vtypes=("rf",), catchup_dist_m=100.0), 20.0, 130.0, sumocfg)
    result = run_cav_traffic(scenario, "mpc+q", CONFIG.errors["none"], seed=0)
    assert result.status == "ok" and result.metrics["cav_collisions"] == 0
    events = result.events
    leave = events[events.kind == "leave"]
    assert list(leave.vehicle) == ["p1"]
    split = events[(events.kind == "split") & (events.time_s == leave.time_s.iloc[0])]
    assert list(split.vehicle) == ["p2"] and list(split.reason) == ["leave"]
    after = events[events.time_s > leave.time_s.iloc[0]]
    rejoin = after[after.kind == "join"]
    assert list(rejoin.vehicle) == ["p2"]  # behind p0 again, once p1 is off the lane
    formed = after[(after.kind == "form") & (after.platoon == rejoin.platoon.iloc[0])]
    assert list(formed.vehicle) == ["p0"]
    joined = after[(after.kind == "joined") & (after.vehicle == "p2")]
    assert list(joined.platoon) == list(rejoin.platoon)
    p1 = result.steps[result.steps.vehicle_id == "p1"]
    on_ramp = p1[p1.lane.str.startswith("off_ramp")]
    assert not on_ramp.empty and set(on_ramp.role) <= {"leaving", "free"}


def test_cav_traffic_refuses_what_it_cannot_run_in_one_line(tmp_path):
    from perl_sumo.errors import ConfigError
    from perl_sumo.scenario.schema import ErrorModel

    scenario = corridor(CavConfig(share=0.1), 0.0, 1.0)
    cases = [
        (scenario, "mpc+oracle", CONFIG.errors["none"], "not 'mpc+oracle'"),
        (scenario, "mpc", ErrorModel(drift_per_s=(0.0, 0.001, 0.0)), "a constant error"),
        (CONFIG.scenarios["corridor"], "mpc", CONFIG.errors["none"], "needs a sumo block with"),
        (corridor(CavConfig(), 0.0, 1.0, tmp_path / "none.sumocfg"), "mpc", None, "not found"),
    ]
    for case, controller, error, message in cases:
        with pytest.raises(ConfigError, match=re.escape(message)) as err:
            run_cav_traffic(case, controller, error or CONFIG.errors["none"])
        assert "\n" not in str(err.value) and str(err.value).startswith("scenarios.corridor")
