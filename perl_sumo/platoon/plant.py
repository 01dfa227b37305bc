"""The plant interface: what moves the platoon, and what it declares it can do and report.

A plant (the point-mass plant :class:`~perl_sumo.sim.pointmass.PointMassPlant`, the SUMO plant
:class:`~perl_sumo.sim.sumo.plant.SumoPlant`) moves one platoon: ``reset`` once, then ``step``
every dt. What the run loop may ask of it beyond that is declared, never probed: its fixed
:class:`PlantCapabilities`, the platoon's identity in the plant's world (``ids``, ``t0_sumo_s``,
``road_offset_m``), each step's readings (``lanes``, ``a_demanded``, ``limited``) and, once the
run has ended, its :class:`PlantReport`. A plant without a feature gives its honest default
(no lanes: an empty list; its own clock: ``t0_sumo_s`` 0; no traffic: ``capabilities.traffic``
False).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from perl_sumo.platoon.state import PlatoonState


@dataclass(frozen=True)
class PlantCapabilities:
    """What a plant can do, fixed once it is built (for the whole run)."""

    traffic: bool = False
    """Vehicles not of the platoon (cut-ins) or stop lines can stand directly ahead of a
    follower (rows of :attr:`PlatoonState.ahead`): the MPC needs its obstacle rows."""
    vehicle_limits: bool = False
    """The plant bounds the followers' accelerations by their physical limits in this run;
    :attr:`Plant.a_demanded` and :attr:`Plant.limited` report each step's."""
    car_following: bool = False
    """:meth:`Plant.follow_speeds` gives the speeds the plant's own car-following models
    choose (the ``sumo:<model>`` baselines)."""
    native_followers: bool = False
    """The plant drives the followers itself with their car-following model: the commands
    given to ``step`` are ignored, so no actuation error or lag is applied."""


@dataclass(frozen=True)
class PlantReport:
    """What a plant says about a run once it has ended (:meth:`Plant.report`)."""

    counts: Mapping[str, int] = field(default_factory=dict)
    """Safety counts for the run's record, in their record order: ``collisions`` (contacts of
    a platoon vehicle) and ``cutins``, and where the plant knows them ``emergency_brakes``."""
    info: Mapping[str, float] = field(default_factory=dict)
    """What the record's ``placement`` says (SUMO: when and how control started, SUMO's own
    counts); empty for a plant that places the platoon as given."""
    metrics: Mapping[str, float] = field(default_factory=dict)
    """Metrics the plant adds to the run's (SUMO: ``red_light_violations``); empty: none."""


class Plant(Protocol):
    """Something that moves one platoon: ``reset`` once, then ``step`` every dt; ``close``."""

    @property
    def capabilities(self) -> PlantCapabilities:
        """What this plant can do (fixed for the run)."""
        ...

    @property
    def ids(self) -> Sequence[str]:
        """The platoon's vehicle ids, leader first, shape ``(I + 1,)`` (known after ``reset``)."""
        ...

    @property
    def t0_sumo_s(self) -> float:
        """The simulator's time stamp of the state at ``t_0`` [s]: the step log's
        ``sumo_time_s`` is ``t_k`` plus this (0 for a plant whose clock is the loop's)."""
        ...

    @property
    def road_offset_m(self) -> float:
        """``p + road_offset_m`` is the position along the road common to all vehicles [m]
        (the step log's ``road_pos_m``; 0 for a plant without a road)."""
        ...

    @property
    def lanes(self) -> Sequence[str]:
        """Each vehicle's lane at the last state, leader first; empty where the plant has no
        lanes."""
        ...

    @property
    def a_demanded(self) -> np.ndarray:
        """The acceleration the last step's commands asked for, before the vehicle limits,
        shape ``(I,)`` [m/s^2] (meaningful with ``capabilities.vehicle_limits``)."""
        ...

    @property
    def limited(self) -> np.ndarray:
        """Where a vehicle limit bound on the last step, shape ``(I,)`` bool."""
        ...

    @property
    def timing(self) -> Mapping[str, float]:
        """The plant's own part timings, summed over the run [s] (empty: none kept)."""
        ...

    def reset(self) -> PlatoonState:
        """Place the platoon at its initial state and return it."""
        ...

    def step(self, u_actuated: np.ndarray) -> PlatoonState:
        """Apply the followers' actuated speed commands [m/s] for one step; return the new state."""
        ...

    def follow_speeds(self, state: PlatoonState) -> np.ndarray | None:
        """The speed [m/s] each follower's car-following model chooses now, shape ``(I,)``,
        from the followers' speeds in ``state``; ``None`` when the plant drives them itself
        (``capabilities.native_followers``). Only with ``capabilities.car_following``."""
        ...

    def report(self) -> PlantReport:
        """What the plant says about the run (valid after ``close`` too)."""
        ...

    def close(self) -> None:
        """Release resources (a SUMO process, files)."""
        ...
