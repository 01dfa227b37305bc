"""What CAV traffic's step (:mod:`perl_sumo.experiments.cav_control`) carries for each CAV
(:class:`VehicleControl`, kept while it is in the simulation) and each platoon
(:class:`PlatoonView`, made each step)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from perl_sumo.control.residual import Residual
from perl_sumo.experiments.cav_platoons import PlatoonControl
from perl_sumo.platoon.state import PlatoonState
from perl_sumo.sim.actuation import ActuationError
from perl_sumo.sim.sumo.cavs import CavReading


@dataclass
class VehicleControl:
    """One CAV's own controller parts, kept while it is in the simulation (keyed by its id)."""

    residual: Residual
    actuator: ActuationError
    a_mps2: float = 0.0
    """Its lag's acceleration, applied over the coming step [m/s^2]."""
    pending: tuple[PlatoonState, np.ndarray, np.ndarray] | None = None
    """The last step's view, MPC and sent commands, to learn from once the step is seen."""


class PlatoonView(NamedTuple):
    """One platoon at one step as its MPC and learners see it (made by
    :meth:`~perl_sumo.experiments.cav_control.CavTraffic._view`)."""

    members: list[str]
    """Leader first."""
    rows: list[CavReading]
    """The members' readings."""
    own: list[VehicleControl]
    """The followers' own parts."""
    pva: np.ndarray
    """(3, 1 + I): p, v, a of the leader and the followers (the members' coordinate)."""
    control: PlatoonControl
    """Its MPC for these members."""
    state: PlatoonState
    """The measured state, with the foreign vehicles directly ahead of the followers."""
    cut_in: bool
    """Whether one is (a follower's ``ahead`` row not NaN)."""
