"""Vehicle limits in the SUMO plant: the same bound as the point-mass plant, SUMO's vType agrees."""

from pathlib import Path

import numpy as np
import pytest

from perl_sumo.scenario.loop_settings import VehicleLimits
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import LeaderConfig
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.pointmass import PointMassPlant
from perl_sumo.sim.sumo.plant import SumoPlant

pytestmark = pytest.mark.sumo

STRAIGHT = Path(__file__).resolve().parents[1] / "sumo_scenarios" / "straight" / "straight.sumocfg"
N, SPACING, DT = 3, 30.0, 0.1
LIMITS = VehicleLimits(enabled=True, a_max_mps2=2.0, decel_mps2=4.0, emergency_decel_mps2=7.5)


def test_sumo_and_point_mass_limit_a_too_large_command_identically():
    profile = make_profile(LeaderConfig(profile="constant", speed_mps=15.0), 10.0)
    lengths = np.full(N + 1, 4.0)
    pm = PointMassPlant(profile, N, SPACING, DT, Dynamics(), LIMITS, lengths)
    block = SumoScenario(sumocfg=str(STRAIGHT))
    sumo = SumoPlant(block, profile, N, SPACING, DT, Dynamics(), limits=LIMITS, length_m=lengths)
    a, b = pm.reset(), sumo.reset()
    try:
        api = sumo.backend.api
        # SUMO's vehicles agree with the limits and the length
        for vid in sumo.ids[1:]:
            assert api.vehicle.getAccel(vid) == 2.0 and api.vehicle.getDecel(vid) == 4.0
            assert api.vehicle.getEmergencyDecel(vid) == 7.5 and api.vehicle.getLength(vid) == 4.0
        # g = 2/s: u = v + 10 asks for +20 m/s^2, u = v - 20 for -40 m/s^2
        for k in range(30):
            du = 10.0 if k < 10 else -20.0
            a, b = pm.step(a.v + du), sumo.step(b.v + du)
            np.testing.assert_array_equal(b.a, a.a)
            np.testing.assert_array_equal(sumo.limited, pm.limited)
            np.testing.assert_array_equal(sumo.a_demanded, pm.a_demanded)
            np.testing.assert_allclose(b.p, a.p, rtol=0, atol=1e-9)
            np.testing.assert_allclose(b.v, a.v, rtol=0, atol=1e-9)
            assert np.all(b.a == (2.0 if k < 10 else -7.5)) and np.all(sumo.limited)
    finally:
        sumo.close()
    # hand-computed: a = 0 once, 2 m/s^2 for 10 steps, then -7.5 m/s^2 for 19 steps
    np.testing.assert_allclose(b.v, 15.0 + 0.2 * 10 - 0.75 * 19, atol=1e-9)
