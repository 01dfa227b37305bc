"""The MPC's QP rows: which inequality rows exist, what each one is, its bounds, its expression.

Per horizon step and follower, in this order: the spacing to the predecessor (the first
follower's against the leader's predicted position), speed, acceleration and, with traffic, the
distance to a vehicle that cut in ahead. A row no command can reach (its state at that step does
not depend on any dU) is left out. :class:`QPRows` lays them out once (which rows, their kind,
follower and step, limits, how a row moves one step on, the twin rows that are one expression)
and, per step, gives their bounds (:meth:`QPRows.bounds_at`, every row in the same few
elementwise operations) and their expressions of predicted states (:meth:`QPRows.rows`; of a
step's products in one take, :meth:`QPRows.step_rows`), and tests rows against the bounds in one
comparison (:meth:`QPRows.meets`: the one row test of the package).
:class:`perl_sumo.control.qp.PlatoonQP` builds the QP on them.
"""

from __future__ import annotations

import numpy as np

from perl_sumo.control.active_set import ActiveSet
from perl_sumo.scenario.mpc_bounds import FollowerBounds, braking_margin
from perl_sumo.scenario.settings import MPCConfig


def _any(b: np.ndarray) -> bool:
    """Whether some entry of the boolean array ``b`` (1-D, not empty) is True."""
    return bool(b[b.argmax()])


INF = 1e30
"""OSQP's infinity (``OSQP_INFTY``): bounds at or beyond it are absent [the row's unit]."""
SOFT_TOL = 1e-6
"""A soft solution's row beyond its bound by more than this is violated, and its acceleration
row within this of the emergency deceleration brakes beyond a_min: the solution leaves the hard
QP (status ``soft``) [the row's unit: m, m/s or m/s^2]."""


