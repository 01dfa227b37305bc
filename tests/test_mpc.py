"""The MPC and its QP (condensed and sparse, with and without the exact shortcut) against the
analytic minimiser, its constraints, its fallbacks, and one another."""

import dataclasses

import numpy as np
import pytest
from qp_helpers import kkt_gap, soft_kkt_gap

from perl_sumo import run
from perl_sumo.control.mpc import PlatoonMPC
from perl_sumo.control.shortcut import LastActiveSet
from perl_sumo.control.step_qp import StepQP
from perl_sumo.platoon.model import VehicleModel
from perl_sumo.scenario.settings import Dynamics, Limits, MPCConfig

N_F = 4


def _refs(mpc, v=15.0, spacing=20.0, t0=0.0):
    """Constant-speed references X*_{k+1..k+N} and the leader's positions."""
    dt = mpc.model.dt_s
    t = t0 + dt * np.arange(1, mpc.N + 1)
    lead = v * t
    p = lead[:, None] - spacing * np.arange(1, mpc.n + 1)
    ref = np.hstack([p, np.full((mpc.N, mpc.n), v), np.zeros((mpc.N, mpc.n))])
    return ref, lead


def _rollout(mpc, x, u_prev, dU):
    """Predicted states X_{k+1..k+N} from the model, as (N, 3I)."""
    n = mpc.n
    p, v, a, u = x[:n], x[n : 2 * n], x[2 * n :], u_prev.copy()
    out = []
    for j in range(mpc.N):
        u = u + dU[j * n : (j + 1) * n]
        p, v, a = mpc.model.step(p, v, a, u)
        out.append(np.concatenate([p, v, a]))
    return np.array(out)


@pytest.mark.parametrize("accel_model", ["lag", "paper"])
def test_on_reference_without_error_errors_stay_zero(cfg, accel_model):
    s = cfg.scenario("paper-s1")
    dyn = Dynamics(accel_model=accel_model)
    s = dataclasses.replace(s, vehicle=dyn, mpc=dataclasses.replace(s.mpc, model=dyn))
    m = run(s, "mpc", cfg.error("none")).metrics
    assert m["MAE_p"] < 1e-6 and m["MAE_v"] < 1e-6
    assert m["solver_failures"] == 0


FORMS = [("condensed", False), ("condensed", True), ("sparse", False), ("sparse", True)]


def _mpc(form=("condensed", False), cutin_rows=False, **cfg):
    formulation, shortcut = form
    return PlatoonMPC(
        MPCConfig(formulation=formulation, shortcut=shortcut, **cfg),
        0.1,
        N_F,
        cutin_rows=cutin_rows,
    )


@pytest.mark.parametrize("form", FORMS)
def test_unconstrained_solution_matches_analytic_minimiser(form):
    mpc = _mpc()  # the condensed QP's data give the analytic minimiser
    mpc.reset(np.full(N_F, 15.0))
    ref, lead = _refs(mpc)
    # Small offsets from the reference: every constraint stays inactive.
    x = np.concatenate(
        [
            np.array([-20.3, -39.8, -60.2, -79.9]),
            np.array([15.2, 14.9, 15.1, 14.8]),
            np.array([0.1, -0.2, 0.0, 0.3]),
        ]
    )
    q, lo, hi = mpc.qp_vectors(x, ref, lead)
    analytic = -np.linalg.solve(2.0 * mpc.qp.H, q)  # argmin of eq. (23)
    A = mpc.qp.A
    assert np.all(A @ analytic > lo + 1e-3) and np.all(A @ analytic < hi - 1e-3)
    mpc = _mpc(form)
    mpc.reset(np.full(N_F, 15.0))
    u_prev = mpc.u_prev.copy()
    step = mpc.step(x, ref, lead)
    assert step.status == "solved"
    assert (step.iterations == 0) == form[1]  # the shortcut skips OSQP here, exactly
    tol = 1e-10 if form[1] else 1e-5
    np.testing.assert_allclose(mpc.plan, analytic, atol=tol)
    np.testing.assert_allclose(step.u, u_prev + analytic[:N_F], atol=tol)


