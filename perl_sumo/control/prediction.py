"""The MPC's condensed prediction per vehicle: one shared model (Kronecker) or each its own.

The followers' predictions are decoupled: follower i's states over the horizon depend only on
its own state, its own U_{k-1} and its own command changes, through its own (A_i, B_i). So the
platoon's Gamma is block-diagonal per vehicle, and so are the condensed Hessian H, the gradient
map W and (2H)^-1. :class:`Homogeneous` (every follower the same model) stores the single
vehicle's matrices once, Gamma = Gamma_1 (x) E_I, exactly the arithmetic of the homogeneous MPC;
:class:`PerVehicle` stores a stack of them, one per follower, applied by batched products.
Both offer the same operations on the stacked quantities (dU ordered step-major, dU[j I + i];
states (N, 3, I)), and a step's products from its inputs (:func:`_step_matrices`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from perl_sumo.platoon.model import PlatoonModel, VehicleModel

REACH_TOL = 1e-12
"""A predicted state depends on the command changes if some entry of its row of Gamma exceeds
this [m, m/s or m/s^2 per m/s of command]: below it, only round-off of zero entries."""


def platoon_matrices(model: VehicleModel, n_followers: int) -> tuple[np.ndarray, np.ndarray]:
    """A_I = A (x) E_I and B_I = B (x) E_I of eq. (6), state ordered [p..., v..., a...] (eq. 4).

    Returns ``(A_I, B_I)`` with shapes ``(3I, 3I)`` and ``(3I, I)``.
    """
    eye = np.eye(n_followers)
    return np.kron(model.A, eye), np.kron(model.B[:, None], eye)


def condensed_prediction(
    model: VehicleModel, n_followers: int, horizon: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi, lambda, Gamma of eqs. (12)-(14) for the stacked prediction X_{k+1..k+N}.

    ``X = Phi X_k + lam U_{k-1} + Gamma dU`` with dU = [dU_{k|k}, ..., dU_{k+N-1|k}].
    Shapes: Phi ``(3IN, 3I)``, lam ``(3IN, I)``, Gamma ``(3IN, IN)``.
    """
    A_I, B_I = platoon_matrices(model, n_followers)
    nx, nu = A_I.shape[0], B_I.shape[1]
    powers = [np.eye(nx)]
    for _ in range(horizon):
        powers.append(A_I @ powers[-1])
    # S[n] = sum_{j<n} A^j B: the effect on X_{k+n} of a unit step in U held from k on.
    S = [np.zeros((nx, nu))]
    for n in range(1, horizon + 1):
        S.append(S[-1] + powers[n - 1] @ B_I)
    Phi = np.vstack(powers[1:])
    lam = np.vstack(S[1:])
    Gamma = np.zeros((nx * horizon, nu * horizon))
    for n in range(1, horizon + 1):
        for m in range(n):
            Gamma[(n - 1) * nx : n * nx, m * nu : (m + 1) * nu] = S[n - m]
    return Phi, lam, Gamma


def _per_vehicle(
    model: VehicleModel, N: int, w: np.ndarray, q_change: float
) -> tuple[np.ndarray, ...]:
    """One vehicle's Phi, lam, Gamma, H, W, K = (2H)^-1, M = -K W and L = Gamma M."""
    Phi, lam, Gamma = condensed_prediction(model, 1, N)  # rows (step, p/v/a)
    Gw = Gamma.T * w  # Gamma' Omega
    H = Gw @ Gamma + q_change * np.eye(N)
    W = 2.0 * Gw
    K = np.linalg.inv(2.0 * H)
    M = -K @ W
    return Phi, lam, Gamma, H, W, K, M, Gamma @ M


