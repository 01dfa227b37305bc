"""Test helper: independent checks of a QP solution (KKT conditions, no solver of the package)
and the soft QP written out with explicit slacks by hand."""

import numpy as np


def kkt_gap(H, q, A, lo, hi, du, tol_row):
    """How far ``du`` is from proving itself the minimiser of 1/2 du' H du + q' du subject to
    lo <= A du <= hi by the KKT conditions: the largest row violation, and the residual of
    stationarity with multipliers of the right sign on the rows at a bound (non-negative least
    squares), relative to |q|. An independent check: no solver of the package is used."""
    from scipy.optimize import nnls

    r = A @ du
    viol = max(float((lo - r).max()), float((r - hi).max()), 0.0)
    up, down = r >= hi - tol_row, r <= lo + tol_row
    S = np.flatnonzero(up | down)
    sign = np.where(up[S], 1.0, -1.0)
    g = H @ du + q
    if S.size:
        _, resid = nnls((A[S].T * sign).astype(float), -g)
    else:
        resid = float(np.linalg.norm(g))
    return viol, resid / (1.0 + float(np.linalg.norm(q)))


def soft_qp(H, q, A, soft, lo, hi, rho):
    """The soft QP with explicit slacks s >= 0 on the ``soft`` rows (penalty rho s + rho s^2):
    its Hessian, linear term, rows and bounds over [du, s], written out by hand."""
    ns, nu = int(soft.sum()), H.shape[0]
    Hs = np.zeros((nu + ns, nu + ns))
    Hs[:nu, :nu] = H
    Hs[nu:, nu:] = 2.0 * rho * np.eye(ns)
    eye, zero = np.eye(ns), np.zeros((ns, nu))
    As, Ah = A[soft], A[~soft]
    big = np.block([[As, eye], [As, -eye], [Ah, np.zeros((Ah.shape[0], ns))], [zero, eye]])
    inf = np.full(ns, np.inf)
    lo_all = np.concatenate([lo[soft], -inf, lo[~soft], np.zeros(ns)])
    hi_all = np.concatenate([inf, hi[soft], hi[~soft], inf])
    return Hs, np.concatenate([q, np.full(ns, rho)]), big, lo_all, hi_all


def soft_kkt_gap(H, q, A, soft, lo, hi, rho, du, tol_row):
    """:func:`kkt_gap` of ``du`` on the soft QP (:func:`soft_qp`), its slacks the least ones;
    also returns the largest slack."""
    r = A @ du
    slack = np.maximum(0.0, np.maximum(lo - r, r - hi))[soft]
    Hs, qs, big, lo_all, hi_all = soft_qp(H, q, A, soft, lo, hi, rho)
    viol, resid = kkt_gap(Hs, qs, big, lo_all, hi_all, np.concatenate([du, slack]), tol_row)
    return viol, resid, float(slack.max(initial=0.0))
