"""The ``simpla`` baseline of CAV traffic: SUMO's simpla with SUMO's CACC at the same share and
seed (SUMO 1.28 through libsumo, each run in a process of its own)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from test_cav_traffic import CONFIG, CORRIDOR, corridor, fcd_body

from perl_sumo.experiments.cav_traffic import run_cav_traffic
from perl_sumo.scenario.sumo_block import CavConfig
from perl_sumo.sim.sumo.simpla import FOLLOWER, ORIGINAL, Simpla, simpla_config, simpla_vtype_xml


def test_simplas_parameters_are_the_scenarios_cav_keys():
    cavs = CavConfig(
        share=0.3,
        max_platoon_size=6,
        catchup_dist_m=80.0,
        join_gap_m=12.5,
        split_gap_m=20.0,
        split_time_s=4.0,
    )
    root = ET.fromstring(simpla_config(corridor(cavs, 0.0, 1.0)))
    values = {e.tag: e.get("value") for e in root if e.tag != "vTypeMap"}
    assert values == {
        "vehicleSelectors": ORIGINAL,
        "maxVehicles": "6",
        "catchupDist": "80",
        "maxPlatoonGap": "12.5",
        "platoonSplitTime": "4",
        "useHeadway": "false",
        "verbosity": "0",
    }
    (vtype_map,) = root.iter("vTypeMap")
    assert vtype_map.get("original") == ORIGINAL and vtype_map.get("follower") == FOLLOWER
    vtypes = ET.fromstring(
        simpla_vtype_xml(corridor(cavs, 0.0, 1.0), CORRIDOR / "corridor.sumocfg")
    )
    models = {v.get("id"): v.get("carFollowModel") for v in vtypes.iter("vType")}
    assert len(models) == 4 and set(models.values()) == {"CACC"}
    lengths = {v.get("length") for v in vtypes.iter("vType")}
    assert len(lengths) == 1  # simpla warns of collisions when a mode's length differs


def test_simpla_at_share_0_is_the_reference_run(tmp_path):
    scenario = corridor(CavConfig(share=0.0), 10.0, 10.0)
    simpla = run_cav_traffic(
        scenario, "simpla", CONFIG.errors["none"], seed=3, fcd_path=tmp_path / "simpla.xml"
    )
    run_cav_traffic(
        scenario, "mpc", CONFIG.errors["none"], seed=3, fcd_path=tmp_path / "ref.xml"
    )  # (share 0 is SUMO's own run: tests/test_cav_traffic.py)
    assert simpla.status == "ok" and simpla.steps.empty and simpla.metrics["departed"] > 20
    assert fcd_body(tmp_path / "simpla.xml") == fcd_body(tmp_path / "ref.xml")


def test_simpla_forms_platoons_of_the_same_cavs(tmp_path):
    scenario = corridor(CavConfig(share=0.5, catchup_dist_m=100.0), 0.0, 60.0)
    simpla = run_cav_traffic(
        scenario, "simpla", CONFIG.errors["none"], seed=4, fcd_path=tmp_path / "fcd.xml"
    )
    cacc = run_cav_traffic(scenario, "sumo:cacc", CONFIG.errors["none"], seed=4)
    assert simpla.status == "ok" and simpla.metrics["cav_collisions"] == 0
    early = 20.0  # the same departures before simpla's platoons change the traffic
    ids = [set(r.steps.vehicle_id[r.steps.time_s <= early]) for r in (simpla, cacc)]
    assert ids[0] == ids[1] and len(ids[0]) > 5
    fcd = ET.parse(tmp_path / "fcd.xml").getroot()
    followers = {v.get("id") for v in fcd.iter("vehicle") if v.get("type") == FOLLOWER}
    steps = simpla.steps
    assert followers and followers == set(steps.vehicle_id[steps.role == "follower"])
    assert followers <= set(steps.vehicle_id)  # only CAVs
    members = steps[steps.role != "free"]
    assert (members.platoon_id != "").all() and (steps.platoon_id[steps.role == "free"] == "").all()
    assert 2 <= simpla.metrics["max_platoon_size"] <= scenario.sumo.cavs.max_platoon_size
    assert {"join", "joined", "form"} <= set(simpla.events.kind)


def test_simpla_refuses_a_process_that_imported_the_socket_traci():
    from perl_sumo.errors import PlantError

    with pytest.raises(PlantError, match=re.escape("run it through run_isolated")):
        Simpla(lambda: None).load(Path("unused.cfg.xml"))