def _step_matrices(
    free: np.ndarray, M: np.ndarray, L: np.ndarray, W: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One vehicle's two maps (4N + 1, 4 + 3N) from a step's inputs [X_k (3); U_{k-1}; R (3N)]:
    the unconstrained minimiser's predicted states F + L E (3N rows) and that minimiser
    dU = M E (N), and the free response F = [Phi | lam] [X_k; U_{k-1}] (3N) and the condensed
    QP's linear term q = W E (N), with E = F - R: each one product straight from the inputs
    (``free`` = [Phi | lam] (3N, 4), M = -(2H)^-1 W, L = Gamma M, W = 2 Gamma' Omega), and a
    last row of zeros (the 0 the rows' differences read). The states come first in both, so
    the rows read them at the same places."""
    n3 = free.shape[0]
    zero = np.zeros((1, n3 + 4))
    unconstrained = np.vstack([np.hstack([free + L @ free, -L]), np.hstack([M @ free, -M]), zero])
    response = np.vstack([np.hstack([free, np.zeros((n3, n3))]), np.hstack([W @ free, -W]), zero])
    return unconstrained, response


def _z_matrices(model: VehicleModel) -> tuple[np.ndarray, np.ndarray]:
    """Az, Bz of z_{k+1} = Az z_k + Bz dU_k with z = [p, v, a, U_{k-1}] (sparse formulation)."""
    Az = np.zeros((4, 4))
    Az[:3, :3], Az[:3, 3], Az[3, 3] = model.A, model.B, 1.0
    return Az, np.r_[model.B, 1.0][:, None]


class Homogeneous:
    """Every follower the same ``model``: the single vehicle's matrices, Kronecker with E_I."""

    def __init__(self, model: VehicleModel, n: int, N: int, w: np.ndarray, q_change: float):
        self.n, self.N, self.model = n, N, model
        Phi1, lam1, Gamma1, H1, W1, K2, M1, L1 = _per_vehicle(model, N, w, q_change)
        self.Phi1, self.lam1, self.Gamma1, self.H1 = Phi1, lam1, Gamma1, H1
        self.W1, self.K, self.M1, self.L1 = W1, K2, M1, L1
        """``K`` = (2 H_1)^-1 (N x N): (2H)^-1 = K (x) E_I."""
        self._free1 = np.hstack([Phi1, lam1.reshape(-1, 1)])
        """[Phi_1 | lam_1] (3N, 4): F = [Phi_1 | lam_1] [X_k; U_{k-1}] per follower."""
        self._unc1, self._resp1 = (
            np.asfortranarray(S) for S in _step_matrices(self._free1, M1, L1, W1)
        )
        """:func:`_step_matrices` of the single vehicle (column-major: BLAS's faster product)."""
        self._Az1, self._Bz1 = _z_matrices(model)

    def free(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """F = Phi X_k + lam U_{k-1} as (N, 3, I)."""
        n = self.n
        Z = np.concatenate((x, u_prev)).reshape(4, n)  # [X_k; U_{k-1}] per follower
        return np.dot(self._free1, Z).reshape(self.N, 3, n)

    def step_products(self, inputs: np.ndarray) -> np.ndarray:
        """The step's products from its ``inputs`` (4 + 3N, I) = [X_k (3, I); U_{k-1}; R (3N,
        I)] (:func:`_step_matrices`): the unconstrained minimiser's predicted states and dU,
        rows (4N, I), and a row of zeros."""
        return np.dot(self._unc1, inputs)

    def free_products(self, inputs: np.ndarray) -> np.ndarray:
        """The free response F and the condensed QP's q from the same ``inputs``
        (:func:`_step_matrices`), rows (4N, I), and a row of zeros."""
        return np.dot(self._resp1, inputs)

    def response(self, dU: np.ndarray) -> np.ndarray:
        """Gamma dU as (N, 3, I)."""
        return (self.Gamma1 @ dU.reshape(self.N, self.n)).reshape(self.N, 3, self.n)

    def reach(self) -> np.ndarray:
        """(N, 3): whether the state at step n depends on some dU."""
        return np.abs(self.Gamma1).max(axis=1).reshape(self.N, 3) > REACH_TOL

    def gamma_matrix(self) -> sp.csc_matrix:
        """Gamma (3 I N x I N), sparse."""
        return sp.kron(self.Gamma1, sp.identity(self.n), format="csc")

    def hessian2(self) -> sp.csc_matrix:
        """2H (I N x I N), sparse."""
        return sp.kron(2.0 * self.H1, sp.identity(self.n, format="csr"), format="csc")

    def hessian2_dense(self) -> np.ndarray:
        """2H, dense."""
        return np.kron(2.0 * self.H1, np.eye(self.n))

    def z_matrices(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """The platoon's Az (4I x 4I) and Bz (4I x I), sparse."""
        eye = sp.identity(self.n, format="csr")
        return sp.kron(self._Az1, eye), sp.kron(self._Bz1, eye)

    def z_next(self, z: np.ndarray) -> np.ndarray:
        """Az z for z (4, I), raveled."""
        return (self._Az1 @ z).ravel()

    def step_model(self) -> VehicleModel:
        """The model that steps the followers' state vectors."""
        return self.model


class PerVehicle:
    """Each follower its own model: stacks of the single-vehicle matrices, follower first."""

    def __init__(
        self, models: Sequence[VehicleModel], N: int, w: np.ndarray, q_change: float
    ) -> None:
        self.n, self.N, self.models = len(models), N, tuple(models)
        parts = [_per_vehicle(m, N, w, q_change) for m in models]
        Phi, lam, Gamma, H, W, K, M, L = (np.stack(p) for p in zip(*parts, strict=True))
        self.Phi, self.lam, self.Gamma, self.H = Phi, lam[:, :, 0], Gamma, H
        self.W, self.K, self.M, self.L = W, K, M, L
        """``K`` = (2 H_i)^-1 per follower, (I, N, N)."""
        blocks = zip(Phi, lam, M, L, W, strict=True)
        pairs = [_step_matrices(np.hstack([P, u]), m, g, w) for P, u, m, g, w in blocks]
        self._unc, self._resp = (np.stack(S) for S in zip(*pairs, strict=True))
        """:func:`_step_matrices` per follower, (I, 4N + 1, 4 + 3N) each."""
        z = [_z_matrices(m) for m in models]
        self._Az = np.stack([a for a, _ in z])
        self._Bz = np.stack([b[:, 0] for _, b in z])

    def free(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        n = self.n
        F = np.einsum("irc,ci->ri", self.Phi, x.reshape(3, n)) + self.lam.T * u_prev
        return F.reshape(self.N, 3, n)

    def response(self, dU: np.ndarray) -> np.ndarray:
        G = np.einsum("irj,ji->ri", self.Gamma, dU.reshape(self.N, self.n))
        return G.reshape(self.N, 3, self.n)

    def step_products(self, inputs: np.ndarray) -> np.ndarray:
        return self._products(self._unc, inputs)

    def free_products(self, inputs: np.ndarray) -> np.ndarray:
        return self._products(self._resp, inputs)

    @staticmethod
    def _products(S: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        Y = np.matmul(S, inputs.T[:, :, None])  # (I, 4N + 1, 1): one product each
        return np.ascontiguousarray(Y[:, :, 0].T)

    def reach(self) -> np.ndarray:
        return np.abs(self.Gamma).max(axis=(0, 2)).reshape(self.N, 3) > REACH_TOL

    def _blocks(self, stack: np.ndarray) -> np.ndarray:
        """The platoon matrix with entry (r I + i, c I + i) = stack[i, r, c]."""
        n, rows, cols = stack.shape
        out = np.zeros((rows * n, cols * n))
        for i in range(n):
            out[i::n, i::n] = stack[i]
        return out

    def gamma_matrix(self) -> sp.csc_matrix:
        return sp.csc_matrix(self._blocks(self.Gamma))

    def hessian2(self) -> sp.csc_matrix:
        return sp.csc_matrix(self.hessian2_dense())

    def hessian2_dense(self) -> np.ndarray:
        return self._blocks(2.0 * self.H)

    def z_matrices(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        return sp.csr_matrix(self._blocks(self._Az)), sp.csr_matrix(
            self._blocks(self._Bz[:, :, None])
        )

    def z_next(self, z: np.ndarray) -> np.ndarray:
        return np.einsum("irc,ci->ri", self._Az, z).ravel()

    def step_model(self) -> PlatoonModel:
        return PlatoonModel(self.models)


def make_prediction(
    models: Sequence[VehicleModel],
    N: int,
    w: np.ndarray,
    q_change: float,
    per_vehicle: bool | None = None,
) -> Homogeneous | PerVehicle:
    """:class:`Homogeneous` when every follower has the same model (unless ``per_vehicle`` is
    True), else :class:`PerVehicle`. ``w`` are the state weights per step (3 N,), ``q_change``
    the weight q4 of the command changes."""
    if per_vehicle is None:
        per_vehicle = len(set(models)) > 1
    if per_vehicle:
        return PerVehicle(models, N, w, q_change)
    return Homogeneous(models[0], len(models), N, w, q_change)