@pytest.mark.parametrize("form", FORMS)
def test_active_spacing_constraint_holds_over_the_horizon(form):
    limits = Limits(d_min_m=15.0, d_max_m=30.0)
    mpc = _mpc(limits=limits)
    mpc.reset(np.full(N_F, 15.0))
    # The reference asks for 12 m spacing, inside the forbidden zone; the platoon is at 16 m.
    ref, lead = _refs(mpc, spacing=12.0)
    x = np.concatenate([-16.0 * np.arange(1, N_F + 1), np.full(N_F, 15.0), np.zeros(N_F)])
    q, lo, _ = mpc.qp_vectors(x, ref, lead)
    analytic = -np.linalg.solve(2.0 * mpc.qp.H, q)
    spacing_rows = mpc.qp.row_kind == "spacing"
    assert np.any((mpc.qp.A @ analytic - lo)[spacing_rows] < -1e-2), "setup: d_min must bind"
    mpc = _mpc(form, limits=limits)
    mpc.reset(np.full(N_F, 15.0))
    u0 = mpc.u_prev.copy()
    step = mpc.step(x, ref, lead)
    assert step.status == "solved" and step.iterations > 0  # the shortcut must not apply
    pred = _rollout(mpc, x, u0, mpc.plan)
    spacing = np.column_stack([lead, pred[:, : N_F - 1]]) - pred[:, :N_F]
    assert spacing[1:].min() >= 15.0 - 1e-4  # rows k+2.. are the ones a command can reach
    assert spacing[1:].min() < 15.0 + 1e-2  # and it is active
    assert np.all(pred[:, 2 * N_F :] >= limits.a_min_mps2 - 1e-5)


@pytest.mark.parametrize("form", FORMS)
def test_infeasible_qp_falls_back_to_soft_constraints(form):
    mpc = _mpc(form)
    mpc.reset(np.full(N_F, 25.0))
    ref, lead = _refs(mpc)
    # 15.5 m behind the leader and 10 m/s faster: no braking within a_min avoids d_min.
    x = np.concatenate([np.array([-15.5, -35.5, -55.5, -75.5]), np.full(N_F, 25.0), np.zeros(N_F)])
    u0 = mpc.u_prev.copy()
    step = mpc.step(x, ref, lead)
    assert step.status == "soft"
    assert np.all(np.isfinite(step.u))
    pred = _rollout(mpc, x, u0, mpc.plan)
    # Acceleration limits stay hard (to 1e-3), braking allowed down to a_emergency (-9).
    assert pred[:, 2 * N_F :].min() >= -9.0 - 2e-3
    assert pred[1, 2 * N_F] == pytest.approx(-9.0, abs=1e-3)  # it brakes as hard as allowed


def test_failed_solves_shift_the_last_plan_and_are_counted(cfg):
    mpc = PlatoonMPC(MPCConfig(), 0.1, N_F)
    mpc.reset(np.full(N_F, 15.0))
    ref, lead = _refs(mpc)
    bad = np.full(3 * N_F, np.nan)  # a lost measurement: no QP is attempted
    step = mpc.step(bad, ref, lead)
    assert step.status == "fallback"
    np.testing.assert_allclose(step.u, 15.0)  # no previous plan: the command is held
    x = np.concatenate([np.array([-20.3, -39.8, -60.2, -79.9]), np.full(N_F, 15.0), np.zeros(N_F)])
    good = mpc.step(x, ref, lead)
    plan = mpc.plan.copy()
    after = mpc.step(bad, ref, lead)
    assert after.status == "fallback"
    np.testing.assert_allclose(after.u, good.u + plan[N_F : 2 * N_F])  # the plan, shifted
    # A solver that never converges: no unconverged iterate is used, every step falls back
    # and is counted, and the run ends cleanly (the shortcut off, or it would solve these
    # unconstrained steps without OSQP).
    s = cfg.scenario("paper-s1")
    s = dataclasses.replace(
        s,
        mpc=dataclasses.replace(
            s.mpc, max_iter=1, shortcut=False, formulation="condensed", solver="osqp"
        ),
    )
    result = run(s, "mpc", cfg.error("affine"))
    assert result.status in ("ok", "collision")
    steps = result.steps[(result.steps.vehicle == 1) & (result.steps.solver_status != "")]
    # (on the first step the cold start, zero, is already the optimum: on its reference)
    assert (steps.solver_status.iloc[1:] == "fallback").all()
    assert result.metrics["solver_failures"] == len(steps) - 1 > 50


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
@pytest.mark.parametrize("where", ["x", "ref", "leader_p", "u_prev"])
def test_a_nan_or_inf_anywhere_in_the_data_falls_back(solver, where):
    # one finite check covers all four inputs, whichever entry (even leader_p[0], in no row)
    mpc = PlatoonMPC(MPCConfig(solver=solver), 0.1, N_F)
    ref, lead = _refs(mpc)
    x = np.concatenate([-20.0 * np.arange(1, N_F + 1), np.full(N_F, 15.0), np.zeros(N_F)])
    for at in (0, -1):
        for bad in (np.nan, np.inf, -np.inf):
            mpc.reset(np.full(N_F, 15.0))
            assert mpc.step(x, ref, lead).status == "solved"
            data = {
                "x": x.copy(),
                "ref": ref.copy(),
                "leader_p": lead.copy(),
                "u_prev": mpc.u_prev.copy(),
            }
            data[where].flat[at] = bad
            mpc.u_prev = data["u_prev"]
            assert mpc.step(data["x"], data["ref"], data["leader_p"]).status == "fallback"


