"""perl-sumo: PERL platoon control (centralised MPC + online residual learning) in SUMO.

Notebook use::

    import perl_sumo as ps
    cfg = ps.load_config("scenarios.yaml")
    result = ps.run(cfg.scenario("paper-s2"), "mpc+q", cfg.error("affine"), seed=0)
    result.steps      # pandas DataFrame, one row per vehicle and step
    result.metrics    # dict: CAE_p, CAE_v, MAE_p, MAE_v, min_spacing_m, ...
    ps.run(cfg, "corridor", "mpc+q", "affine", seed=0)  # by name; in SUMO (a sumo block)
    runs = ps.load_batch("results/compare")  # one row per run: identity, status, metrics, traffic
    short = ps.override(cfg, "corridor", {"duration_s": 60, "sumo.fcd": "all"})  # as --set
    ps.run_batch(short, "corridor-study", "results/study")  # as perl-sumo batch
    ps.write_report("results/study")  # as perl-sumo report: tables and figures
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from perl_sumo.errors import ConfigError, PerlSumoError, PlantError

__version__ = "0.1.0"

# The public names below are imported on first use (PEP 562), for start-up time: the run
# loop pulls in pandas, scipy and osqp, which `perl-sumo --help` and `import perl_sumo` need not.
_LAZY = {
    "RunResult": "perl_sumo.experiments.runner",
    "run": "perl_sumo.experiments.single",
    "load_batch": "perl_sumo.analysis.saved_runs",
    "override": "perl_sumo.scenario.overrides",
    "run_batch": "perl_sumo.experiments.batch",
    "write_report": "perl_sumo.analysis.report",
    "load_config": "perl_sumo.scenario.loader",
    "ERROR_PRESETS": "perl_sumo.scenario.schema",
    "Config": "perl_sumo.scenario.schema",
    "ErrorModel": "perl_sumo.scenario.schema",
    "Scenario": "perl_sumo.scenario.schema",
}

if TYPE_CHECKING:
    from perl_sumo.analysis.report import write_report
    from perl_sumo.analysis.saved_runs import load_batch
    from perl_sumo.experiments.batch import run_batch
    from perl_sumo.experiments.runner import RunResult
    from perl_sumo.experiments.single import run
    from perl_sumo.scenario.loader import load_config
    from perl_sumo.scenario.overrides import override
    from perl_sumo.scenario.schema import ERROR_PRESETS, Config, ErrorModel, Scenario


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'perl_sumo' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = [
    "ERROR_PRESETS",
    "Config",
    "ConfigError",
    "ErrorModel",
    "PerlSumoError",
    "PlantError",
    "RunResult",
    "Scenario",
    "__version__",
    "load_batch",
    "load_config",
    "override",
    "run",
    "run_batch",
    "write_report",
]
