"""Every platoon's MPC references in one call (PlatoonMPCs.references) against their closed forms:
platoons of different sizes in one batch, two of the same size (one array operation for both),
a leader that stops within the horizon, and a joiner's catch-up."""

from __future__ import annotations

import numpy as np

from perl_sumo.experiments.cav_platoons import CATCH_UP_MPS, PlatoonMPCs
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.platoon.state import PlatoonState
from tests.test_cav_traffic import CONFIG

SCENARIO = CONFIG.scenarios["corridor-cavs"]
DT, N, S = SCENARIO.dt_s, SCENARIO.mpc.horizon, SCENARIO.spacing_m  # 0.1 s, 20, 20 m
T = DT * np.arange(1, N + 1)


def platoon(
    mpcs: PlatoonMPCs,
    pid: str,
    lead: tuple[float, float, float],
    gaps: list[float],
    joining: set[str] | None = None,
):
    """Platoon ``pid``: its leader at ``lead`` (p, v, a), its followers ``gaps`` [m] behind
    each other at the leader's speed; its MPC taken and its (control, members, state)."""
    members = [f"{pid}{i}" for i in range(len(gaps) + 1)]
    p = lead[0] - np.cumsum([0.0, *gaps])
    v, a = np.full(p.size, lead[1]), np.zeros(p.size)
    control = mpcs.take(pid, members, joining or set(), p, v, a)
    return control, members, PlatoonState(0.0, np.array(lead), p[1:], v[1:], a[1:])


def test_references_of_a_batch_are_each_platoons_closed_form():
    mpcs = PlatoonMPCs(SCENARIO, DT, VehicleModel(DT, SCENARIO.mpc.model).gain)
    batch = [
        platoon(mpcs, "a", (100.0, 20.0, 0.5), [S]),
        platoon(mpcs, "b", (50.0, 1.05, -1.0), [S, S]),  # stops at t = 1.05 s, at 50.55125 m
        platoon(mpcs, "c", (300.0, 10.0, 0.0), [S, 2 * S], joining={"c2"}),
        platoon(mpcs, "d", (200.0, 30.0, -0.5), [S]),  # as a's size: one operation for both
    ]
    (ref_a, lp_a), (ref_b, lp_b), (ref_c, lp_c), (ref_d, lp_d) = mpcs.references(batch)
    for ref, lp, (p0, v0, a0) in ((ref_a, lp_a, (100, 20, 0.5)), (ref_d, lp_d, (200, 30, -0.5))):
        expected = p0 + v0 * T + 0.5 * a0 * T * T
        np.testing.assert_allclose(lp, expected, atol=1e-12)
        np.testing.assert_allclose(ref, np.c_[expected - S, v0 + a0 * T, np.full(N, a0)])
    moving = T < 1.05  # b's leader: 50 + 1.05 t - t^2 / 2 until it stops
    lp = np.where(moving, 50.0 + 1.05 * T - 0.5 * T * T, 50.0 + 1.05**2 / 2)
    np.testing.assert_allclose(lp_b, lp, atol=1e-12)
    v, a = np.where(moving, 1.05 - T, 0.0), np.where(moving, -1.0, 0.0)
    np.testing.assert_allclose(ref_b, np.c_[lp - S, lp - 2 * S, v, v, a, a], atol=1e-12)
    # c2 joins 2 S behind c1: its desired spacing closes from 2 S at CATCH_UP_MPS to S.
    left = np.maximum(S - CATCH_UP_MPS * T, 0.0)
    np.testing.assert_allclose(lp_c, 300.0 + 10.0 * T, atol=1e-12)
    catch = np.where(left > 0.0, CATCH_UP_MPS, 0.0)
    expected = np.c_[lp_c - S, lp_c - 2 * S - left, np.full(N, 10.0), 10.0 + catch, 0 * T, 0 * T]
    np.testing.assert_allclose(ref_c, expected, atol=1e-12)
    assert mpcs.references([]) == []
