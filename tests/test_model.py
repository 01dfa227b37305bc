"""The platoon model of eqs. (1)-(6) against hand-integrated values and a step-by-step roll-out."""

import numpy as np
import pytest

from perl_sumo.control.prediction import condensed_prediction, platoon_matrices
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.settings import Dynamics


def test_lag_kinematics_by_hand():
    # dt = 0.1, tau = 0.5: a+ = (u - v)/0.5; start p=0, v=10, a=0 under u=12.
    m = VehicleModel(0.1, Dynamics(tau_s=0.5, accel_model="lag"))
    s = (np.array([0.0]), np.array([10.0]), np.array([0.0]))
    expected = [
        (1.0, 10.0, 4.0),  # p = 0 + 10*0.1, a = (12-10)/0.5
        (2.02, 10.4, 4.0),  # p = 1 + 1 + 0.5*4*0.01, v = 10 + 0.4
        (3.08, 10.8, 3.2),
    ]  # p = 2.02 + 1.04 + 0.02, a = (12-10.4)/0.5
    for p, v, a in expected:
        s = m.step(*s, np.array([12.0]))
        assert (s[0][0], s[1][0], s[2][0]) == pytest.approx((p, v, a), abs=1e-12)


def test_paper_reading_gain_and_constant_acceleration():
    m = VehicleModel(0.1, Dynamics(tau_s=0.15, accel_model="paper"))
    assert m.gain == pytest.approx(0.1 / 0.15)
    # A vehicle held at constant acceleration follows p = v0 t + a t^2 / 2 exactly.
    p, v, a = np.zeros(1), np.array([15.0]), np.array([-2.0])
    for _ in range(55):
        p, v, _a = m.step(p, v, a, v + a / m.gain)
        assert _a[0] == pytest.approx(-2.0)
    t = 5.5
    assert p[0] == pytest.approx(15.0 * t - 0.5 * 2.0 * t * t, abs=1e-9)
    assert v[0] == pytest.approx(15.0 - 2.0 * t, abs=1e-12)


def test_platoon_matrices_order_state_as_eq4():
    m = VehicleModel(0.1, Dynamics())
    A_I, B_I = platoon_matrices(m, 3)
    rng = np.random.default_rng(1)
    p, v, a, u = (rng.normal(size=3) for _ in range(4))
    x_next = A_I @ np.concatenate([p, v, a]) + B_I @ u
    np.testing.assert_allclose(x_next, np.concatenate(m.step(p, v, a, u)), atol=1e-12)


@pytest.mark.parametrize("accel_model", ["lag", "paper"])
def test_condensed_prediction_matches_rollout(accel_model):
    m = VehicleModel(0.1, Dynamics(tau_s=0.4, accel_model=accel_model))
    n, N = 3, 6
    Phi, lam, Gamma = condensed_prediction(m, n, N)
    rng = np.random.default_rng(2)
    x0, u_prev, dU = rng.normal(size=3 * n), rng.normal(size=n), rng.normal(size=n * N)
    pred = Phi @ x0 + lam @ u_prev + Gamma @ dU
    p, v, a, u = x0[:n], x0[n : 2 * n], x0[2 * n :], u_prev.copy()
    for j in range(N):
        u = u + dU[j * n : (j + 1) * n]
        p, v, a = m.step(p, v, a, u)
        np.testing.assert_allclose(
            pred[j * 3 * n : (j + 1) * 3 * n], np.concatenate([p, v, a]), atol=1e-10
        )


def test_realised_command_inverts_the_lag():
    m = VehicleModel(0.1, Dynamics(tau_s=0.5))
    v, u = np.array([12.0, 3.0]), np.array([13.5, 2.0])
    a_next = m.step(np.zeros(2), v, np.zeros(2), u)[2]
    np.testing.assert_allclose(m.realised_command(v, a_next), u, atol=1e-12)
