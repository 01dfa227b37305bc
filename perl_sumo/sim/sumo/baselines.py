"""SUMO's built-in car-following models as baseline controllers (``sumo:<model>``).

A baseline drives the followers with one of SUMO's car-following models instead of the MPC:
the followers get vType ``perl_<model>`` (:func:`vtype_id`), a copy of the platoon's vType
(``cav``) with ``carFollowModel=<model>`` and the parameters of :func:`default_params` (plus any
overrides), written to an additional file by :func:`vtype_xml`. The SUMO plant
(:class:`~perl_sumo.sim.sumo.plant.SumoPlant`, with a
:class:`~perl_sumo.sim.sumo.command.SumoRun`'s ``follower_model``, ``follower_model_params`` and
``follower_native``) runs it in one of two modes:

* **intercepted** (the models of :data:`INTERCEPTED`): the followers stay speed-commanded
  (speed mode 96). Every step :meth:`SumoPlant.follow_speeds` asks SUMO for the speed the model
  would choose now (``vehicle.getFollowSpeed`` with the gap to the vehicle directly ahead, the
  platoon predecessor or a cut-in, capped as SUMO's ``moveHelper`` caps it: lane speed limit x
  speedFactor, ``accel`` and ``emergencyDecel``). That is the speed the model wants one step
  later, i.e. an acceleration; :func:`speed_command` turns it into the speed command ``u`` for
  the lagged vehicle with the controller's lag model (the MPC's, the same knowledge the MPC
  has), and ``u`` goes through the same actuation error and actuator lag as the MPC's command.
  Without the error this reproduces SUMO's own model to within 0.2-0.8 m of spacing on the
  paper's scenario 2 (one step of extra delay). Commanding the model's speed itself (no
  inversion) gives a tau 0.5 s vehicle only dt/tau = 1/5 of the wanted acceleration, at most
  1.8 m/s^2 of braking: every model then collides in scenario 2.
* **native** (every other model): SUMO drives the followers with the model directly (its own
  speed mode), so **no actuation error and no lag apply**; the plant ignores the commands and
  ``follow_speeds`` returns ``None``. This is for models whose ``followSpeed`` is not the speed
  they drive: random draws (W99, Wiedemann, PWagner2009, SmartSK's dawdling memory), internal
  state updated when the vehicle moves (EIDM), or models not checked here (Daniel1, BKerner).
  Native followers also keep SUMO's cooperative speed adjustments (LC2013 asks a vehicle to
  slow down and let a merging vehicle in; lane-change mode 0 does not stop that): on the
  corridor a native follower can pace a merging truck on the on-ramp and drop hundreds of
  metres behind, which speed-commanded followers (and the MPC) never do.

Why the four named baselines can be intercepted (SUMO 1.28 sources, ``MSCFModel_*.cpp``, and
``tests/test_baselines.py``): Krauss and IDM's ``followSpeed`` are pure functions of the speed,
gap and leader speed (Krauss's dawdling ``sigma`` is added later, in ``finalizeSpeed``; the
platoon vType has ``sigma=0``). ACC and CACC keep two pieces of state: the control mode's
hysteresis (updated by the first ``followSpeed`` call of a time step, which is ours: SUMO's own
call later in the same step leaves it) and, for CACC, the vehicle's current acceleration (the
measured one, i.e. the lag's). CACC needs the leader's id: behind a non-CACC vehicle (the
leader, a cut-in) it runs SUMO's ACC law with headway ``tauCACCToACC``, behind a CACC vehicle
its own CACC law with ``tau``.

Desired spacing (:func:`default_params`, inverse :func:`equilibrium_spacing`). With vehicle
length ``L``, ``minGap`` ``g0``, speed ``v`` and the platoon's front-to-front reference
spacing ``s``; SUMO's gap is bumper to bumper minus ``minGap``, so at equilibrium
``s = L + g0 + gap*``:

* Krauss family (``Krauss``, ``KraussOrig1``, ``KraussPS``, ``KraussX``): ``gap* = v tau``
  (SUMO's safe speed with equal deceleration of leader and follower), so
  ``tau = (s - L - g0) / v``. Measured: gap* = v tau + 0.001 m (SUMO's NUMERICAL_EPS).
* IDM (``IDM``, ``IDMM``; ``EIDM`` as an approximation): the desired gap is
  ``s* = g0 + v tau`` and at equal speeds ``0 = 1 - (v/v0)^delta - (s*/(s - L))^2``, so
  ``tau = ((s - L) sqrt(1 - (v/v0)^delta) - g0) / v`` with the desired speed
  ``v0 = min(maxSpeed, lane speed limit x speedFactor)`` (``desired_speed_mps``; ``None``
  drops the free-road term, i.e. assumes v0 >> v) and ``delta`` = 4 (SUMO's default). IDMM
  scales tau by an adaptation factor that starts at 1 and drifts over ``adaptTime`` = 600 s;
  EIDM's ``getFollowSpeed`` equilibrium is within 0.05 m of IDM's at 15 m/s (measured), but
  driven natively it wanders 17-22 m (its driver-error terms). IDM cannot follow a leader
  driving at its own desired speed (the gap grows without bound as v -> v0): behind a free
  leader at the lane's speed limit, raise the followers' ``speedFactor`` or ``maxSpeed``.
* ACC: ``spacingErr = gap - tau v - d0(v)`` with the dynamic margin
  ``d0(v) = max(0, min(75/v - 5, 2))`` m (Xiao et al. 2018, as in SUMO), so
  ``tau = (s - L - g0 - d0(v)) / v`` (d0 = 0 for v >= 15 m/s).
* CACC: ``tau = (s - L - g0) / v`` (CACC law: ``spacingErr = gap - tau v``) and
  ``tauCACCToACC`` = the ACC formula (used behind a non-CACC vehicle, e.g. the first follower
  behind the leader; SUMO's default 1 s would leave that follower 2.5 m further back).
* W99: the following band is ``[g0 + cc1 v, g0 + cc1 v + cc2]``, its middle is put on the
  reference: ``cc1 = (s - L - g0 - cc2/2) / v`` (W99 oscillates within the band).
* any other model: the Krauss formula for ``tau`` (most SUMO models use ``tau`` as their
  desired time headway); not verified.

Spacing policy (``policy``, :mod:`perl_sumo.scenario.spacing`). Under ``constant`` the formulas
above put the equilibrium on ``spacing_m`` at ``speed_mps`` with the vType's ``minGap``. Under
``time_gap`` (desired ``s0 + L + h v``) the same formulas are used with ``s = s0 + L + h v`` at
``speed_mps`` and ``minGap = s0`` (written into the vType): so Krauss and CACC get ``tau = h``
exactly (their equilibrium is then the policy at every speed), ACC ``tau = h - d0(v)/v``
(``tau = h`` from 15 m/s up; below, its own margin d0 makes it differ from the policy away from
``speed_mps``), IDM the ``tau`` of its equilibrium at ``speed_mps`` (its free-road term makes
its equilibrium differ from the policy at other speeds), W99 ``cc1 = h - cc2/(2 v)`` and
``CC0 = s0`` is not set (W99 keeps its own standstill gap model).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from xml.sax.saxutils import quoteattr

import numpy as np

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.controllers import (  # noqa: F401 (re-exported)
    BASELINES,
    MODELS,
    NATIVE,
    PREFIX,
    SUMO_MODELS,
    is_baseline,
    is_native,
    sumo_model,
)
from perl_sumo.scenario.spacing import SUMO_MIN_GAP_M, SpacingRule

INTERCEPTED: frozenset[str] = frozenset(
    {"Krauss", "KraussOrig1", "KraussPS", "KraussX", "IDM", "IDMM", "ACC", "CACC"}
)
"""SUMO models whose speed is intercepted (speed-commanded, with actuation error and lag); the
others run natively, without them (module doc)."""

VTYPE_PREFIX = "perl_"
"""The followers' vType of a baseline is ``perl_<model>``."""