def test_mpc_model_may_differ_from_plant(cfg):
    s = cfg.scenario("miscalibrated-s2")
    assert s.vehicle.tau_s == 0.7 and s.mpc.model.tau_s == 0.5
    assert VehicleModel(s.dt_s, s.mpc.model).gain == pytest.approx(2.0)
    m = run(s, "mpc", cfg.error("none")).metrics
    assert m["MAE_p"] > 1e-3  # the mis-calibrated model leaves a tracking error


@pytest.mark.parametrize("form", FORMS)
def test_cut_in_vehicle_becomes_the_predecessor_in_the_spacing_constraint(form):
    mpc = _mpc(form, cutin_rows=True)
    mpc.reset(np.full(N_F, 15.0))
    ref, lead = _refs(mpc)
    x = np.concatenate([-20.0 * np.arange(1, N_F + 1), np.full(N_F, 15.0), np.zeros(N_F)])
    free = mpc.step(x, ref, lead)
    mpc.reset(np.full(N_F, 15.0))
    none = np.full((mpc.N, N_F), np.nan)
    np.testing.assert_allclose(mpc.step(x, ref, lead, none).u, free.u, atol=1e-6)
    # A car cuts in 18 m ahead of follower 2 (2 m behind follower 1) driving 13 m/s.
    mpc.reset(np.full(N_F, 15.0))
    ahead = none.copy()
    t = mpc.model.dt_s * np.arange(1, mpc.N + 1)
    ahead[:, 1] = x[1] + 18.0 + 13.0 * t
    u0 = mpc.u_prev.copy()
    step = mpc.step(x, ref, lead, ahead)
    assert step.status == "solved"
    pred = _rollout(mpc, x, u0, mpc.plan)
    gap = ahead[:, 1] - pred[:, 1]
    assert gap[1:].min() >= 15.0 - 1e-4  # d_min to the intruder over the horizon
    assert gap[1:].min() < 15.05  # and binds
    assert step.u[1] < free.u[1] - 0.3  # follower 2 brakes for it
    spacing_to_f1 = pred[:, 0] - pred[:, 1]
    assert spacing_to_f1.max() > 20.0  # the d_max to follower 1 no longer binds


def test_a_diverging_platoon_ends_the_run_cleanly(cfg):
    # A speed command gain of 2.5: no bounded command keeps the platoon on its reference.
    from perl_sumo.scenario.schema import ErrorModel

    r = run(cfg.scenario("paper-s1"), "mpc", ErrorModel(c0=0.0, c1=2.5))
    assert r.status == "collision" or r.status.startswith("aborted: ")
    assert r.steps["time_s"].max() < 15.0 and len(r.steps) % 5 == 0


PATHS = [  # (formulation, shortcut, solver)
    ("condensed", True, "daqp"),
    ("condensed", False, "daqp"),
    ("condensed", False, "osqp"),
    ("sparse", False, "osqp"),
    ("sparse", True, "osqp"),
]


