"""The QP solver interface: the registry (the names the configuration accepts), and every
registered adapter and every shortcut against a high-accuracy reference (Clarabel) on hard and
soft QPs, the soft QP's explicit slacks against DAQP's own soft constraints."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
from qp_helpers import kkt_gap, soft_kkt_gap, soft_qp

from perl_sumo.control.shortcut import FreeFlow, NoShortcut
from perl_sumo.control.soft_qp import SoftQP
from perl_sumo.control.solvers import SOLVERS, SolverRegistry, choose_solver
from perl_sumo.control.step_qp import StepQP
from perl_sumo.errors import ConfigError
from perl_sumo.scenario.settings import SOLVER_NAMES, Limits, MPCConfig

clarabel = pytest.importorskip("clarabel")

N_F, DT = 4, 0.1


def test_the_configuration_accepts_the_registered_solvers():
    assert set(SOLVER_NAMES) == set(SOLVERS)
    for name in ("auto", *SOLVERS):
        assert MPCConfig(solver=name).solver == name
    with pytest.raises(ValueError, match="daqp, osqp"):
        MPCConfig(solver="gurobi")
    assert choose_solver(4, 20) == "daqp" and choose_solver(64, 20) == "osqp"


def test_the_registry_refuses_a_name_twice_and_lists_the_valid_ones():
    reg = SOLVERS.copy()
    assert isinstance(reg, SolverRegistry) and reg is not SOLVERS and set(reg) == set(SOLVERS)
    with pytest.raises(ValueError, match="registered already"):
        reg["daqp"] = SOLVERS["osqp"]
    reg["other"] = SOLVERS["osqp"]  # a copy takes more; the library's own stays as it is
    assert "other" not in SOLVERS
    with pytest.raises(ConfigError, match=r"mpc\.solver: unknown solver 'dqap' \(valid: daqp"):
        SOLVERS["dqap"]


def _qp(**limits):
    from perl_sumo.control.qp import PlatoonQP
    from perl_sumo.platoon.model import VehicleModel

    cfg = MPCConfig(limits=dataclasses.replace(Limits(), **limits))
    return PlatoonQP(cfg, VehicleModel(DT, cfg.model), N_F, cutin_rows=True)


def _step(qp, spacing_ref, gap, v, v_ref=15.0, ahead=None, plan=None):
    """The QP of a platoon ``gap`` m apart at speed ``v`` tracking ``spacing_ref`` m behind a
    leader at ``v_ref``."""
    t = DT * np.arange(1, qp.N + 1)
    lead = v_ref * t
    p = lead[:, None] - spacing_ref * np.arange(1, N_F + 1)
    ref = np.hstack([p, np.full((qp.N, N_F), v_ref), np.zeros((qp.N, N_F))])
    x = np.concatenate([-gap * np.arange(1, N_F + 1), np.full(N_F, v), np.zeros(N_F)])
    return StepQP(qp, x, np.full(N_F, v), ref, lead, ahead, plan)


def _clarabel(P, q, A, lo, hi):
    """The minimiser of 1/2 w' P w + q' w s.t. lo <= A w <= hi by Clarabel (tolerance 1e-10),
    or None if infeasible."""
    lo, hi = np.where(lo <= -1e29, -np.inf, lo), np.where(hi >= 1e29, np.inf, hi)
    A = sp.csr_matrix(A)
    up, dn = np.isfinite(hi), np.isfinite(lo)
    G = sp.vstack([A[up], -A[dn]], format="csc")
    b = np.concatenate([hi[up], -lo[dn]])
    s = clarabel.DefaultSettings()
    s.verbose, s.tol_gap_abs, s.tol_gap_rel, s.tol_feas = False, 1e-10, 1e-10, 1e-10
    cone = [clarabel.NonnegativeConeT(b.size)]
    sol = clarabel.DefaultSolver(sp.triu(sp.csc_matrix(P), format="csc"), q, G, b, cone, s).solve()
    return np.array(sol.x) if str(sol.status) == "Solved" else None


def _reference(step, soft):
    """The condensed hard or soft QP of ``step`` (the soft one with explicit slacks, written out
    by hand) solved by Clarabel: (dU, objective), or None if infeasible."""
    qp = step.qp
    H, A = qp.pred.hessian2_dense(), qp.A_dU.toarray()
    if not soft:
        w = _clarabel(H, step.q, A, step.lo, step.hi)
        return None if w is None else (w, 0.5 * w @ H @ w + step.q @ w)
    Hs, qs, big, lo, hi = soft_qp(
        H, step.q, A, qp.is_soft, step.lo_soft, step.hi, qp.cfg.slack_weight
    )
    w = _clarabel(Hs, qs, big, lo, hi)
    return None if w is None else (w[: H.shape[0]], 0.5 * w @ Hs @ w + qs @ w)


def _check(step, du, soft, exact):
    """``du`` is the minimiser of ``step``'s hard or soft QP: its KKT conditions (to 1e-8 for an
    exact solver, to OSQP's tolerance else) and Clarabel's objective (its dU is less accurate
    than an active-set solver's where the objective is flat, so it is compared loosely)."""
    qp = step.qp
    H, A = qp.pred.hessian2_dense(), qp.A_dU.toarray()
    tol_row = 1e-7 if exact else 1e-4
    if soft:
        rho = qp.cfg.slack_weight
        viol, resid, _ = soft_kkt_gap(
            H, step.q, A, qp.is_soft, step.lo_soft, step.hi, rho, du, tol_row
        )
    else:
        viol, resid = kkt_gap(H, step.q, A, step.lo, step.hi, du, tol_row)
    assert viol < (1e-8 if exact else 1e-4) and resid < (1e-8 if exact else 1e-3)
    want, obj = _reference(step, soft)
    np.testing.assert_allclose(du, want, rtol=0, atol=1e-2)
    if soft:
        r = A @ du
        s = np.maximum(0.0, np.maximum(step.lo_soft - r, r - step.hi))[qp.is_soft]
        mine = 0.5 * du @ H @ du + step.q @ du + rho * (s.sum() + s @ s)
    else:
        mine = 0.5 * du @ H @ du + step.q @ du
    assert mine == pytest.approx(obj, rel=1e-9 if exact else 1e-5, abs=1e-9)


CASES = {  # (limits, spacing reference, gap, speed, cut-in ahead of follower 2)
    "free": ({}, 20.0, 20.0, 15.0, False),
    "d_min binds": ({"d_min_m": 15.0, "d_max_m": 30.0}, 12.0, 16.0, 15.0, False),
    "cut-in": ({}, 20.0, 20.0, 15.0, True),
    "infeasible": ({}, 20.0, 15.5, 25.0, False),  # 10 m/s faster, 15.5 m behind: d_min breaks
}


def _case(case):
    limits, spacing, gap, v, cut = CASES[case]
    qp = _qp(**limits)
    ahead = None
    if cut:  # a car cuts in 18 m ahead of follower 2 at 13 m/s
        ahead = np.full((qp.N, N_F), np.nan)
        ahead[:, 1] = -2 * gap + 18.0 + 13.0 * DT * np.arange(1, qp.N + 1)
    return qp, _step(qp, spacing, gap, v, ahead=ahead)


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_every_solver_solves_the_hard_qp_or_else_the_soft_one(name, case):
    qp, step = _case(case)
    solver = SOLVERS[name](qp)
    hard = solver.hard(step)
    assert (hard.du is None) == (case == "infeasible") == (_reference(step, soft=False) is None)
    sol = hard if hard.du is not None else solver.soft(step)
    assert sol.du is not None and sol.iterations > 0 and sol.time_s > 0
    _check(step, sol.du, soft=hard.du is None, exact=not name.startswith("osqp"))


def test_the_soft_qp_stacking_is_the_one_written_out():
    qp, step = _case("infeasible")
    H, A = qp.pred.hessian2_dense(), qp.A_dU.toarray()
    sq = SoftQP(
        sp.csc_matrix(H), qp.A_dU, np.flatnonzero(qp.is_soft), np.flatnonzero(~qp.is_soft), 1e3
    )
    Hs, qs, big, lo, hi = soft_qp(H, step.q, A, qp.is_soft, step.lo_soft, step.hi, 1e3)
    q2, lo2, hi2 = sq.vectors(step.q, step.lo_soft, step.hi)
    np.testing.assert_array_equal(sq.P.toarray(), Hs)
    np.testing.assert_array_equal(sq.A.toarray(), big)
    np.testing.assert_array_equal(q2, qs)
    inf = lambda b: np.where(b >= 1e29, np.inf, np.where(b <= -1e29, -np.inf, b))  # noqa: E731
    np.testing.assert_array_equal(inf(lo2), inf(lo))
    np.testing.assert_array_equal(inf(hi2), inf(hi))


@pytest.mark.parametrize("case", CASES)
def test_the_shortcuts_are_exact_or_decline(case):
    qp, step = _case(case)
    assert NoShortcut().hard(step) is None and NoShortcut().soft(step) is None
    free = FreeFlow(qp).hard(step)
    if case == "free":  # the unconstrained minimiser meets every row: it is the solution
        unconstrained = -np.linalg.solve(qp.pred.hessian2_dense(), step.q)
        np.testing.assert_allclose(free, unconstrained, rtol=0, atol=1e-10)
        _check(step, free, soft=False, exact=True)
    else:  # it breaks a row: declined
        assert free is None
    # (the last-active-set shortcut from a solver's last step: tests/test_mpc.py)


def test_daqp_set_up_without_a_linear_term_solves_the_qp_in_z_to_its_closed_form():
    # DAQP's workspaces of the QP in z = dU - dU_unc have no linear term (DAQP keeps none): with
    # one row's lower bound raised above the origin and every other row loose, the minimiser of
    # 1/2 z' 2H z subject to a' z >= b is b (2H)^-1 a / (a' (2H)^-1 a); the soft one, with the
    # exact penalty rho s + rho s^2 on that row's violation s, stops short of it (b > rho / k
    # with k = 1 / (a' (2H)^-1 a) the row's stiffness: s = (k b - rho) / (k + 2 rho))
    from perl_sumo.control.daqp_solver import OPTIMAL, workspaces

    qp = _qp()
    hard, soft = workspaces(qp)
    H2, A = qp.pred.hessian2_dense(), qp.A_dU.toarray()
    m = A.shape[0]
    row = int(np.flatnonzero(qp.row_kind == "spacing")[3])  # a soft row
    a, rho = A[row], qp.cfg.slack_weight
    w = np.linalg.solve(H2, a)
    k = 1.0 / (a @ w)
    b = 10.0 * rho / k
    lo, hi = np.full(m, -1e30), np.full(m, 1e30)
    lo[row] = b
    hard.update(bupper=hi, blower=lo)
    z, _, flag, _ = hard.solve()
    assert flag in OPTIMAL
    np.testing.assert_allclose(z, b * k * w, rtol=1e-9, atol=1e-12)
    soft.update(bupper=hi, blower=lo)
    z, _, flag, _ = soft.solve()
    s = (k * b - rho) / (k + 2.0 * rho)
    assert flag in OPTIMAL
    np.testing.assert_allclose(a @ z, b - s, rtol=1e-9)
