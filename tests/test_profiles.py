"""Leader profiles in closed form and the followers' shifted references."""

import numpy as np
import pytest

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import LeaderConfig

S2 = LeaderConfig(
    profile="phases", speed_mps=15.0, phases=((2.0, 0.0), (5.5, -2.0), (5.5, 2.0), (2.0, 0.0))
)


def test_scenario2_phases_by_hand():
    prof = make_profile(S2, 15.0)
    p, v, a = prof.state(np.array([0.0, 2.0, 7.5, 13.0, 15.0, 20.0]))
    # 2 s at 15 m/s = 30 m; then 5.5 s at -2: +15*5.5 - 30.25 = 52.25 m, v = 4;
    # then 5.5 s at +2: +4*5.5 + 30.25 = 52.25 m, v = 15; then 15 m/s.
    np.testing.assert_allclose(p, [0.0, 30.0, 82.25, 134.5, 164.5, 239.5], atol=1e-9)
    np.testing.assert_allclose(v, [15.0, 15.0, 4.0, 15.0, 15.0, 15.0], atol=1e-12)
    np.testing.assert_allclose(a, [0.0, -2.0, 2.0, 0.0, 0.0, 0.0])


def test_followers_are_shifted_back_by_spacing():
    prof = make_profile(LeaderConfig(speed_mps=10.0), 5.0)
    p, v, a = prof.followers(np.array([0.0, 1.0]), 3, 20.0)
    np.testing.assert_allclose(p, [[-20, -40, -60], [-10, -30, -50]])
    np.testing.assert_allclose(v, 10.0)
    np.testing.assert_allclose(a, 0.0)


def test_sinusoid_is_consistent():
    prof = make_profile(
        LeaderConfig(profile="sinusoid", speed_mps=15, amplitude_mps=3, period_s=10), 30.0
    )
    t = np.linspace(0, 30, 30001)
    p, v, a = prof.state(t)
    np.testing.assert_allclose(np.gradient(p, t)[1:-1], v[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(v, t)[1:-1], a[1:-1], atol=1e-5)


def test_negative_speed_is_refused():
    cfg = LeaderConfig(profile="phases", speed_mps=5.0, phases=((5.0, -2.0),))
    with pytest.raises(ConfigError, match="negative speed"):
        make_profile(cfg, 5.0)
