"""Gymnasium environments (``pip install 'perl-sumo[gym]'``); importing this package registers
``perl_sumo/PlatoonResidual-v0`` (:mod:`perl_sumo.envs.platoon_residual`)::

    import gymnasium
    import perl_sumo.envs  # noqa: F401  (registers the environment)

    env = gymnasium.make(
        "perl_sumo/PlatoonResidual-v0", config="scenarios.yaml", scenario="paper-s2", error="affine"
    )

or, without the import, ``gymnasium.make("perl_sumo.envs:perl_sumo/PlatoonResidual-v0", ...)``.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as exc:  # an optional dependency: say how to get it
    raise ImportError(
        "perl_sumo.envs needs gymnasium: pip install 'perl-sumo[gym]' (or pip install gymnasium)"
    ) from exc

ENV_ID = "perl_sumo/PlatoonResidual-v0"
"""The registered id of :class:`~perl_sumo.envs.platoon_residual.PlatoonResidualEnv`."""

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="perl_sumo.envs.platoon_residual:PlatoonResidualEnv")

__all__ = ["ENV_ID"]