KRAUSS_FAMILY = frozenset({"Krauss", "KraussOrig1", "KraussPS", "KraussX"})
IDM_FAMILY = frozenset({"IDM", "IDMM", "EIDM"})
IDM_DELTA = 4.0
"""SUMO's default IDM acceleration exponent ``delta``."""
W99_CC2 = 8.0
"""SUMO's default W99 ``cc2`` (width of the following band) [m]."""


def intercepted(model: str) -> bool:
    """Whether the SUMO model ``model`` (id or name) runs intercepted (else native)."""
    return sumo_model(model) in INTERCEPTED


def vtype_id(model: str) -> str:
    """The followers' vType id for ``model``: ``perl_<SUMO id>``."""
    return VTYPE_PREFIX + sumo_model(model)


def acc_margin_m(speed_mps: float) -> float:
    """SUMO ACC's dynamic gap margin d0(v) = max(0, min(75/v - 5, 2)) [m]."""
    if speed_mps <= 0:
        return 2.0
    return max(0.0, min(75.0 / speed_mps - 5.0, 2.0))


def _idm_factor(speed_mps: float, desired_speed_mps: float | None, delta: float) -> float:
    """sqrt(1 - (v/v0)^delta): the IDM equilibrium gap is s*/this."""
    if desired_speed_mps is None:
        return 1.0
    ratio = speed_mps / desired_speed_mps
    if ratio >= 1:
        raise ConfigError(
            f"IDM cannot follow at {speed_mps:g} m/s with a desired speed of "
            f"{desired_speed_mps:g} m/s (its equilibrium gap is unbounded)"
        )
    return math.sqrt(1.0 - ratio**delta)


