"""Exact solutions of the MPC's QP from a guessed active set, proved by its KKT conditions.

The MPC's QP over the command changes dU (condensed form, see :mod:`perl_sumo.control.mpc`) is

    min 1/2 dU' 2H dU + q' dU   s.t.   lo <= g0 + A dU <= hi

with g0 the rows at the free response. Its soft variant adds, for each soft row, the penalty
rho d + rho d^2 of the distance d by which the row leaves its band. Between two control steps
the active set (which rows sit at a bound, which soft rows are violated) rarely changes, so the
last one, shifted by a step, is a good guess. With the guessed rows R held (at bound b_R, or
violated with d = sigma (a'dU - b)), stationarity gives

    dU = dU_unc - (2H)^-1 A_R' lam,    (A_R (2H)^-1 A_R' + D) lam = A_R dU_unc - c,

with D = 1/(2 rho) and c = b - sigma/2 for violated rows, D = 0 and c = b for rows at a bound,
and (2H)^-1 cheap through the platoon's structure: K (x) E_I, or block-diagonal with one K_i
per follower when each has its own model. The result is the QP's
minimiser if and only if (convex QP, KKT conditions) every other row holds, every multiplier of
a held row has its bound's sign (sigma lam >= 0; for a soft row also sigma lam <= rho), and every
violated row is violated (sigma lam >= rho). Otherwise the guess is corrected (violated rows
join, wrong-signed ones leave, soft rows switch between held and violated) a few times; if it
still fails (or the vertex is degenerate), None tells the caller to use the QP solver.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.linalg.lapack

TOL_ROW = 1e-7
"""A row counts as violated beyond this [its unit: m, m/s or m/s^2]."""
TOL_SIGN = 1e-9
"""Multipliers within this of a sign (or of rho) count as that sign [the objective's unit per
the row's unit]."""
TOL_HELD = 1e-12
"""A held row whose multiplier is within this of zero is left out of the active set handed on
(it holds by chance, not by force) [as TOL_SIGN]."""
TOL_PIVOT = 1e-7
"""The KKT matrix's Cholesky factor is degenerate when its smallest diagonal entry is below
this times its largest (rows at a bound that depend on one another) [-]."""
TOL_RANK = 1e-10
"""Pivoted Cholesky's rank tolerance, relative to the KKT matrix's largest diagonal entry [-]."""
FINITE_BOUND = 1e29
"""A bound at or beyond this in magnitude is absent (OSQP's infinity, 1e30): its row cannot be
held [the row's unit]."""


@dataclass(frozen=True)
class ActiveSet:
    """Rows held at a bound (``side`` +1 upper, -1 lower), ``violated`` for soft rows outside
    their band."""

    rows: np.ndarray
    side: np.ndarray
    violated: np.ndarray

    @classmethod
    def empty(cls) -> ActiveSet:
        """The empty set (:data:`EMPTY`: one shared instance, its arrays read-only)."""
        return EMPTY

    def moved(
        self, dst: np.ndarray, keep_violated: bool = True, extend: np.ndarray | None = None
    ) -> ActiveSet:
        """The set one step later: row r becomes ``dst[r]`` (-1: gone). With ``extend`` (a
        row's twin one step later, -1: none), rows that land on the horizon's last-but-one
        step bring their row on the new last step along (a constraint that binds to the end
        of the horizon binds there too)."""
        rows = dst[self.rows]
        ok = rows >= 0
        if not keep_violated:
            ok &= ~self.violated
        rows, side, viol = rows[ok], self.side[ok], self.violated[ok]
        if extend is not None and rows.size:
            nxt = extend[rows]
            more = nxt >= 0
            rows = np.concatenate([rows, nxt[more]])
            side = np.concatenate([side, side[more]])
            viol = np.concatenate([viol, viol[more]])
        return ActiveSet(rows, side, viol)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


EMPTY = ActiveSet(
    _frozen(np.zeros(0, dtype=int)),
    _frozen(np.zeros(0, dtype=int)),
    _frozen(np.zeros(0, dtype=bool)),
)
"""The empty active set (no row held): the unconstrained minimiser's."""


def _one_per_twin(
    S: np.ndarray,
    side: np.ndarray,
    viol: np.ndarray,
    twin: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of held rows with the same expression (``twin``: one id per distinct row of A), only
    the tightest bound can be held; holding two would make the KKT system singular. (Violated
    soft rows each pay their own penalty and all stay.)"""
    key = np.where(viol, -1 - np.arange(S.size), twin[S])  # violated rows: unique keys
    if np.unique(key).size == key.size:
        return S, side, viol
    tight = np.where(side > 0, -hi[S], lo[S])  # larger: tighter
    order = np.lexsort((-tight, key))
    first = np.ones(order.size, dtype=bool)
    first[1:] = key[order][1:] != key[order][:-1]
    keep = np.sort(order[first])
    return S[keep], side[keep], viol[keep]


def _independent(M: np.ndarray) -> np.ndarray:
    """Indices of a largest well-conditioned subset of the rows behind the Gram-like matrix
    ``M`` = A_S (2H)^-1 A_S' + D (pivoted Cholesky, LAPACK dpstrf), in order."""
    _, piv, rank, _ = scipy.linalg.lapack.dpstrf(M, tol=TOL_RANK * float(np.diag(M).max()), lower=1)
    return np.sort(piv[:rank] - 1)


def solve(
    guess: ActiveSet,
    du_unc: np.ndarray,
    rows_of: Callable[[np.ndarray], np.ndarray],
    A_rows: Callable[[np.ndarray], np.ndarray],
    K: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    twin: np.ndarray,
    soft: np.ndarray | None = None,
    rho: float = 0.0,
    tries: int = 4,
) -> tuple[np.ndarray, ActiveSet] | None:
    """The minimiser dU and its active set, or None; see the module docstring.

    ``du_unc`` is the unconstrained minimiser, ``rows_of(dU)`` the rows g0 + A dU, ``A_rows(S)``
    the rows S of A (dense, shape (|S|, I N)), ``K`` = (2 H_1)^-1 (N x N), or (I, N, N) with
    follower i's own (2 H_i)^-1, ``twin`` one id per
    distinct row of A (rows with equal ids are the same expression); ``soft`` marks the
    soft rows (None: the hard QP) whose penalty weight is ``rho``.
    """
    S, side, viol = _one_per_twin(guess.rows, guess.side, guess.violated, twin, lo, hi)
    N = K.shape[-1]
    n = du_unc.size // N
    g0 = None
    for _ in range(tries):
        if S.size == 0:
            dU, lam = du_unc, np.zeros(0)
        else:
            if g0 is None:
                g0 = rows_of(np.zeros_like(du_unc))
            A_S = A_rows(S)
            if K.ndim == 2:
                Z = (K @ A_S.reshape(S.size, N, n)).reshape(S.size, N * n)  # (2H)^-1 A_S'
            else:
                Z = np.einsum("ijl,sli->sji", K, A_S.reshape(S.size, N, n)).reshape(S.size, N * n)
            M = A_S @ Z.T
            M[np.diag_indices_from(M)] += np.where(viol, 0.5 / rho if rho > 0 else 0.0, 0.0)
            try:
                L = np.linalg.cholesky(M)
                if np.diag(L).min() < TOL_PIVOT * np.diag(L).max():
                    raise np.linalg.LinAlgError
            except np.linalg.LinAlgError:  # degenerate: more rows at a bound than needed
                keep = _independent(M)
                S, side, viol, A_S, Z = S[keep], side[keep], viol[keep], A_S[keep], Z[keep]
                M = M[np.ix_(keep, keep)]
                try:
                    L = np.linalg.cholesky(M)
                except np.linalg.LinAlgError:
                    return None
            b = np.where(side > 0, hi[S], lo[S]) - g0[S]
            c = b - np.where(viol, 0.5 * side, 0.0)
            lam = scipy.linalg.cho_solve((L, True), A_S @ du_unc - c)
            dU = du_unc - Z.T @ lam
        r = rows_of(dU)
        outside = (r < lo - TOL_ROW) | (r > hi + TOL_ROW)
        outside[S] = False
        sl = side * lam
        leave = ~viol & (sl < -TOL_SIGN)  # held, but pulling the wrong way
        if soft is None:
            to_viol = np.zeros(S.size, dtype=bool)
        else:
            to_viol = ~viol & soft[S] & (sl > rho + TOL_SIGN)  # its penalty cannot hold it
        to_held = viol & (sl < rho - TOL_SIGN)  # not violated after all
        if not (outside.any() or leave.any() or to_viol.any() or to_held.any()):
            held = viol | (np.abs(lam) > TOL_HELD)
            return dU, ActiveSet(S[held], side[held], viol[held])
        viol = (viol | to_viol) & ~to_held
        new = np.flatnonzero(outside)
        stay = ~leave
        S = np.concatenate([S[stay], new])
        side = np.concatenate([side[stay], np.where(r[new] > hi[new], 1, -1)])
        viol = np.concatenate([viol[stay], np.zeros(new.size, dtype=bool)])
        bound = np.where(side > 0, hi[S], lo[S])
        finite = np.abs(bound) < FINITE_BOUND  # a row without that bound cannot hold
        S, side, viol = _one_per_twin(S[finite], side[finite], viol[finite], twin, lo, hi)
    return None
