"""perl-sumo: PERL platoon control (centralised MPC + online residual learning) in SUMO.

Notebook use::

    import perl_sumo as ps
    cfg = ps.load_config("scenarios.yaml")
    result = ps.run(cfg.scenario("paper-s2"), "mpc+q", cfg.error("affine"), seed=0)
    result.steps      # pandas DataFrame, one row per vehicle and step
    result.metrics    # dict: CAE_p, CAE_v, MAE_p, MAE_v, min_spacing_m, ...
"""

from perl_sumo.errors import ConfigError, PerlSumoError, PlantError
from perl_sumo.experiments.runner import RunResult, run
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.schema import ERROR_PRESETS, Config, ErrorModel, Scenario

__version__ = "0.1.0"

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
    "load_config",
    "run",
]