def _num(params: Mapping[str, str], key: str, default: float) -> float:
    try:
        return float(params.get(key, default))
    except ValueError:
        raise ConfigError(f"{key}: expected a number, got {params[key]!r}") from None


def default_params(
    model: str,
    policy: SpacingRule,
    speed_mps: float,
    *,
    desired_speed_mps: float | None = None,
    overrides: Mapping[str, str | float] | None = None,
) -> dict[str, str]:
    """vType attributes that make ``model``'s equilibrium front-to-front spacing at
    ``speed_mps`` equal ``policy``'s desired spacing behind the leader (formulas in the module
    doc), as strings.

    The vehicle length is the leader's (``policy``'s first). Constant policy: the equilibrium
    is ``spacing_m`` with SUMO's default ``minGap`` (:data:`SUMO_MIN_GAP_M`); time gap: it is
    ``s0 + L + h v`` at ``speed_mps``, and ``minGap`` = s0 is set as well. ``overrides``
    (vType attributes) are applied last, and the inputs of the formulas they set (``delta``,
    ``cc2``) are used. ``desired_speed_mps`` is the followers' desired speed (the IDM family's
    free-road term only).

    Raises
    ------
    ConfigError
        The speed is not positive, or the spacing leaves no positive time headway.
    """
    sumo_id = sumo_model(model)
    given = {k: str(v) for k, v in (overrides or {}).items()}
    out: dict[str, float] = {}
    spacing_m = float(policy.desired_m(speed_mps))
    vehicle_length_m = float(policy.predecessor_lengths_m(1)[0])
    min_gap_m = SUMO_MIN_GAP_M if policy.constant else policy.s0_m
    if not policy.constant:
        out["minGap"] = min_gap_m
    if not speed_mps > 0:
        raise ConfigError(
            f"sumo:{sumo_id.lower()}: the reference speed must be > 0 to set a "
            f"time headway, got {speed_mps:g} m/s"
        )
    gap = spacing_m - vehicle_length_m - min_gap_m  # SUMO's gap at the reference spacing
    if sumo_id in IDM_FAMILY:
        delta = _num(given, "delta", IDM_DELTA)
        factor = _idm_factor(speed_mps, desired_speed_mps, delta)
        out["tau"] = ((spacing_m - vehicle_length_m) * factor - min_gap_m) / speed_mps
    elif sumo_id == "ACC":
        out["tau"] = (gap - acc_margin_m(speed_mps)) / speed_mps
    elif sumo_id == "CACC":
        out["tau"] = gap / speed_mps
        out["tauCACCToACC"] = (gap - acc_margin_m(speed_mps)) / speed_mps
    elif sumo_id == "W99":
        out["cc1"] = (gap - _num(given, "cc2", W99_CC2) / 2.0) / speed_mps
    else:  # the Krauss family and any other model
        out["tau"] = gap / speed_mps
    for key, value in out.items():
        if key not in given and key != "minGap" and not value > 0:
            raise ConfigError(
                f"sumo:{sumo_id.lower()}: spacing {spacing_m:g} m at "
                f"{speed_mps:g} m/s leaves no positive {key} (vehicle length "
                f"{vehicle_length_m:g} m, minGap {min_gap_m:g} m)"
            )
    return {**{k: _fmt(v) for k, v in out.items()}, **given}


