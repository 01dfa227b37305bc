"""The QPs the MPC meets, recorded in closed loop and solved again by each candidate solver.

Cases: the paper's tests (``paper-s1``/``paper-s2``, affine and quadratic error, ``mpc+q``,
point-mass plant); the shipped SUMO corridor (``mpc`` and ``mpc+q``, errors none and affine,
seeds 0-2; cut-ins and soft-QP steps); the shipped arterial (the same runs: 240 s through
signalised junctions and side-street traffic); an infeasible corridor (the same corridor with a
spacing band of 1 m, [25, 26] m around a 25.5 m reference, and accelerations limited to [-1, 1]
m/s^2: the free leader's speed changes in traffic cannot be followed inside that band, so the
hard QP is infeasible on about half of the steps, in long stretches); and ``paper-s2`` (affine,
``mpc``) for platoon sizes I and horizons N. Each step's QP is recorded by the MPC itself
(``PlatoonMPC(record=...)``: its inputs and its condensed vectors,
:class:`~perl_sumo.control.step_qp.StepQP`) and solved again, in order, in a tight loop, by:

* ``mpc``: the project's MPC step itself, :meth:`PlatoonMPC.step` replayed on the recorded
  inputs in order on a fresh MPC of the same configuration per run (the same path: ``replay
  differs`` counts the steps whose status or plan is not the recorded one); vectors, shortcut,
  solver and command, as the closed loop runs it;
* ``mpc-loop``: the same steps' wall time as they ran in the closed loop (interleaved with the
  plant's stepping, a cold cache, the recording's clock and copies); its ``cpu_*`` keys: the
  same steps' CPU time, the wall time less any wait for a core;
* ``osqp``, ``daqp``: the library's adapters (:mod:`perl_sumo.control.solvers`, the ones the MPC
  uses) alone on the recorded steps, set up once: OSQP on the condensed QP, warm-started as in
  the MPC (from the last plan shifted and its own multipliers); DAQP as the MPC hands it the QP,
  in z = dU - dU_unc (no linear term, the rows' margins over the unconstrained minimiser as
  bounds: :mod:`perl_sumo.control.daqp_solver`), from its own last working set, soft rows
  through its built-in soft constraints weighted to the same exact penalty;
* ``daqp-qp``: DAQP alone on the condensed QP as recorded, handed its finished vectors q, lo, hi
  (the linear term updated each step, otherwise as ``daqp``): the solver given the QP and
  nothing else, the reference of ``med/daqp-qp`` and ``p99/daqp-qp``;
* ``piqp``: PIQP's dense interface (interior point), set up once, data updated; explicit slacks
  (:class:`~perl_sumo.control.soft_qp.SoftQP`); on 50 steps spread evenly over the case (10
  with ``--quick``);
* ``slsqp``: ``scipy.optimize.minimize(method="SLSQP")``, the solver of the paper authors' code,
  started from the last solution; explicit slacks; on 20 of those steps (10): it is slow.

The MPC's replay and the two DAQP rows run in turn, :data:`REPLAYS` times, each step timed as
the least of them; the other candidates once. Every solver alone tries the hard QP and, if it
reports it infeasible, the soft QP (spacing, speed and cut-in rows relaxed by slacks with the
penalty rho s + rho s^2, acceleration rows hard down to the emergency deceleration); the MPC's
own order is :mod:`perl_sumo.control.mpc`'s. ``agree`` is the largest deviation of the first
move dU_{k|k} from a high-accuracy reference (Clarabel, tolerance 1e-10, on the same condensed
QP) over the sampled steps; ``med/daqp`` and ``p99/daqp`` are a row's median and p99 over the
``daqp`` adapter's, ``med/daqp-qp`` and ``p99/daqp-qp`` over ``daqp-qp``'s, in the same run.
DAQP runs up to I N = 1280 only, PIQP (dense) up to 640 (at 1280 it takes seconds a solve),
SLSQP up to 320.

The QPs are recorded by handing the run loop a recording MPC (``runner.run``'s
``mpc_factory``, see :func:`record`).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from perl_sumo.control.daqp_solver import OPTIMAL, workspaces
from perl_sumo.control.mpc import PlatoonMPC, RecordedQP
from perl_sumo.control.qp import PlatoonQP
from perl_sumo.control.soft_qp import SoftQP
from perl_sumo.control.solver import Solution
from perl_sumo.control.solvers import SOLVERS
from perl_sumo.control.step_qp import StepQP
from perl_sumo.experiments import runner

DENSE_MAX, PIQP_MAX, SLSQP_MAX = 1280, 640, 320
REPLAYS = 3
"""The MPC's replay and DAQP (both forms) run this many times over a case; each step's time is
the least of them (a shared machine's load spikes filtered; OSQP, PIQP and SLSQP run once)."""


@dataclasses.dataclass
class Case:
    """One benchmark case: the recorded QPs of one or more closed-loop runs of the same MPC."""

    name: str
    make: Callable[..., PlatoonMPC]
    """A fresh MPC of the runs' configuration (keyword arguments override, e.g. the
    formulation)."""
    runs: list[list[RecordedQP]]
    """Each run's recorded QPs, in order."""

    @property
    def records(self) -> list[RecordedQP]:
        return [r for recs in self.runs for r in recs]


def record(cfg, scenario, controller: str, error: str, seed: int, plant=None) -> tuple:
    """Run once with the MPC recording its QPs: (a factory of the run's MPC, its records)."""
    recs: list = []
    made: list = []

    def factory(*args, **kwargs):
        made.append(functools.partial(PlatoonMPC, *args, **kwargs))
        return PlatoonMPC(*args, record=recs, **kwargs)

    # the point-mass plant unless a plant is given (a scenario's sumo block would else choose
    # SUMO); the runner builds its MPC with the factory, which hands it a recorder
    runner.run(
        scenario, controller, cfg.error(error), seed, error, plant=plant, mpc_factory=factory
    )
    return made[0], recs


def record_sumo(cfg, root, scenario, controller, error, seed):
    """The MPC and the QPs it met in one SUMO run of ``scenario`` (see :func:`record`)."""
    from perl_sumo.sim.sumo.command import SumoRun
    from perl_sumo.sim.sumo.plant import SumoPlant

    plant = SumoPlant.from_scenario(scenario, root, SumoRun(seed=seed))
    return record(cfg, scenario, controller, error, seed, plant)


def infeasible_corridor(cfg):
    """The corridor with a 1 m spacing band and +-1 m/s^2: hard QP infeasible on long
    stretches (see the module docstring)."""
    s = cfg.scenario("corridor")
    lim = dataclasses.replace(
        s.mpc.limits, d_min_m=25.0, d_max_m=26.0, a_min_mps2=-1.0, a_max_mps2=1.0
    )
    return dataclasses.replace(
        s, name="corridor-infeasible", spacing_m=25.5, mpc=dataclasses.replace(s.mpc, limits=lim)
    )


def cases(cfg, root, quick: bool, sizes, horizons, log) -> list[Case]:
    out = []

    def add(name, runs):
        case = Case(name, runs[0][0], [recs for _, recs in runs])
        out.append(case)
        log(f"  recorded {name}: {len(case.records)} QPs")

    tests = (
        [("paper-s2", "affine")]
        if quick
        else [(s, e) for s in ("paper-s1", "paper-s2") for e in ("affine", "quadratic")]
    )
    for name, err in tests:
        add(f"{name}/{err}", [record(cfg, cfg.scenario(name), "mpc+q", err, 0)])
    corridor = cfg.scenario("corridor")
    seeds = [0] if quick else [0, 1, 2]
    combos = (
        [("mpc", "affine")]
        if quick
        else [(c, e) for c in ("mpc", "mpc+q") for e in ("none", "affine")]
    )
    add(
        f"corridor ({len(combos) * len(seeds)} runs)",
        [record_sumo(cfg, root, corridor, c, e, s) for c, e in combos for s in seeds],
    )
    arterial = cfg.scenario("arterial")
    add(
        f"arterial ({len(combos) * len(seeds)} runs)",
        [record_sumo(cfg, root, arterial, c, e, s) for c, e in combos for s in seeds],
    )
    bad = infeasible_corridor(cfg)
    add(
        f"corridor-infeasible ({len(seeds)} runs)",
        [record_sumo(cfg, root, bad, "mpc", "affine", s) for s in seeds],
    )
    base = cfg.scenario("paper-s2")
    for n in sizes:
        for horizon in horizons:
            s = dataclasses.replace(
                base, followers=n, mpc=dataclasses.replace(base.mpc, horizon=horizon)
            )
            add(f"paper-s2 I={n} N={horizon}", [record(cfg, s, "mpc", "affine", 0)])
    return out


# --- the benchmark's own candidates: the library's solver interface on the condensed QP ---------


class Dense:
    """A candidate's fixed data from the condensed ``qp``: 2H, A (dense), the explicit-slack
    soft QP (:class:`SoftQP`)."""

    own_active_set = False

    def __init__(self, qp: PlatoonQP):
        self.qp, self.nu = qp, qp.n * qp.N
        self.P = sp.csc_matrix(qp.pred.hessian2_dense())
        self.A = qp.A_dU.tocsc()
        soft = qp.is_soft
        self.soft_qp = SoftQP(
            self.P, self.A, np.flatnonzero(soft), np.flatnonzero(~soft), qp.cfg.slack_weight
        )

    def reset(self) -> None:
        pass

    def soft_data(self, step: StepQP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of the explicit-slack soft QP of ``step`` (infinite bounds as inf)."""
        q, lo, hi = self.soft_qp.vectors(step.q, step.lo_soft, step.hi)
        return q, _inf(lo), _inf(hi)


def _inf(b: np.ndarray) -> np.ndarray:
    return np.where(b >= 1e29, np.inf, np.where(b <= -1e29, -np.inf, b))


class DaqpQP:
    """DAQP on the condensed QP (q, lo, hi) as recorded: its linear term and bounds updated each
    step, hard then soft (DAQP's soft constraints, as the library adapter's:
    :func:`~perl_sumo.control.daqp_solver.workspaces`)."""

    own_active_set = True

    def __init__(self, qp: PlatoonQP):
        self.models = workspaces(qp, linear=True)

    def reset(self) -> None:
        pass

    def hard(self, step: StepQP) -> Solution:
        return self._solve(self.models[0], step.q, step.lo, step.hi)

    def soft(self, step: StepQP) -> Solution:
        return self._solve(self.models[1], step.q, step.lo_soft, step.hi)

    @staticmethod
    def _solve(model, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Solution:
        model.update(f=q, bupper=hi, blower=lo)
        x, _, flag, info = model.solve()
        return Solution(x if flag in OPTIMAL else None, info["solve_time"], info["iterations"])


class Piqp(Dense):
    """PIQP's dense interface (interior point): set up on the first solve, data updated."""

    def __init__(self, qp: PlatoonQP):
        import piqp

        super().__init__(qp)
        self.piqp = piqp
        self.solvers = [piqp.DenseSolver(), piqp.DenseSolver()]
        self.G = np.asfortranarray(self.A.toarray())
        self.Gs = np.asfortranarray(self.soft_qp.A.toarray())
        self.set = [False, False]

    def _solve(self, which, P, c, G, lo, hi) -> Solution:
        solver = self.solvers[which]
        if not self.set[which]:
            solver.setup(np.asfortranarray(P.toarray()), c, G=G, h_l=lo, h_u=hi)
            self.set[which] = True
        else:
            solver.update(c=c, h_l=lo, h_u=hi)
        status = solver.solve()
        info = solver.result.info
        x = solver.result.x if status == self.piqp.PIQP_SOLVED else None
        return Solution(None if x is None else x[: self.nu], info.run_time, int(info.iter))

    def hard(self, step: StepQP) -> Solution:
        return self._solve(0, self.P, step.q, self.G, _inf(step.lo), _inf(step.hi))

    def soft(self, step: StepQP) -> Solution:
        q, lo, hi = self.soft_data(step)
        return self._solve(1, self.soft_qp.P, q, self.Gs, lo, hi)


class Slsqp(Dense):
    """``scipy.optimize.minimize(method="SLSQP")``, started from its last solution."""

    def __init__(self, qp: PlatoonQP):
        from scipy.optimize import minimize  # imported here: never in the MPC's loop

        super().__init__(qp)
        self.minimize = minimize
        self.x = None

    def _solve(self, P, q, A, lo, hi, x0) -> np.ndarray | None:
        A = A.toarray()
        up, dn = np.isfinite(hi), np.isfinite(lo)
        Au, Ad = A[up], A[dn]
        cons = [
            {"type": "ineq", "fun": lambda x: hi[up] - Au @ x, "jac": lambda x: -Au},
            {"type": "ineq", "fun": lambda x: Ad @ x - lo[dn], "jac": lambda x: Ad},
        ]
        Pd = P.toarray()
        res = self.minimize(
            lambda x: 0.5 * x @ Pd @ x + q @ x,
            x0,
            jac=lambda x: Pd @ x + q,
            constraints=cons,
            method="SLSQP",
            options={"maxiter": 500, "ftol": 1e-12},
        )
        return res.x if res.success else None

    def hard(self, step: StepQP) -> Solution:
        x0 = np.zeros(self.nu) if self.x is None else self.x
        x = self._solve(self.P, step.q, self.A, _inf(step.lo), _inf(step.hi), x0)
        self.x = x if x is not None else self.x
        return Solution(x, float("nan"), 0)

    def soft(self, step: StepQP) -> Solution:
        x0 = np.zeros(self.nu) if self.x is None else self.x
        q, lo, hi = self.soft_data(step)
        xs = self._solve(
            self.soft_qp.P,
            q,
            self.soft_qp.A,
            lo,
            hi,
            np.concatenate([x0, np.zeros(self.soft_qp.ns)]),
        )
        self.x = None if xs is None else xs[: self.nu]
        return Solution(self.x, float("nan"), 0)


class Clarabel(Dense):
    """The reference: Clarabel (interior point), tolerance 1e-10, set up each solve."""

    def _solve(self, P, q, A, lo, hi) -> np.ndarray | None:
        import clarabel

        A = A.tocsr()
        up, dn = np.isfinite(hi), np.isfinite(lo)
        G = sp.vstack([A[up], -A[dn]], format="csc")
        b = np.concatenate([hi[up], -lo[dn]])
        s = clarabel.DefaultSettings()
        s.verbose, s.tol_gap_abs, s.tol_gap_rel, s.tol_feas = False, 1e-10, 1e-10, 1e-10
        sol = clarabel.DefaultSolver(
            sp.triu(P, format="csc"), q, G, b, [clarabel.NonnegativeConeT(b.size)], s
        ).solve()
        return np.array(sol.x) if str(sol.status) == "Solved" else None

    def hard(self, step: StepQP) -> Solution:
        return Solution(self._solve(self.P, step.q, self.A, _inf(step.lo), _inf(step.hi)), 0.0, 0)

    def soft(self, step: StepQP) -> Solution:
        x = self._solve(self.soft_qp.P, *self._soft_qp_data(step))
        return Solution(None if x is None else x[: self.nu], 0.0, 0)

    def _soft_qp_data(self, step):
        q, lo, hi = self.soft_data(step)
        return q, self.soft_qp.A, lo, hi


CANDIDATES = SOLVERS.copy()
"""The library's solvers and the benchmark's own candidates, by name."""
CANDIDATES["daqp-qp"] = DaqpQP
CANDIDATES["piqp"] = Piqp
CANDIDATES["slsqp"] = Slsqp
LIMITS = {"daqp": DENSE_MAX, "daqp-qp": DENSE_MAX, "piqp": PIQP_MAX, "slsqp": SLSQP_MAX}
"""The largest I N each candidate is run on."""


def solve(solver, step: StepQP) -> Solution:
    """The hard QP, and if the solver reports it infeasible, the soft QP."""
    sol = solver.hard(step)
    return sol if sol.du is not None else solver.soft(step)


def _stats(t_s: np.ndarray) -> dict:
    us = 1e6 * t_s
    return {
        "median_us": float(np.median(us)),
        "p95_us": float(np.percentile(us, 95)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
    }


def replay(case: Case) -> tuple[list[float], list[np.ndarray], int]:
    """The MPC's steps replayed in order on the recorded inputs, a fresh MPC of the case's
    configuration per run, each step timed: (times [s], plans, steps whose status or plan is
    not the recorded one)."""
    times, plans, differs = [], [], 0
    clock = time.perf_counter
    for recs in case.runs:
        mpc = case.make()
        mpc.reset(recs[0].step.u_prev)
        for r in recs:
            x, ref, leader_p, ahead_p = r.step.inputs()
            t0 = clock()
            out = mpc.step(x, ref, leader_p, ahead_p)
            times.append(clock() - t0)
            plans.append(mpc.plan)
            differs += out.status != r.status or not np.array_equal(mpc.plan, r.du)
    return times, plans, differs


def _solve_all(solver, recs: list[RecordedQP], idx, n: int) -> tuple[np.ndarray, dict, int]:
    """``solver`` on the recorded steps ``idx`` in order, each timed: (times [s], first moves
    by step, failures)."""
    times, moves, failed = [], {}, 0
    clock = time.perf_counter
    for k in idx:
        step = recs[k].step
        t0 = clock()
        x = solve(solver, step).du
        times.append(clock() - t0)
        failed += x is None
        moves[int(k)] = None if x is None else np.array(x[:n])
    return np.array(times), moves, failed


def _available(cls, qp: PlatoonQP) -> bool:
    """Whether the candidate ``cls`` can be set up here (its package installed)."""
    try:
        cls(qp)
    except ImportError:
        return False
    return True


def solve_case(case: Case, samples: int, log, slsqp_n: int | None = None) -> list[dict]:
    """The MPC (replayed, and as it ran) and every candidate on the recorded QPs of ``case``,
    timed: the MPC, OSQP and DAQP on all of them in order (their warm starts), PIQP on
    ``samples`` of them (evenly spread), SLSQP on the first ``slsqp_n`` of those (all by
    default)."""
    qp = case.make(formulation="condensed").qp  # the recorded QPs' condensed form
    n, recs = qp.n, case.records
    soft = np.array([r.status == "soft" for r in recs])
    sample = np.unique(np.linspace(0, len(recs) - 1, min(samples, len(recs))).astype(int))
    reference = Clarabel(qp)
    ref = {int(k): solve(reference, recs[k].step).du for k in sample}
    ref = {k: None if x is None else x[:n] for k, x in ref.items()}
    rows: list[dict] = []

    def row(name, times, moves, failed, steps, **extra):
        agree = [
            float(np.abs(moves[k] - ref[k]).max())
            for k in ref
            if k in moves and moves[k] is not None and ref[k] is not None
        ]
        out = {"case": case.name, "solver": name, "steps": steps, "soft_share": soft.mean()}
        out |= _stats(np.asarray(times)) | {"failed": failed} | extra
        out["agree_max"] = max(agree) if agree else float("nan")
        if name.startswith("mpc") or soft.any():
            st = np.asarray(times)[soft[: len(times)]] if name != "slsqp" else np.zeros(0)
            out["soft_p99_us"] = float(1e6 * np.percentile(st, 99)) if st.size else float("nan")
        rows.append(out)
        log(
            f"  {case.name} {name}: median {out['median_us']:.0f} us, p99 {out['p99_us']:.0f}"
            f" us, max {out['max_us']:.0f} us"
        )

    fits = {
        name: cls
        for name, cls in CANDIDATES.items()
        if qp.n * qp.N <= LIMITS.get(name, qp.n * qp.N) and _available(cls, qp)
    }
    dense = [name for name in fits if name.startswith("daqp")]
    # the MPC's replay and DAQP's rows in turn, REPLAYS times: each step's least time of them
    best: dict[str, np.ndarray] = {}
    answers: dict[str, tuple[dict, int]] = {}  # each DAQP row's first moves and failures
    for _ in range(REPLAYS):
        times, plans, differs = replay(case)
        best["mpc"] = np.minimum(best.get("mpc", np.inf), times)
        for name in dense:
            these, *answers[name] = _solve_all(fits[name](qp), recs, range(len(recs)), n)
            best[name] = np.minimum(best.get(name, np.inf), these)
    moves = {int(k): plans[k][:n] for k in sample}
    row("mpc", best["mpc"], moves, 0, len(recs), replay_differs=differs)
    loop_moves = {int(k): recs[k].du[:n] for k in sample}
    row("mpc-loop", [r.solve_time_s for r in recs], loop_moves, 0, len(recs))
    cpu = _stats(np.array([r.cpu_time_s for r in recs]))  # the same steps' CPU time
    rows[-1] |= {f"cpu_{k}": v for k, v in cpu.items()}
    for name, cls in fits.items():
        if name in dense:
            row(name, best[name], *answers[name], len(recs))
            continue
        few = sample[: slsqp_n if name == "slsqp" else None]
        times, moves, failed = _solve_all(
            cls(qp), recs, range(len(recs)) if name in SOLVERS else few, n
        )
        row(name, times, moves, failed, len(times))
    for ref, key in (("daqp", "daqp"), ("daqp-qp", "daqp_qp")):
        base = next((r for r in rows if r["solver"] == ref), None)
        for r in rows if base is not None else []:
            r[f"median_over_{key}"] = r["median_us"] / base["median_us"]
            r[f"p99_over_{key}"] = r["p99_us"] / base["p99_us"]
    return rows


def qp_section(cfg, root, quick: bool, sizes, horizons, log) -> list[dict]:
    out = []
    for case in cases(cfg, root, quick, sizes, horizons, log):
        out += solve_case(case, 10 if quick else 50, log, 10 if quick else 20)
    return out


QP_COLS = [
    ("case", "case", "s"),
    ("solver", "solver", "s"),
    ("steps", "steps", "d"),
    ("soft_share", "soft", ".2f"),
    ("median_us", "median us", ".1f"),
    ("p95_us", "p95 us", ".1f"),
    ("p99_us", "p99 us", ".1f"),
    ("max_us", "max us", ".1f"),
    ("soft_p99_us", "soft p99 us", ".1f"),
    ("median_over_daqp", "med/daqp", ".2f"),
    ("p99_over_daqp", "p99/daqp", ".2f"),
    ("median_over_daqp_qp", "med/daqp-qp", ".2f"),
    ("p99_over_daqp_qp", "p99/daqp-qp", ".2f"),
    ("failed", "failed", "d"),
    ("replay_differs", "replay differs", "d"),
    ("agree_max", "first move vs ref", ".1e"),
]
