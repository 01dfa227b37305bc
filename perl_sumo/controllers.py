"""Controller names: the MPC alone or with a residual learner (``mpc+<learner>``), or one of
SUMO's car-following models (``sumo:<model>``, see :mod:`perl_sumo.baselines`)."""

from __future__ import annotations

from perl_sumo.errors import ConfigError

CONTROLLERS: dict[str, str] = {
    "mpc": "none",
    "mpc+q": "q",
    "mpc+nn": "nn",
    "mpc+oracle": "oracle",  # the ceiling: knows the injected error; not a real controller
}

LABELS = {"mpc": "M", "mpc+nn": "M+N", "mpc+q": "M+Q", "mpc+oracle": "M+Oracle"}


def check_controller(name: str, where: str = "controller") -> str:
    """Return the residual learner of controller ``name`` or raise a one-line ConfigError.

    SUMO baselines (``sumo:<model>``) have no learner (``none``)."""
    if name.startswith("sumo:"):
        from perl_sumo.baselines import sumo_model

        sumo_model(name, where)
        return "none"
    if name not in CONTROLLERS:
        raise ConfigError(f"{where}: unknown controller '{name}' "
                          f"(valid: {', '.join(CONTROLLERS)}, sumo:<model>)")
    return CONTROLLERS[name]