@pytest.mark.parametrize(
    "name, error, controller", [("paper-s2", "affine", "mpc+q"), ("paper-s1", "quadratic", "mpc")]
)
def test_every_path_gives_the_kkt_optimal_commands(cfg, name, error, controller):
    import functools

    from perl_sumo.experiments import runner

    s = cfg.scenario(name)
    commands = {}
    for form, shortcut, solver in PATHS:
        mpc_cfg = dataclasses.replace(s.mpc, formulation=form, shortcut=shortcut, solver=solver)
        record: list = []
        recording = functools.partial(PlatoonMPC, record=record)
        scenario = dataclasses.replace(s, mpc=mpc_cfg)
        result = runner.run(scenario, controller, cfg.error(error), 1, mpc_factory=recording)
        steps = result.steps
        commands[form, shortcut, solver] = steps["u_mpc_mps"].to_numpy()
        assert len(record) == s.steps and all(r.status == "solved" for r in record)
        qp = PlatoonMPC(mpc_cfg, s.dt_s, s.followers).qp
        H, A = np.kron(2.0 * qp.H1, np.eye(qp.n)), qp.A_dU.toarray()
        exact = solver == "daqp"  # an active-set solution is exact; OSQP's is good to 1e-6
        for r in record:  # every step's plan is the optimum of the QP the MPC met
            viol, resid = kkt_gap(H, r.q, A, r.lo, r.hi, r.du, 1e-7 if exact else 1e-4)
            assert viol < (1e-8 if exact else 1e-4) and resid < (1e-8 if exact else 1e-3)
    base = commands[PATHS[0]]
    for path, u in commands.items():  # OSQP's tolerance 1e-6 leaves ~1e-5 m/s
        assert np.nanmax(np.abs(u - base)) < 1e-4, path


def test_auto_formulation_follows_the_measured_rule():
    from perl_sumo.control.mpc import choose_formulation

    assert PlatoonMPC(MPCConfig(horizon=5), 0.1, 4).formulation == choose_formulation(4, 5)
    assert PlatoonMPC(MPCConfig(horizon=40), 0.1, 4).formulation == choose_formulation(4, 40)
    assert PlatoonMPC(MPCConfig(formulation="sparse", horizon=5), 0.1, 4).formulation == "sparse"


def test_active_set_shortcut_is_the_exact_minimiser_and_follows_the_active_set():
    # A car cuts in 18 m ahead of follower 2 at 13 m/s (15 m/s platoon): d_min to it binds.
    # (the active-set shortcut goes with OSQP; with DAQP only the unconstrained one is tried)
    exact = _mpc(("condensed", True), cutin_rows=True, solver="osqp")
    tight = _mpc(
        ("condensed", False),
        cutin_rows=True,
        eps_abs=1e-10,
        eps_rel=1e-10,
        max_iter=400_000,
        solver="osqp",
    )
    assert isinstance(exact.shortcut, LastActiveSet)
    for mpc in (exact, tight):
        mpc.reset(np.full(N_F, 15.0))
    x = np.concatenate([-20.0 * np.arange(1, N_F + 1), np.full(N_F, 15.0), np.zeros(N_F)])
    dt = exact.model.dt_s
    shortcut_steps = 0
    for k in range(6):  # the same QPs for both: the same state and U_{k-1}
        ref, lead = _refs(exact, t0=dt * k)
        ahead = np.full((exact.N, N_F), np.nan)
        ahead[:, 1] = -40.0 + 18.0 + 13.0 * dt * (k + np.arange(1, exact.N + 1))
        tight.u_prev = exact.u_prev.copy()
        a = exact.step(x, ref, lead, ahead)
        b = tight.step(x, ref, lead, ahead)
        assert a.status == b.status == "solved"
        assert exact.shortcut.active.rows.size > 0  # the intruder's rows hold
        # the minimiser OSQP approaches at 1e-10 (OSQP at 1e-6 is within ~1e-4 of it)
        np.testing.assert_allclose(a.u, b.u, atol=1e-6 if a.iterations == 0 else 1e-3)
        shortcut_steps += a.iterations == 0
        p, v, acc = exact.model.step(x[:N_F], x[N_F : 2 * N_F], x[2 * N_F :], a.u)
        x = np.concatenate([p, v, acc])
    assert shortcut_steps >= 5  # from the first active set on, no OSQP


