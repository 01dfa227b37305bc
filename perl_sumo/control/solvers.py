"""The registry of QP solver adapters by name, and ``auto``'s choice among them.

``mpc.solver`` names one of :data:`SOLVERS` (or ``auto``). A new solver is an adapter class with
:mod:`perl_sumo.control.solver`'s interface, added here; ``scenario.settings`` keeps the names
it accepts in :data:`~perl_sumo.scenario.settings.SOLVER_NAMES` (the configuration is checked
before anything is built, and ``scenario`` lies below ``control``), pinned equal to this
registry's keys by ``tests/test_solvers.py``. The benchmark adds its own candidates to a copy.
"""

from __future__ import annotations

from collections.abc import Callable

from perl_sumo.control.daqp_solver import DaqpSolver
from perl_sumo.control.osqp_solver import OsqpSolver
from perl_sumo.control.qp import PlatoonQP
from perl_sumo.control.solver import QPSolver
from perl_sumo.errors import ConfigError, show

DAQP_MAX_VARIABLES = 320
"""``auto`` solver: DAQP up to this many condensed variables I N, OSQP beyond (DAQP's cost grows
with (I N)^2, OSQP's with the active-set shortcut in front far less; measured by
``benchmarks/run.py``, section ``mpc``) [-]."""

SolverFactory = Callable[[PlatoonQP], QPSolver]
"""An adapter class: ``cls(qp)`` sets it up from the platoon's QP."""


class SolverRegistry(dict[str, SolverFactory]):
    """Solver name -> adapter class. A name is added once (adding it again is an error), and
    looking up an unknown name raises a :class:`~perl_sumo.errors.ConfigError` that lists the
    valid ones."""

    def __setitem__(self, name: str, factory: SolverFactory) -> None:
        if name in self:
            raise ValueError(f"solver {name!r} is registered already")
        super().__setitem__(name, factory)

    def __missing__(self, name: str) -> SolverFactory:
        valid = ", ".join(sorted(self))
        raise ConfigError(f"mpc.solver: unknown solver {show(name)} (valid: {valid}, or auto)")

    def copy(self) -> SolverRegistry:  # dict.copy would return a plain dict
        out = SolverRegistry()
        for name, factory in self.items():
            out[name] = factory
        return out


SOLVERS = SolverRegistry()
"""The library's QP solvers: ``daqp`` (dense, dual active set, on the condensed QP) and ``osqp``
(ADMM, on the ``mpc.formulation``'s QP)."""
SOLVERS["daqp"] = DaqpSolver
SOLVERS["osqp"] = OsqpSolver


def choose_solver(n_followers: int, horizon: int) -> str:
    """``auto``'s solver: ``daqp`` while I N <= :data:`DAQP_MAX_VARIABLES`, else ``osqp``."""
    return "daqp" if n_followers * horizon <= DAQP_MAX_VARIABLES else "osqp"


def make_solver(name: str, qp: PlatoonQP) -> QPSolver:
    """The adapter ``name`` (``auto``: :func:`choose_solver`) set up from ``qp``."""
    if name == "auto":
        name = choose_solver(qp.n, qp.N)
    return SOLVERS[name](qp)
