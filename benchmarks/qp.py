"""The QPs the MPC meets, recorded in closed loop and solved again by each candidate solver.

Cases: the paper's tests (``paper-s1``/``paper-s2``, affine and quadratic error, ``mpc+q``,
point-mass plant); the shipped SUMO corridor (``mpc`` and ``mpc+q``, errors none and affine,
seeds 0-2; cut-ins and soft-QP steps); the shipped arterial (the same runs: 240 s through
signalised junctions and side-street traffic); an infeasible corridor (the same corridor with a
spacing band of 1 m, [25, 26] m around a 25.5 m reference, and accelerations limited to [-1, 1]
m/s^2: the free leader's speed changes in traffic cannot be followed inside that band, so the
hard QP is infeasible on about half of the steps, in long stretches); and ``paper-s2`` (affine,
``mpc``) for platoon sizes I and horizons N. Each step's condensed QP is recorded by the MPC
itself (``PlatoonMPC(record=...)``) and solved again, in order, by:

* ``mpc``: the project's MPC as it ran (its own wall time per step, from the closed loop; its
  row's ``cpu_*`` keys: the same steps' CPU time, the wall time less any wait for a core);
* ``osqp``: plain OSQP on the condensed QP, set up once, warm-started from its last solution,
  tolerance 1e-6; the soft QP with explicit slacks;
* ``daqp``: DAQP, set up once, f and bounds updated (its own warm start), soft rows through its
  built-in soft constraints weighted to the same exact penalty (the MPC's solver alone);
* ``piqp``: PIQP's dense interface (interior point), set up once, data updated; explicit slacks;
  on 50 steps spread evenly over the case (10 with ``--quick``);
* ``slsqp``: ``scipy.optimize.minimize(method="SLSQP")``, the solver of the paper authors' code,
  started from the last solution; explicit slacks; on 20 of those steps (10): it is slow.

Every solver first tries the hard QP and, if it reports it infeasible, the soft QP (spacing,
speed and cut-in rows relaxed by slacks with the penalty rho s + rho s^2, acceleration rows hard
down to the emergency deceleration). ``agree`` is the largest deviation of the first move
dU_{k|k} from a high-accuracy reference (Clarabel, tolerance 1e-10, on the same formulation) over
the sampled steps. DAQP runs up to I N = 1280 only, PIQP (dense) up to 640 (at 1280 it takes
seconds a solve), SLSQP up to 320.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import osqp
import scipy.sparse as sp

from perl_sumo.control.dense_qp import DenseQP
from perl_sumo.control.mpc import PlatoonMPC
from perl_sumo.experiments import runner

DENSE_MAX, PIQP_MAX, SLSQP_MAX = 1280, 640, 320


@dataclasses.dataclass
class Case:
    """One benchmark case: recorded QPs of one or more closed-loop runs of the same MPC."""

    name: str
    mpc: PlatoonMPC
    records: list


def record(cfg, scenario, controller: str, error: str, seed: int, plant=None) -> tuple:
    """Run once with the MPC recording its QPs; (the run's MPC, its records)."""
    recs: list = []
    made: list = []

    def factory(*args, **kwargs):
        made.append(PlatoonMPC(*args, record=recs, **kwargs))
        return made[-1]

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
        mpc, recs = runs[0][0], [r for _, rs in runs for r in rs]
        out.append(Case(name, mpc, recs))
        log(f"  recorded {name}: {len(recs)} QPs")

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


# --- the candidate solvers: hard QP, then the soft QP if it is infeasible ---------------------


class Problem:
    """A case's fixed data: 2H, A, the soft rows, rho; the explicit-slack soft QP's matrices."""

    def __init__(self, mpc: PlatoonMPC):
        qp = mpc.qp
        self.qp, self.n, self.rho = qp, mpc.n, mpc.cfg.slack_weight
        self.P = sp.kron(2.0 * qp.H1, sp.identity(mpc.n), format="csc")
        self.A = qp.A_dU.tocsc()
        self.soft = qp.is_soft
        ns, nu = int(self.soft.sum()), self.P.shape[0]
        self.ns, self.nu = ns, nu
        As, Ah, eye = self.A[self.soft], self.A[~self.soft], sp.identity(ns)
        self.Ps = sp.block_diag([self.P, 2.0 * self.rho * sp.identity(ns)], format="csc")
        self.As = sp.vstack(
            [
                sp.hstack([As, eye]),
                sp.hstack([As, -eye]),
                sp.hstack([Ah, sp.csr_matrix((Ah.shape[0], ns))]),
                sp.hstack([sp.csr_matrix((ns, nu)), eye]),
            ],
            format="csc",
        )

    def soft_data(self, r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of the explicit-slack soft QP of record ``r`` (infinite bounds as inf)."""
        s, inf = self.soft, np.full(self.ns, np.inf)
        lo = np.concatenate([r.lo_soft[s], -inf, r.lo_soft[~s], np.zeros(self.ns)])
        hi = np.concatenate([inf, r.hi[s], r.hi[~s], inf])
        q = np.concatenate([r.q, np.full(self.ns, self.rho)])
        return q, _inf(lo), _inf(hi)


def _inf(b: np.ndarray) -> np.ndarray:
    return np.where(b >= 1e29, np.inf, np.where(b <= -1e29, -np.inf, b))


class OsqpPlain:
    def __init__(self, pb: Problem):
        self.pb = pb
        opts = dict(verbose=False, eps_abs=1e-6, eps_rel=1e-6, polishing=False, max_iter=10000)
        m, ms = pb.A.shape[0], pb.As.shape[0]
        self.hard = osqp.OSQP()
        self.hard.setup(pb.P, np.zeros(pb.nu), pb.A, -np.ones(m), np.ones(m), **opts)
        self.soft = osqp.OSQP()
        self.soft.setup(pb.Ps, np.zeros(pb.nu + pb.ns), pb.As, -np.ones(ms), np.ones(ms), **opts)

    def __call__(self, r):
        self.hard.update(q=r.q, l=np.clip(r.lo, -1e30, 1e30), u=np.clip(r.hi, -1e30, 1e30))
        res = self.hard.solve(raise_error=False)
        if res.info.status_val == osqp.SolverStatus.OSQP_SOLVED:
            return res.x[: self.pb.nu]
        q, lo, hi = self.pb.soft_data(r)
        self.soft.update(q=q, l=np.clip(lo, -1e30, 1e30), u=np.clip(hi, -1e30, 1e30))
        res = self.soft.solve(raise_error=False)
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        return res.x[: self.pb.nu] if ok else None


class Daqp:
    def __init__(self, pb: Problem):
        self.d = DenseQP(pb.qp, pb.rho)

    def __call__(self, r):
        x = self.d.hard(r.q, r.lo, r.hi)[0]
        return x if x is not None else self.d.soft(r.q, r.lo_soft, r.hi)[0]


class Piqp:
    def __init__(self, pb: Problem):
        import piqp

        self.piqp, self.pb = piqp, pb
        self.hard, self.soft = piqp.DenseSolver(), piqp.DenseSolver()
        self.G, self.Gs = np.asfortranarray(pb.A.toarray()), np.asfortranarray(pb.As.toarray())
        self.set = [False, False]

    def _solve(self, which, P, c, G, lo, hi):
        solver = (self.hard, self.soft)[which]
        if not self.set[which]:
            solver.setup(np.asfortranarray(P.toarray()), c, G=G, h_l=lo, h_u=hi)
            self.set[which] = True
        else:
            solver.update(c=c, h_l=lo, h_u=hi)
        status = solver.solve()
        return solver.result.x if status == self.piqp.PIQP_SOLVED else None

    def __call__(self, r):
        pb = self.pb
        x = self._solve(0, pb.P, r.q, self.G, _inf(r.lo), _inf(r.hi))
        if x is None:
            q, lo, hi = pb.soft_data(r)
            x = self._solve(1, pb.Ps, q, self.Gs, lo, hi)
        return None if x is None else x[: pb.nu]


class Slsqp:
    def __init__(self, pb: Problem):
        from scipy.optimize import minimize  # imported here: never in the MPC's loop

        self.minimize, self.pb = minimize, pb
        self.x = None

    def _solve(self, P, q, A, lo, hi, x0):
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

    def __call__(self, r):
        pb = self.pb
        x0 = np.zeros(pb.nu) if self.x is None else self.x
        x = self._solve(pb.P, r.q, pb.A, _inf(r.lo), _inf(r.hi), x0)
        if x is None:
            q, lo, hi = pb.soft_data(r)
            xs = self._solve(pb.Ps, q, pb.As, lo, hi, np.concatenate([x0, np.zeros(pb.ns)]))
            x = None if xs is None else xs[: pb.nu]
        self.x = x
        return x


def reference(pb: Problem, r) -> np.ndarray | None:
    """The first move by Clarabel (interior point, tolerance 1e-10): hard QP, else soft."""
    import clarabel

    def solve(P, q, A, lo, hi):
        up, dn = np.isfinite(hi), np.isfinite(lo)
        G = sp.vstack([A[up], -A[dn]], format="csc")
        b = np.concatenate([hi[up], -lo[dn]])
        s = clarabel.DefaultSettings()
        s.verbose, s.tol_gap_abs, s.tol_gap_rel, s.tol_feas = False, 1e-10, 1e-10, 1e-10
        sol = clarabel.DefaultSolver(
            sp.triu(P, format="csc"), q, G, b, [clarabel.NonnegativeConeT(b.size)], s
        ).solve()
        return np.array(sol.x) if str(sol.status) == "Solved" else None

    x = solve(pb.P, r.q, pb.A.tocsr(), _inf(r.lo), _inf(r.hi))
    if x is None:
        q, lo, hi = pb.soft_data(r)
        x = solve(pb.Ps, q, pb.As.tocsr(), lo, hi)
    return None if x is None else x[: pb.n]


SOLVERS = {"osqp": OsqpPlain, "daqp": Daqp, "piqp": Piqp, "slsqp": Slsqp}


def _stats(t_s: np.ndarray) -> dict:
    us = 1e6 * t_s
    return {
        "median_us": float(np.median(us)),
        "p95_us": float(np.percentile(us, 95)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
    }


def solve_case(case: Case, samples: int, log, slsqp_n: int | None = None) -> list[dict]:
    """Every solver on the recorded QPs of ``case``, timed: OSQP and DAQP on all of them in
    order (their warm starts), PIQP on ``samples`` of them (evenly spread), SLSQP on the first
    ``slsqp_n`` of those (all by default)."""
    pb = Problem(case.mpc)
    recs = case.records
    soft = np.array([r.status == "soft" for r in recs])
    sample = np.unique(np.linspace(0, len(recs) - 1, min(samples, len(recs))).astype(int))
    ref = {int(k): reference(pb, recs[k]) for k in sample}
    rows = []

    def row(name, times, moves, failed, steps):
        agree = [
            float(np.abs(moves[k] - ref[k]).max())
            for k in ref
            if k in moves and moves[k] is not None and ref[k] is not None
        ]
        out = {"case": case.name, "solver": name, "steps": steps, "soft_share": soft.mean()}
        out |= _stats(np.asarray(times)) | {"failed": failed}
        out["agree_max"] = max(agree) if agree else float("nan")
        if name == "mpc" or soft.any():
            st = np.asarray(times)[soft[: len(times)]] if name != "slsqp" else np.zeros(0)
            out["soft_p99_us"] = float(1e6 * np.percentile(st, 99)) if st.size else float("nan")
        rows.append(out)
        log(f"  {case.name} {name}: median {out['median_us']:.0f} us, max {out['max_us']:.0f} us")

    mpc_moves = {int(k): recs[k].du[: pb.n] for k in sample}
    row("mpc", [r.solve_time_s for r in recs], mpc_moves, 0, len(recs))
    cpu = _stats(np.array([r.cpu_time_s for r in recs]))  # the same steps' CPU time
    rows[-1] |= {f"cpu_{k}": v for k, v in cpu.items()}
    log(
        f"  {case.name} mpc CPU time: median {cpu['median_us']:.0f}, "
        f"p99 {cpu['p99_us']:.0f}, max {cpu['max_us']:.0f} us"
    )
    size = pb.nu
    for name, cls in SOLVERS.items():
        limit = {"daqp": DENSE_MAX, "piqp": PIQP_MAX, "slsqp": SLSQP_MAX}.get(name)
        if limit is not None and size > limit:
            continue
        try:
            solver = cls(pb)
        except ImportError:
            continue
        idx = (
            range(len(recs))
            if name in ("osqp", "daqp")
            else sample[: slsqp_n if name == "slsqp" else None]
        )
        times, moves, failed = [], {}, 0
        clock = time.perf_counter
        for k in idx:
            t0 = clock()
            x = solver(recs[k])
            times.append(clock() - t0)
            failed += x is None
            moves[int(k)] = None if x is None else np.array(x[: pb.n])  # solvers reuse buffers
        row(name, times, moves, failed, len(times))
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
    ("failed", "failed", "d"),
    ("agree_max", "first move vs ref", ".1e"),
]