def test_soft_qp_is_solved_to_its_kkt_optimum_by_every_path():
    # 25 m/s with 20 m gaps closing: no command keeps d_min, the soft QP decides.
    x = np.concatenate([np.array([-15.5, -35.5, -55.5, -75.5]), np.full(N_F, 25.0), np.zeros(N_F)])
    plans = {}
    for shortcut, solver in ((True, "daqp"), (False, "daqp"), (False, "osqp")):
        mpc = _mpc(("condensed", shortcut), solver=solver)
        mpc.reset(np.full(N_F, 25.0))
        ref, lead = _refs(mpc)
        qp = mpc.qp
        this = StepQP(qp, x, mpc.u_prev, ref, lead)
        q, lo_c, hi_c = this.q, this.lo_soft, this.hi
        step = mpc.step(x, ref, lead)
        assert step.status == "soft"
        plans[shortcut, solver] = du = mpc.plan
        # The soft QP written out with explicit slacks s >= 0 on the soft rows (penalty
        # rho s + rho s^2), checked by its own KKT conditions.
        H = np.kron(2.0 * qp.H1, np.eye(N_F))
        exact = solver == "daqp"
        viol, resid, slack = soft_kkt_gap(
            H,
            q,
            qp.A_dU.toarray(),
            qp.is_soft,
            lo_c,
            hi_c,
            mpc.cfg.slack_weight,
            du,
            1e-7 if exact else 1e-4,
        )
        assert slack > 0.1  # the penalty lets rows go
        assert viol < (1e-8 if exact else 1e-4) and resid < (1e-8 if exact else 1e-3)
    for plan in plans.values():
        np.testing.assert_allclose(plan, plans[True, "daqp"], atol=1e-4)  # OSQP: 1e-6


def test_runner_logs_solver_effort_and_times_its_parts(cfg):
    import time

    s = cfg.scenario("paper-s2")
    t0 = time.perf_counter()
    r = run(s, "mpc+q", cfg.error("affine"))
    wall = time.perf_counter() - t0
    assert r.timing["steps"] == s.steps
    parts = [r.timing[k] for k in ("reference", "mpc", "residual", "actuation", "log", "plant")]
    assert all(p > 0 for p in parts) and sum(parts) < wall
    f = r.steps[(r.steps.vehicle == 1) & (r.steps.solver_status != "")]
    shortcut = f.qp_iterations == 0
    assert shortcut.mean() > 0.5  # most steps of the paper's tests need no OSQP iteration
    assert (f.qp_time_s[shortcut] == 0).all() and (f.qp_time_s[~shortcut] > 0).all()
    assert (f.solve_time_s[~shortcut] >= f.qp_time_s[~shortcut]).all()


def test_twin_rows_are_exactly_the_duplicated_rows_of_the_qp():
    mpc = _mpc(("condensed", True), cutin_rows=True)
    A = mpc.qp.A_dU.toarray()
    _, first, inverse = np.unique(A, axis=0, return_index=True, return_inverse=True)
    groups = first[inverse.ravel()]  # one id per distinct row
    # rows with equal twin ids are equal rows, and equal rows have equal twin ids
    assert np.array_equal(groups[mpc.qp.twin], groups)
    assert np.unique(mpc.qp.twin).size == np.unique(groups).size < A.shape[0]


def test_a_degenerate_vertex_is_solved_to_its_kkt_optimum():
    # The reference 12 m inside d_min = 15 m: many rows bind at once (a degenerate vertex).
    mpc = _mpc(("condensed", True), limits=Limits(d_min_m=15.0, d_max_m=30.0))
    mpc.reset(np.full(N_F, 15.0))
    ref, lead = _refs(mpc, spacing=12.0)
    x = np.concatenate([-16.0 * np.arange(1, N_F + 1), np.full(N_F, 15.0), np.zeros(N_F)])
    this = StepQP(mpc.qp, x, mpc.u_prev, ref, lead)  # before step() moves U_{k-1}
    q, lo, hi = this.q, this.lo, this.hi
    assert mpc.step(x, ref, lead).status == "solved"
    H, A = np.kron(2.0 * mpc.qp.H1, np.eye(N_F)), mpc.qp.A_dU.toarray()
    r = A @ mpc.plan
    assert ((r <= lo + 1e-7) | (r >= hi - 1e-7)).sum() > mpc.N  # more rows held than one a step
    viol, resid = kkt_gap(H, q, A, lo, hi, mpc.plan, 1e-7)
    assert viol < 1e-8 and resid < 1e-8
    worse = mpc.plan.copy()
    worse[5] += 1e-3
    assert max(kkt_gap(H, q, A, lo, hi, worse, 1e-7)) > 1e-5


