"""Controller names: the MPC alone or with a residual learner (``mpc+<learner>``), or one of
SUMO's car-following models (``sumo:<model>``, driven by :mod:`perl_sumo.sim.sumo.baselines`).

Names only: the loader checks a scenario file's controllers here without importing SUMO.
"""

from __future__ import annotations

import difflib

from perl_sumo.errors import SHOW_CHARS, ConfigError, show

CONTROLLERS: dict[str, str] = {
    "mpc": "none",
    "mpc+q": "q",
    "mpc+nn": "nn",
    "mpc+oracle": "oracle",  # the ceiling: knows the injected error; not a real controller
}
"""PERL controller name -> its residual learner (:mod:`perl_sumo.control.residual`)."""

LABELS = {"mpc": "M", "mpc+nn": "M+N", "mpc+q": "M+Q", "mpc+oracle": "M+Oracle"}
"""The paper's short names."""

PREFIX = "sumo:"
"""Controller names of the baselines start with this: ``sumo:krauss``, ``sumo:eidm``."""

NATIVE = ":native"
"""Controller suffix (``sumo:krauss:native``): SUMO drives the followers with the model itself,
without the injected error and the actuator lag (the model as SUMO users know it)."""

SUMO_MODELS: tuple[str, ...] = (
    "Krauss",
    "KraussOrig1",
    "KraussPS",
    "KraussX",
    "SmartSK",
    "Daniel1",
    "IDM",
    "IDMM",
    "EIDM",
    "PWagner2009",
    "BKerner",
    "Wiedemann",
    "W99",
    "ACC",
    "CACC",
)
"""SUMO 1.28's road-vehicle car-following models (``carFollowModel`` values). ``Rail`` (trains)
and ``CC`` (Plexe, needs TraCI set-up and ``lanesCount``) are left out."""

BASELINES: tuple[str, ...] = ("krauss", "idm", "acc", "cacc")
"""The four baselines compared with the MPC (``sumo:krauss`` ...)."""

MODELS: dict[str, str] = {
    "krauss": "Krauss",
    "idm": "IDM",
    "acc": "ACC",
    "cacc": "CACC",
    **{m.lower(): m for m in SUMO_MODELS},
}
"""Controller suffix (lower case) -> SUMO ``carFollowModel`` id."""


def is_baseline(controller: str) -> bool:
    """Whether ``controller`` names a SUMO baseline (``sumo:...``)."""
    return controller.startswith(PREFIX)


def is_native(controller: str) -> bool:
    """Whether ``controller`` asks for a natively driven SUMO model."""
    return controller.startswith(PREFIX) and controller.endswith(NATIVE)


def sumo_model(name: str, where: str = "controller") -> str:
    """The SUMO ``carFollowModel`` id of ``name``: a controller ``sumo:<model>[:native]``, a
    suffix (``krauss``) or a SUMO id in any case (``KraussPS``); a one-line ConfigError
    otherwise."""
    key = name[len(PREFIX) :] if name.startswith(PREFIX) else name
    key = key.removesuffix(NATIVE)
    model = MODELS.get(key.lower())
    if model is None:
        valid = ", ".join(PREFIX + m for m in dict.fromkeys(MODELS))
        close = difflib.get_close_matches(key.lower()[:SHOW_CHARS], list(MODELS), n=1)
        hint = f"did you mean '{PREFIX}{close[0]}'? " if close else ""
        raise ConfigError(
            f"{where}: unknown SUMO car-following model {show(key)} ({hint}valid: {valid})"
        )
    return model


def check_controller(name: str, where: str = "controller") -> str:
    """Return the residual learner of controller ``name`` or raise a one-line ConfigError.

    SUMO baselines (``sumo:<model>``) have no learner (``none``)."""
    if is_baseline(name):
        sumo_model(name, where)
        return "none"
    if name not in CONTROLLERS:
        names = [*CONTROLLERS, *(PREFIX + m for m in MODELS)]
        close = difflib.get_close_matches(name.lower()[:SHOW_CHARS], names, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ConfigError(
            f"{where}: unknown controller {show(name)} "
            f"({hint}valid: {', '.join(CONTROLLERS)}, sumo:<model>)"
        )
    return CONTROLLERS[name]
