"""A heterogeneous platoon in SUMO (a truck as follower 2 drives as in the point-mass plant);
the inserted platoon's ids refused in the route files."""

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import numpy as np
import pytest

from perl_sumo.errors import ConfigError
from perl_sumo.experiments.runner import run
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.schema import ERROR_PRESETS
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.pointmass import PointMassPlant
from perl_sumo.sim.sumo.insertion import Insertion
from perl_sumo.sim.sumo.plant import SumoPlant
from perl_sumo.sim.sumo.setup import sumo_plant

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"
P_TOL_M = 1e-9  # open loop; the homogeneous platoon agrees to 2e-13 m (test_sumo_plant)


@pytest.fixture(scope="module")
def truck():
    """Scenario ``truck-s2``: follower 2 is 12 m long, tau 1.0 s, a_max 1.0, decel 3.5 / 6."""
    return load_config(ROOT / "scenarios.yaml").scenario("truck-s2")


def test_truck_open_loop_matches_point_mass_and_sumo_knows_the_truck(truck):
    dt, n = truck.dt_s, truck.followers
    sumo = SumoPlant.from_scenario(truck, sumocfg=STRAIGHT)
    ref = PointMassPlant(
        sumo.platoon.profile,
        n,
        truck.spacing_m,
        dt,
        truck.follower_dynamics(),
        truck.follower_limits(),
        truck.lengths_m(),
    )
    try:
        s, r = sumo.reset(), ref.reset()
        vehicle = sumo.backend.api.vehicle
        # SUMO's own view of the truck (follower 2, id f2) and of a car (f1)
        assert vehicle.getTypeID("f2") == "cav@f2"
        assert vehicle.getLength("f2") == 12.0
        assert (vehicle.getAccel("f2"), vehicle.getDecel("f2")) == (1.0, 3.5)
        assert vehicle.getEmergencyDecel("f2") == 6.0
        assert (vehicle.getLength("f1"), vehicle.getAccel("f1")) == (5.0, 2.6)
        assert (vehicle.getDecel("f1"), vehicle.getEmergencyDecel("f1")) == (4.5, 9.0)
        limited = 0
        for k in range(100):  # (follower 3 reaches the slow truck at 14 s)
            t = k * dt
            v_lead = sumo.platoon.profile.state(np.array([t]))[1][0]
            u = v_lead + 1.5 * np.sin(0.7 * t + np.arange(n))  # the truck cannot follow this
            s, r = sumo.step(u), ref.step(u)
            np.testing.assert_allclose(s.p, r.p, rtol=0, atol=P_TOL_M)
            np.testing.assert_allclose(s.v, r.v, rtol=0, atol=1e-10)
            np.testing.assert_array_equal(sumo.limited, ref.limited)
            limited += int(sumo.limited[1])
        assert limited > 0  # the truck's own a_max / decel bound it, as in the point-mass plant
        np.testing.assert_array_equal(sumo.platoon.lengths_m, [5.0, 5.0, 12.0, 5.0, 5.0])
    finally:
        sumo.close()


def test_truck_closed_loop_in_sumo_matches_point_mass(truck):
    plant = SumoPlant.from_scenario(truck, sumocfg=STRAIGHT)
    sumo = run(truck, "mpc", ERROR_PRESETS["affine"], seed=0, plant=plant)
    ref = run(truck, "mpc", ERROR_PRESETS["affine"], seed=0)
    assert sumo.status == ref.status == "ok"
    for col in ("p_m", "v_mps"):
        np.testing.assert_allclose(sumo.steps[col], ref.steps[col], rtol=0, atol=1e-6)


def _straight_with(tmp_path, vehicle_id):
    """The straight road's configuration with one more route file: a car called ``vehicle_id``."""
    for name in ("straight.net.xml", "straight.rou.xml"):
        (tmp_path / name).write_text((STRAIGHT.parent / name).read_text())
    (tmp_path / "own.rou.xml").write_text(
        f'<routes><vehicle id="{vehicle_id}" type="cav" route="platoon_route" depart="3"/></routes>'
    )
    cfg = STRAIGHT.read_text().replace("straight.rou.xml", "straight.rou.xml,own.rou.xml")
    (tmp_path / "s.sumocfg").write_text(cfg)
    return tmp_path / "s.sumocfg"


def test_route_files_vehicle_with_a_platoon_id_is_refused_before_sumo_starts(truck, tmp_path):
    # inserted ids are leader, f1..f4: a route file's own `f2` would also drive as traffic
    scenario = replace(truck, sumo=SumoScenario(sumocfg=str(_straight_with(tmp_path, "f2"))))
    with pytest.raises(ConfigError) as err:
        sumo_plant(scenario, tmp_path / "x.yaml", tmp_path / "out" / "run", seed=0)
    msg = str(err.value)
    assert "\n" not in msg and "own.rou.xml" in msg and "'f2'" in msg
    assert msg.startswith(f"{tmp_path / 'x.yaml'}: scenarios.truck-s2.sumo: ")
    # another id is background traffic as usual
    ok = replace(truck, sumo=SumoScenario(sumocfg=str(_straight_with(tmp_path, "car1"))))
    plant = sumo_plant(ok, tmp_path / "x.yaml", tmp_path / "out" / "run", seed=0)
    assert isinstance(plant, SumoPlant) and plant.ids == ["leader", "f1", "f2", "f3", "f4"]


class _Lanes:
    """A stand-in for SUMO's API: one car at ``pos`` on lane ``road_1`` of a 2-lane edge."""

    def __init__(self, pos, signals):
        self.pos, self.signals = pos, signals
        self.lane = SimpleNamespace(
            getEdgeID=lambda lane: "road",
            getLastStepVehicleIDs=lambda lane: ["car"] if lane == "road_1" else [],
        )
        self.edge = SimpleNamespace(getLaneNumber=lambda edge: 2)
        self.vehicle = SimpleNamespace(
            getSignals=lambda v: self.signals,
            getLanePosition=lambda v: self.pos,
            getSpeed=lambda v: 10.0,
            getLength=lambda v: 5.0,
        )


@pytest.mark.parametrize(
    ("pos", "signals", "blocks"),
    [
        (50.0, 1, True),  # beside the stretch [20, 80] of road_0, blinking right: into it
        (50.0, 0, False),  # not changing
        (50.0, 2, False),  # blinking left: away from it
        (18.5, 1, True),  # its front within one step's reach (10 m/s x 0.1 s + 1 m) of 20 m
        (18.0, 1, False),  # just out of reach
        (86.9, 1, True),  # rear at 81.9 m < 80 + 2 m
        (87.5, 9, False),  # rear at 82.5 m (and brake lights on): out of reach
    ],
)
def test_a_car_signalling_into_the_insertion_stretch_means_no_room(pos, signals, blocks):
    backend = SimpleNamespace(api=_Lanes(pos, signals))
    sumo = SumoScenario(sumocfg="x.sumocfg")
    offsets = -20.0 * np.arange(4)
    insertion = Insertion(backend, None, sumo, Path("x"), offsets, 0.1, 80.0, 15.0, False, None)
    assert insertion.changing_in("road_0", 80.0, 20.0) is blocks