def equilibrium_spacing(
    model: str,
    params: Mapping[str, str | float],
    speed_mps: float,
    vehicle_length_m: float = 5.0,
    min_gap_m: float = 2.5,
    *,
    desired_speed_mps: float | None = None,
    behind_cacc: bool = True,
) -> float:
    """The front-to-front spacing at which ``model`` with ``params`` keeps ``speed_mps``
    behind a leader at the same speed (the inverse of :func:`default_params`) [m].

    ``behind_cacc``: for CACC, whether the vehicle ahead is a CACC vehicle (its CACC law,
    ``tau``) or not (the ACC law, ``tauCACCToACC``, default 1 s). A ``minGap`` in ``params``
    (as a time-gap policy sets it) replaces ``min_gap_m``.
    """
    sumo_id = sumo_model(model)
    p = {k: str(v) for k, v in params.items()}
    min_gap_m = _num(p, "minGap", min_gap_m)
    base = vehicle_length_m + min_gap_m
    if sumo_id in IDM_FAMILY:
        factor = _idm_factor(speed_mps, desired_speed_mps, _num(p, "delta", IDM_DELTA))
        return vehicle_length_m + (min_gap_m + _num(p, "tau", 1.0) * speed_mps) / factor
    if sumo_id == "ACC":
        return base + _num(p, "tau", 1.0) * speed_mps + acc_margin_m(speed_mps)
    if sumo_id == "CACC":
        if behind_cacc:
            return base + _num(p, "tau", 1.0) * speed_mps
        return base + _num(p, "tauCACCToACC", 1.0) * speed_mps + acc_margin_m(speed_mps)
    if sumo_id == "W99":
        return base + _num(p, "cc1", 1.3) * speed_mps + _num(p, "cc2", W99_CC2) / 2.0
    return base + _num(p, "tau", 1.0) * speed_mps


def vtype_xml(
    vtype_id: str,
    base_vtype_attrs: Mapping[str, str],
    model: str,
    params: Mapping[str, str | float],
) -> str:
    """An additional file defining vType ``vtype_id``: ``base_vtype_attrs`` (a vType's
    attributes; its ``id`` and ``carFollowModel`` are dropped) with ``carFollowModel`` set to
    ``model``'s SUMO id and ``params`` on top."""
    attrs = {k: str(v) for k, v in base_vtype_attrs.items() if k not in ("id", "carFollowModel")}
    attrs = {"id": vtype_id, **attrs, "carFollowModel": sumo_model(model)}
    attrs.update({k: str(v) for k, v in params.items()})
    body = " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items())
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<!-- written by perl_sumo.sim.sumo.baselines: the followers' car-following baseline -->\n"
        f"<additional>\n    <vType {body}/>\n</additional>\n"
    )


def speed_command(
    follow_speeds: np.ndarray, v: np.ndarray, dt_s: float, gain: float | np.ndarray
) -> np.ndarray:
    """The speed command that makes a lagged vehicle take the model's acceleration [m/s].

    A SUMO model's speed ``v_f`` is the speed it wants one step later, i.e. the acceleration
    ``a_des = (v_f - v) / dt``. Commanded as it is to the plant's actuator (``a+ = g (u -
    v)``) it would give only ``g dt`` of that acceleration (0.2 with tau 0.5 s, dt 0.1 s), and
    the cap ``v_f >= v - emergencyDecel dt`` would limit braking to ``g dt`` x 9 m/s^2: every
    model then collides in the paper's scenario 2. So the command inverts the controller's
    lag model (gain ``g``, the MPC's own ``VehicleModel(dt, mpc.model).gain``, the same
    knowledge the MPC has): ``u = v + a_des / g``, which gives ``a_{k+1} = a_des`` when the
    model is right (one step later than SUMO's own vehicle).
    """
    v = np.asarray(v, dtype=float)
    return v + (np.asarray(follow_speeds, dtype=float) - v) / (dt_s * gain)


def _fmt(value: float) -> str:
    """A parameter value as SUMO reads it (10 significant digits)."""
    return f"{value:.10g}"
