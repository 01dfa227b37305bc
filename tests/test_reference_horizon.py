"""A free leader's horizon references against closed-form constant-acceleration kinematics."""

import types

import numpy as np

from perl_sumo.control.reference import MeasuredLeaderReference
from perl_sumo.scenario.spacing import SpacingRule


def _horizon(lead):
    ref = MeasuredLeaderReference(3, SpacingRule("constant", 10.0), 0.5, 4)
    return ref.horizon(0, types.SimpleNamespace(leader=np.array(lead)))


def test_accelerating_leader_closed_form():
    x, p = _horizon([100.0, 10.0, 0.5])
    t = np.array([0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(p, 100.0 + 10.0 * t + 0.25 * t**2, rtol=0, atol=1e-12)
    for i in range(3):  # follower i+1 at p - 10 (i+1), the leader's speed and acceleration
        np.testing.assert_allclose(x[:, i], p - 10.0 * (i + 1), atol=1e-12)
        np.testing.assert_allclose(x[:, 3 + i], 10.0 + 0.5 * t, atol=1e-12)
        np.testing.assert_allclose(x[:, 6 + i], 0.5, atol=0)


def test_braking_leader_stops_and_stays():
    """v 2 m/s, a -2 m/s^2: halts after 1 s at 1 m ahead, then stands still (no reversing)."""
    x, p = _horizon([0.0, 2.0, -2.0])
    np.testing.assert_allclose(p, [0.75, 1.0, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(x[:, 3], [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(x[:, 6], [-2.0, -2.0, 0.0, 0.0], atol=1e-12)