def test_active_set_moves_a_step_and_extends_to_the_new_last_step():
    from perl_sumo.control.active_set import ActiveSet

    qp = _mpc().qp
    N, step, fol, kind = qp.N, qp.row_step, qp.row_follower, qp.row_kind
    last = np.flatnonzero((kind == "spacing") & (fol == 2) & (step == N - 1))
    first = np.flatnonzero((kind == "accel") & (fol == 1) & (step == 0))
    held = ActiveSet(np.r_[last, first], np.array([-1, 1]), np.array([False, False]))
    moved = held.moved(qp.shift_dst)  # the step-0 row leaves the horizon
    assert [(kind[r], fol[r], step[r]) for r in moved.rows] == [("spacing", 2, N - 2)]
    grown = held.moved(qp.shift_dst, extend=qp.extend)
    assert [(kind[r], fol[r], step[r]) for r in grown.rows] == [
        ("spacing", 2, N - 2),
        ("spacing", 2, N - 1),
    ]
    assert list(grown.side) == [-1, -1]


def test_the_active_set_shortcut_solves_the_soft_qp_exactly_from_the_last_step():
    # 25 m/s, 15.5 m behind the leader at 15 m/s: no command keeps d_min for several steps;
    # from the second step on the last soft step's active set, moved, is the soft QP's optimum
    mpc = _mpc(("condensed", True), solver="osqp")
    mpc.reset(np.full(N_F, 25.0))
    x = np.concatenate([np.array([-15.5, -35.5, -55.5, -75.5]), np.full(N_F, 25.0), np.zeros(N_F)])
    dt, shortcut_steps = mpc.model.dt_s, 0
    for k in range(5):
        ref, lead = _refs(mpc, t0=dt * k)
        this = StepQP(mpc.qp, x, mpc.u_prev, ref, lead)
        step = mpc.step(x, ref, lead)
        assert step.status == "soft"
        if step.iterations == 0:  # the shortcut's: exact
            shortcut_steps += 1
            H = np.kron(2.0 * mpc.qp.H1, np.eye(N_F))
            viol, resid, slack = soft_kkt_gap(
                H,
                this.q,
                mpc.qp.A_dU.toarray(),
                mpc.qp.is_soft,
                this.lo_soft,
                this.hi,
                mpc.cfg.slack_weight,
                mpc.plan,
                1e-7,
            )
            assert viol < 1e-8 and resid < 1e-8 and slack > 0.1
        p, v, a = mpc.model.step(x[:N_F], x[N_F : 2 * N_F], x[2 * N_F :], step.u)
        x = np.concatenate([p, v, a])
    assert shortcut_steps >= 2


def test_mpcs_sharing_one_qp_step_as_if_each_had_its_own():
    # two platoons on one QP, stepped in turn: one cruising on its reference (the shortcut's
    # steps), one whose reference asks for 12 m inside d_min 15 m (the solver's); each MPC's
    # commands are those of an MPC with a QP of its own stepped alone
    limits = Limits(d_min_m=15.0, d_max_m=30.0)
    form = ("condensed", True)  # (with the shortcut)
    lone = [_mpc(form, limits=limits), _mpc(form, limits=limits)]
    first = _mpc(form, limits=limits)
    shared = [first, PlatoonMPC(first.cfg, 0.1, N_F, qp=first.qp)]
    assert shared[1].qp is first.qp and shared[1].solver is not first.solver
    spacing = (20.0, 12.0)
    xs = [
        np.concatenate([-s0 * np.arange(1, N_F + 1), np.full(N_F, 15.0), np.zeros(N_F)])
        for s0 in (20.0, 16.0)
    ]
    for mpc in lone + shared:
        mpc.reset(np.full(N_F, 15.0))
    statuses = set()
    for k in range(30):
        for i in (0, 1):
            ref, lead = _refs(lone[i], spacing=spacing[i], t0=0.1 * k)
            x = xs[i] + np.concatenate([np.full(N_F, 1.5 * k), np.zeros(2 * N_F)])
            alone, together = lone[i].step(x, ref, lead), shared[i].step(x, ref, lead)
            np.testing.assert_allclose(together.u, alone.u, rtol=0.0, atol=1e-12)
            statuses.add((i, alone.iterations > 0))
    assert {(0, False), (1, True)} <= statuses  # both paths were taken
    with pytest.raises(ValueError, match="qp: built for other"):
        PlatoonMPC(first.cfg, 0.1, N_F + 1, qp=first.qp)
