"""Platoon formation at a take-over: lanes kept from departure, waiting until formed, aborts."""

from pathlib import Path

import numpy as np
import pytest
from sumo_helpers import sumo_plant_at

from perl_sumo.errors import PlantError
from perl_sumo.scenario.settings import Dynamics

pytestmark = pytest.mark.sumo

SCENARIOS = Path(__file__).resolve().parents[1] / "sumo_scenarios"
CORRIDOR_NET = SCENARIOS / "corridor" / "corridor.net.xml"
SPACING, DT = 20.0, 0.1


def _cfg(tmp_path, vehicles):
    """The corridor's network (3 lanes), no traffic but ``vehicles`` on its main road."""
    (tmp_path / "f.rou.xml").write_text(
        "<routes>\n"
        '  <vType id="car" length="5" minGap="2.5" sigma="0" accel="2.6" decel="4.5"/>\n'
        '  <vType id="slow" length="5" minGap="2.5" sigma="0" decel="4.5" maxSpeed="10"/>\n'
        '  <route id="r" edges="main_0 main_accel main_1"/>\n'
        + "".join(
            f'  <vehicle id="{vid}" type="{vt}" route="r" depart="{t}" departLane="0" '
            f'departSpeed="{v}"/>\n'
            for vid, vt, t, v in vehicles
        )
        + "</routes>\n"
    )
    cfg = tmp_path / "f.sumocfg"
    cfg.write_text(
        f'<configuration><input><net-file value="{CORRIDOR_NET}"/>'
        '<route-files value="f.rou.xml"/></input></configuration>'
    )
    return cfg


def _plant(cfg, **sumo):
    return sumo_plant_at(cfg, None, 2, SPACING, DT, Dynamics(), leader="lead", **sumo)


def test_staggered_departure_waits_until_formed_and_keeps_lanes(tmp_path):
    # lead drives 10 m/s; a and b (cars, faster) depart 6 s and 8 s after it, 60 m and ~20 m
    # behind: SUMO's lane changing would pass lead (x, a car that is no member, does), but the
    # members keep lane 0 from their departure, close up behind lead and form
    cfg = _cfg(
        tmp_path,
        [("lead", "slow", 0, 10), ("a", "car", 6, 10), ("b", "car", 8, 10), ("x", "car", 10, 10)],
    )
    plant = _plant(cfg, followers=("a", "b"), formation_timeout_s=60.0)
    with plant:
        s = plant.reset()
        api = plant.backend.api
        info = plant.plant_info
        assert info["t0_sumo_s"] > 8.0 and info["formation_wait_s"] > 0.5
        assert info["start_wait_s"] == pytest.approx(info["t0_sumo_s"])  # depart_s 0
        assert [api.vehicle.getLaneIndex(v) for v in ("lead", "a", "b")] == [0, 0, 0]
        assert np.all(np.abs(s.spacing - SPACING) <= 25.0)
        assert np.isnan(s.ahead).all()
        for _ in range(100):  # x (no member) overtakes: the lane changes were possible
            s = plant.step(s.v)
            if api.vehicle.getLaneIndex("x") > 0:
                break
        assert api.vehicle.getLaneIndex("x") > 0


@pytest.mark.parametrize(
    ("vehicles", "followers", "what"),
    [
        # b departs 60 s after a: 600 m behind, never within 25 m of 20 m
        (
            [("lead", "slow", 0, 10), ("a", "slow", 2, 10), ("b", "slow", 62, 10)],
            ("a", "b"),
            r"spacing 600\.0 m of 'b' behind 'a' is not within 25 m of 20 m",
        ),
        # o (no member) drives between a and b at the same speed
        (
            [
                ("lead", "slow", 0, 10),
                ("a", "slow", 2, 10),
                ("o", "slow", 3, 10),
                ("b", "slow", 4, 10),
            ],
            ("a", "b"),
            r"vehicle 'o' is between 'a' and 'b'",
        ),
    ],
)
def test_platoon_that_never_forms_aborts(tmp_path, vehicles, followers, what):
    cfg = _cfg(tmp_path, vehicles)
    with pytest.raises(PlantError, match=r"^platoon did not form \(" + what + r"; at SUMO time"):
        with _plant(cfg, followers=followers, formation_timeout_s=5.0) as plant:
            plant.reset()