class QPRows:
    """The inequality rows of a platoon's QP (see the module docstring); a base of
    :class:`~perl_sumo.control.qp.PlatoonQP`."""

    KINDS = ("spacing", "speed", "accel", "cutin")
    cfg: MPCConfig

    def _layout(
        self,
        cfg: MPCConfig,
        reach: np.ndarray,
        n: int,
        N: int,
        cutin_rows: bool,
        bounds: FollowerBounds | None = None,
    ) -> None:
        """Lay the rows out for ``n`` followers over ``N`` steps; ``reach`` (N, 3): whether
        the state at step n depends on some dU (the prediction's ``reach()``). ``bounds``: each
        follower's acceleration bounds and braking margin (a plant with vehicle limits,
        :func:`~perl_sumo.scenario.mpc_bounds.mpc_bounds`); None: ``cfg.limits`` for all, the
        paper's (20)-(22)."""
        kinds = self.KINDS if cutin_rows else self.KINDS[:3]
        self._n_kinds = len(kinds)
        state_of = {"spacing": 0, "speed": 1, "accel": 2, "cutin": 0}
        # A row at step n is kept if its state there depends on some dU.
        keep = np.repeat(reach[:, [state_of[k] for k in kinds]], n, axis=1).ravel()
        self._keep = keep
        self._keep_idx = np.flatnonzero(keep)
        # Row expressions from the states (N, 3, I) flattened: which state, its sign, and the
        # predecessor's position added in the spacing rows of followers 2..I.
        state_idx = np.arange(N * 3 * n).reshape(N, 3, n)[:, [state_of[k] for k in kinds]]
        self._row_state = state_idx.reshape(-1)[self._keep_idx]
        sign = np.tile(np.repeat([1.0 if state_of[k] else -1.0 for k in kinds], n), N)
        self._row_sign = sign[self._keep_idx]
        has_pred = np.tile(
            np.r_[False, np.ones(n - 1, bool), np.zeros((len(kinds) - 1) * n, bool)], N
        )
        pred_idx = np.zeros((N, len(kinds), n), dtype=np.intp)
        pred_idx[:, 0, 1:] = state_idx[:, 0, :-1]
        self._pred_rows = np.flatnonzero(has_pred[self._keep_idx])
        self._pred_state = pred_idx.reshape(-1)[self._keep_idx][self._pred_rows]
        # Row r at step s takes, one step later, the place of its row at step s + 1.
        row_flat = np.full(N * len(kinds) * n, -1)
        row_flat[self._keep_idx] = np.arange(self._keep_idx.size)
        row_of = row_flat.reshape(N, len(kinds) * n)
        nxt = np.vstack([row_of[1:], np.full((1, len(kinds) * n), -1)])
        self.shift_src = nxt.reshape(-1)[self._keep_idx]
        self.shift_dst = np.full(self._keep_idx.size, -1)
        has_src = self.shift_src >= 0
        self.shift_dst[self.shift_src[has_src]] = np.flatnonzero(has_src)
        # A row on the last-but-one step and its row on the last step.
        self.extend = np.full(self._keep_idx.size, -1)
        if N > 1:
            pairs = np.stack([row_of[N - 2], row_of[N - 1]])
            both = (pairs >= 0).all(axis=0)
            self.extend[pairs[0, both]] = pairs[1, both]
        kind = np.tile(np.repeat(np.array(kinds), n), N)[keep]
        self.row_kind = kind
        """Which inequality each QP row is: ``spacing``, ``speed``, ``accel`` or ``cutin``."""
        self.is_soft = kind != "accel"
        self.accel_in = np.flatnonzero(kind == "accel")
        self.row_follower = np.tile(np.arange(n), len(kinds) * N)[keep]
        """The follower (0-based) each QP row constrains."""
        self.row_step = np.repeat(np.arange(N), len(kinds) * n)[keep]
        """The horizon step n (0-based: X_{k+1+n}) of each QP row."""
        lim = cfg.limits
        ones = np.ones(n)
        a_min, a_max, a_em = (
            (lim.a_min_mps2 * ones, lim.a_max_mps2 * ones, lim.a_emergency_mps2 * ones)
            if bounds is None
            else (bounds.a_min_mps2, bounds.a_max_mps2, bounds.a_emergency_mps2)
        )
        self.emergency_mps2 = (a_em - a_min)[self.row_follower]
        """How much further the soft QP may brake than a_min (to the emergency deceleration),
        per row (its follower's; meaningful on the acceleration rows)."""
        self.margin = bounds if bounds is not None and bounds.has_margin else None
        """The braking margin moving the spacing rows' lower bounds with the reference speed
        (:meth:`bounds_for`), or None (the paper's fixed ``d_min_m``)."""
        sp = np.flatnonzero(kind == "spacing")
        lo = [lim.d_min_m * ones, lim.v_min_mps * ones, a_min]
        hi = [lim.d_max_m * ones, lim.v_max_mps * ones, a_max]
        if cutin_rows:  # inactive until a vehicle cuts in
            lo.append(-INF * ones)
            hi.append(INF * ones)
        self._lo = np.tile(np.concatenate(lo), N)[keep]
        self._hi = np.tile(np.concatenate(hi), N)[keep]
        self._lead_rows = np.flatnonzero((kind == "spacing") & (self.row_follower == 0))
        # Each row's entries in a step's references extended (:meth:`bounds_for`): [R (N, 3, I)
        # flattened, leader positions (N,), 0, INF]. The leader's position its bounds move by
        # (the first follower's spacing rows; else the 0), and for the braking margin, per
        # spacing row, its follower's reference speed, its predecessor's reference position (or
        # the leader's) and its own (else 0, INF, 0: no margin, no reference spacing).
        M = N * 3 * n
        zero, inf = M + N, M + N + 1
        self.refs_tail = np.array([0.0, INF])
        """The references extended's tail (:meth:`bounds_for`): the 0 and INF rows read."""
        self._no_refs = np.zeros(M)  # bounds_at without references (no margin: not read)
        shift = np.full(kind.size, zero)
        shift[self._lead_rows] = M + self.row_step[self._lead_rows]
        at, who = self.row_step[sp] * 3 * n, self.row_follower[sp]
        speed, ahead, own = (np.full(kind.size, i) for i in (zero, inf, zero))
        speed[sp], own[sp] = at + n + who, at + who
        ahead[sp] = np.where(who > 0, at + who - 1, M + self.row_step[sp])
        self._shift_at = np.stack([shift, shift])  # for lo and hi: no broadcast
        if self.margin is not None:  # per row (arrays: cheaper calls than with a scalar)
            self._margin_c = self.margin.braking_s2pm.take(self.row_follower)
            self._margin_t = np.full(kind.size, self.margin.reaction_s)
        # speed, ahead, own (then lo), a spare row (then hi), the shift twice
        self._margin_at = np.stack([speed, ahead, own, own, shift, shift])
        # The first follower's spacing row (-p_1, the leader in its bound) and its cut-in row
        # (-p_1, the intruder in its bound) are the same expression: twins.
        self.twin = np.arange(kind.size)
        cut_1 = np.flatnonzero((kind == "cutin") & (self.row_follower == 0))
        by_step = dict(zip(self.row_step[self._lead_rows], self._lead_rows, strict=True))
        self.twin[cut_1] = [by_step[k] for k in self.row_step[cut_1]]
        self._cutin = np.flatnonzero(kind == "cutin")
        self._cutin_spacing = np.flatnonzero(kind == "spacing")
        self._layout_within(n, N)

    def _layout_within(self, n: int, N: int) -> None:
        """Lay out the rows' expressions as differences a - b of two entries of [X, 0]
        (``p_{i-1} - p_i``, ``0 - p_1``, ``v - 0``): for :meth:`rows`, and for a step's products
        (:meth:`step_rows`: the rows of the unconstrained minimiser's states, or of F, read in
        one take)."""
        M = N * 3 * n
        self.m = self._keep_idx.size
        """The number of inequality rows."""
        pred = np.full(self.m, M)  # M: the zero
        pred[self._pred_rows] = self._pred_state
        neg = self._row_sign < 0
        a = np.where(neg, pred, self._row_state)
        b = np.where(neg, self._row_state, M)
        self._rows_ab = np.stack([a, b])
        self._rows_values = np.zeros(M + 1)  # [X, 0]
        self._rows_X = self._rows_values[:M].reshape(N, 3, n)
        # in a step's products (4N + 1, I) flattened: the states at 0, the zero row at 4N I; each
        # row twice (its two bounds' margins then subtract arrays of one shape: no broadcast)
        ab = np.where(self._rows_ab == M, 4 * N * n, self._rows_ab)
        self._step_ab = np.stack([ab, ab], axis=1)  # (2, 2, m): a a; b b
        self._limits = np.stack([self._lo, self._hi])  # (2, m): the bounds at rest
        soft = self.is_soft
        # below the hard QP's lower bound by more than SOFT_TOL: lo - tol on soft rows, a_min
        # (the soft QP's bound less its emergency allowance) - tol on acceleration rows
        self._leave_lo = np.where(soft, -SOFT_TOL, -self.emergency_mps2 - SOFT_TOL)
        self._limit_lo = np.where(soft, -SOFT_TOL, SOFT_TOL)  # below lo - tol, or at emergency
        self._is_accel = ~soft
        self._leave_hi = np.where(soft, SOFT_TOL, INF)  # above hi + tol (soft rows only)
        self._emergency = np.where(soft, 0.0, self.emergency_mps2)  # soft_lo's offsets
        # cut-in rows: where each reads ahead_p (flattened), and the spacing rows it lifts
        self._cutin_at = self.row_step[self._cutin] * n + self.row_follower[self._cutin]
        self._cutin_d_min = np.full(self._cutin.size, self.cfg.limits.d_min_m)
        self._cutin_none = np.full(self._cutin.size, -INF)  # (arrays: cheaper than scalars)
        self._lifted_at = self.m + self._cutin_spacing  # their upper bounds in the stacked (2, m)
        self._lifted_follower = self.row_follower[self._cutin_spacing]

    def bounds_at(
        self, leader_p: np.ndarray, ahead_p: np.ndarray | None, ref: np.ndarray | None = None
    ) -> np.ndarray:
        """Bounds on the inequality rows' expressions (spacing without the leader's term, v, a,
        -p of the predicted states), stacked (2, m): row 0 the lower bounds, row 1 the upper
        ones (``lo, hi = qp.bounds_at(...)``). The limits, the leader's predicted positions
        ``leader_p`` (N,) moved in, and the cut-in rows set from ``ahead_p`` (N, I). With a
        braking :attr:`margin`, the spacing rows' lower bounds are raised by it at the
        followers' references ``ref`` (N, 3, I), which it then needs: ``d_min`` plus the margin
        at the reference speed, at most the reference spacing (never below ``d_min``); d_max
        lifted to a lower bound above it (:mod:`perl_sumo.scenario.mpc_bounds`)."""
        if ref is None:
            if self.margin is not None:
                raise ValueError("bounds_at: a braking margin needs the references ref")
            ref = self._no_refs
        refs = np.concatenate((np.reshape(ref, -1), leader_p, self.refs_tail))
        return self.bounds_for(refs, ahead_p, self.cut_in(ahead_p))

    def bounds_for(
        self, refs: np.ndarray, ahead_p: np.ndarray | None, cut: np.ndarray | None
    ) -> np.ndarray:
        """:meth:`bounds_at` from the references extended ``refs`` = [R (N, 3, I) flattened,
        leader positions (N,), 0, INF] (:attr:`refs_tail`) and
        ``cut`` = :meth:`cut_in` (``ahead_p``)."""
        if self.margin is None:
            bounds = self._limits - refs.take(self._shift_at)
        else:  # every row at once: the margin (0 but on spacing rows) and the reference spacing
            T = refs.take(self._margin_at)  # its own array, computed in place (rows indexed:
            gap = np.subtract(T[1], T[2], out=T[1])  # unpacking a 2-D array is slower)
            lo = braking_margin(T[0], self._margin_c, self._margin_t, out=T[2])
            lo += self._lo
            np.minimum(lo, gap, out=lo)  # at most the reference spacing ...
            np.maximum(lo, self._lo, out=lo)  # ... and never below d_min
            # a safe spacing above d_max lifts d_max (lo > hi: no QP, DAQP returns garbage);
            # on the other rows the limits' lo < hi (checked by the settings) stays; the shift
            # moves both alike: max(d_max, lo) - s is max(d_max - s, lo - s), rounding and all
            np.maximum(self._hi, lo, out=T[3])
            bounds = T[2:4]  # lo, hi
            bounds -= T[4:]  # the shift, twice
        if cut is None or ahead_p is None:  # its rows keep their limits (none), d_max holds
            return bounds
        flat = bounds.reshape(-1)  # a view
        # d_min to the vehicle ahead where there is one (fmax: NaN, none, gives -INF)
        lo = ahead_p.take(self._cutin_at)
        np.subtract(self._cutin_d_min, lo, out=lo)
        flat.put(self._cutin, np.fmax(lo, self._cutin_none, out=lo))
        flat.put(self._lifted_at[cut.take(self._lifted_follower)], INF)  # d_max lifted
        return bounds

    def cut_in(self, ahead_p: np.ndarray | None) -> np.ndarray | None:
        """The followers (I,) that a vehicle cut in ahead of (``ahead_p`` finite somewhere in
        their column, :meth:`bounds_at`), or None if there is none or the QP has no cut-in
        rows: then ``ahead_p`` moves no bound."""
        if ahead_p is None or self._cutin.size == 0:
            return None
        finite = np.isfinite(ahead_p)
        if not _any(finite.reshape(-1)):  # no vehicle ahead of any follower: the common case
            return None
        return np.logical_or.reduce(finite, axis=0)

    def step_rows(self, Y: np.ndarray) -> np.ndarray:
        """From a step's products ``Y`` (:meth:`Homogeneous.step_products` or
        :meth:`~Homogeneous.free_products`, with its zero row): the rows r (m,) of their
        predicted states (the unconstrained minimiser's, or the free response F), as
        :meth:`rows` computes them (each a difference x - y), twice: [r; r] (2, m), the shape
        of the bounds (:meth:`bounds_at`)."""
        T = Y.reshape(-1).take(self._step_ab)
        return np.subtract(T[0], T[1], out=T[0])

    def meets(self, margins: np.ndarray) -> bool:
        """The row test: whether rows r meet their bounds, given ``margins`` = bounds - r
        (:meth:`bounds_at`'s (2, m) less r): lo - r <= 0 <= hi - r (each the sign of an exact
        difference: lo <= r <= hi)."""
        lo = margins[0]  # (indexed: unpacking a 2-D array is the slower call)
        if lo[lo.argmax()] > 0.0:
            return False
        hi = margins[1]
        return bool(hi[hi.argmin()] >= 0.0)

    def within(self, X: np.ndarray, leader_p: np.ndarray, bounds: np.ndarray | None = None) -> bool:
        """Whether the predicted states ``X`` (N, 3, I) meet every row's bounds: :meth:`meets`
        on :meth:`rows` (``X``) with ``bounds``, by default :meth:`bounds_at` (``leader_p``,
        None) (with a braking :attr:`margin` they move with the reference speeds: ``bounds``
        is then needed)."""
        if bounds is None:
            bounds = self.bounds_at(leader_p, None)
        return self.meets(bounds - self.rows(X))

    def rows(self, X: np.ndarray) -> np.ndarray:
        """The inequality rows' expressions of predicted states X (N, 3, I), in row order:
        each row's state (``-p_i`` for spacing and cut-in rows), plus ``p_{i-1}`` in the
        spacing rows of followers i >= 2; as :meth:`step_rows`, each a difference a - b of two
        entries of [X, 0] (``p_{i-1} - p_i``, ``0 - p_1``, ``v - 0``)."""
        np.copyto(self._rows_X, X)
        a, b = self._rows_values.take(self._rows_ab)
        return np.subtract(a, b)

    def soft_lo(self, lo: np.ndarray) -> np.ndarray:
        """Lower bounds of the soft QP: braking allowed down to the emergency deceleration
        (``lo`` plus 0 on every other row: the same values there)."""
        return lo + self._emergency

    def leaves_hard(self, r: np.ndarray, lo_soft: np.ndarray, hi: np.ndarray) -> bool:
        """Whether a soft solution, its rows ``r`` between the soft QP's bounds ``lo_soft`` and
        ``hi`` (any form, e.g. condensed), leaves the hard QP: a soft row beyond its bound, or
        an acceleration row braking harder than ``a_min_mps2`` (into the soft QP's emergency
        allowance), by more than :data:`SOFT_TOL`."""
        return self.soft_outcome(r, lo_soft, hi)[0]

    def at_soft_limit(self, r: np.ndarray, lo_soft: np.ndarray, hi: np.ndarray) -> bool:
        """Whether a soft solution (rows ``r`` as in :meth:`leaves_hard`) needs the soft QP's
        own relief: a soft row beyond its bound, or braking held at the emergency deceleration
        (to :data:`SOFT_TOL`). The hard QP is then likely infeasible on the next step too, and
        the MPC tries the soft QP first there; a solution that only brakes between a_min and
        the emergency deceleration leaves the hard QP but does not count."""
        return self.soft_outcome(r, lo_soft, hi)[1]

    def soft_outcome(self, r: np.ndarray, lo_soft: np.ndarray, hi: np.ndarray) -> tuple[bool, bool]:
        """:meth:`leaves_hard` and :meth:`at_soft_limit` of the same rows, their common test
        (a soft row above its upper bound) made once."""
        if _any(r > hi + self._leave_hi):
            return True, True
        return _any(r < lo_soft + self._leave_lo), _any(r < lo_soft + self._limit_lo)

    def active_at_soft_limit(self, active: ActiveSet) -> bool:
        """:meth:`at_soft_limit` of an exact solution by its active set ``active``: a soft row
        violated, or an acceleration row held at its lower bound (the emergency deceleration)."""
        return bool(active.violated.any() or self._is_accel[active.rows[active.side < 0]].any())
