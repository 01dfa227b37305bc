"""The SUMO plant's safety counters: collisions, cut-ins, emergency brakings and stops.

* Collisions: SUMO's collision detection (``--collision.action warn``) involving a platoon
  vehicle, a pair counted once per contiguous contact.
* Cut-ins: a vehicle not of the platoon starting to be directly ahead of a follower (the pairs
  :class:`~perl_sumo.sim.sumo.observe.Observation` finds each step), a pair counted once per
  contiguous stay.
* Emergency brakings: vehicle-steps in which a platoon vehicle decelerated harder than its
  ``emergencyDecel`` (SUMO warns about strong braking but exposes no count of it); emergency
  stops: vehicle-steps of platoon vehicles that SUMO reported as emergency stops
  (``simulation.getEmergencyStoppingVehiclesIDList``, subscribed).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perl_sumo.sim.sumo.bridge import SumoBackend

BRAKE_TOLERANCE_MPS2 = 1e-9
"""A deceleration counts as an emergency braking only beyond ``emergencyDecel`` plus this
[m/s^2]: braking at exactly ``emergencyDecel`` (SUMO's own bound) is not one."""


class SafetyCounters:
    """The run's safety counts of one platoon in SUMO (module doc).

    Parameters
    ----------
    backend
        The simulation the platoon drives in.
    dt_s
        SUMO's step [s] (decelerations are speed changes over it).
    """

    def __init__(self, backend: SumoBackend, dt_s: float):
        self.backend = backend
        self.dt_s = dt_s
        self.reset()

    def reset(self) -> None:
        """Every count 0, no platoon (before :meth:`start`)."""
        self.collisions = 0
        """Collisions involving a platoon vehicle (a pair counted once per contiguous contact)."""
        self.collision_events: list[tuple[float, str, str]] = []
        """``(t_s, collider, victim)`` of each counted collision (plant time)."""
        self.cutins = 0
        """Cut-ins: a vehicle not of the platoon becoming directly ahead of a follower (a pair
        counted once per contiguous stay)."""
        self.cutin_events: list[tuple[float, str, str]] = []
        """``(t_s, intruder, follower)`` of each counted cut-in (plant time)."""
        self.emergency_brakes = 0
        """Vehicle-steps in which a platoon vehicle decelerated harder than its
        ``emergencyDecel``."""
        self.emergency_stops = 0
        """Vehicle-steps of platoon vehicles that SUMO reported as emergency stops."""
        self.emergency_decel = np.zeros(0)
        """Each platoon vehicle's ``emergencyDecel`` (leader first) [m/s^2], read at
        :meth:`start`."""
        self._brake_limit = np.zeros(0)
        self._platoon: frozenset[str] = frozenset()
        self._contacts: set[tuple[str, str]] = set()
        self._intrusions: set[tuple[str, str]] = set()
        self._estop_var: int | None = None

    def start(self, ids: Sequence[str]) -> None:
        """Count for the platoon ``ids`` (leader first) from now on: subscribe to SUMO's
        emergency stops and read each vehicle's ``emergencyDecel``."""
        api = self.backend.api
        self._estop_var = self.backend.tc.VAR_EMERGENCYSTOPPING_VEHICLES_IDS
        api.simulation.subscribe([self._estop_var])
        self.emergency_decel = np.array([api.vehicle.getEmergencyDecel(vid) for vid in ids])
        self._brake_limit = self.emergency_decel + BRAKE_TOLERANCE_MPS2
        self._platoon = frozenset(ids)

    def intrusions(self, t_s: float, pairs: Sequence[tuple[str, str]]) -> None:
        """Count the ``(intruder, follower)`` pairs that are new at plant time ``t_s`` (``pairs``
        are the foreign vehicles directly ahead of a follower now, in follower order)."""
        for pair in pairs:
            if pair not in self._intrusions:
                self.cutins += 1
                self.cutin_events.append((round(t_s, 9), *pair))
        self._intrusions = set(pairs)

    def count(self, t_s: float, v_prev: np.ndarray, v: np.ndarray) -> None:
        """Update the collision, emergency-braking and emergency-stop counters after the step
        that took the platoon's speeds (leader first) from ``v_prev`` to ``v`` [m/s]."""
        api = self.backend.api
        decel = (v_prev - v) / self.dt_s
        self.emergency_brakes += int(np.count_nonzero(decel > self._brake_limit))
        stops = api.simulation.getSubscriptionResults().get(self._estop_var, ())
        if stops:
            self.emergency_stops += sum(vid in self._platoon for vid in stops)
        collisions = api.simulation.getCollisions()
        if not (collisions or self._contacts):
            return
        contacts = set()
        for c in collisions:
            if c.collider in self._platoon or c.victim in self._platoon:
                pair = (c.collider, c.victim)
                contacts.add(pair)
                if pair not in self._contacts:
                    self.collisions += 1
                    self.collision_events.append((round(t_s, 9), c.collider, c.victim))
        self._contacts = contacts

    def counts(self) -> dict[str, int]:
        """The record's counts, in its order: ``collisions``, ``emergency_brakes``, ``cutins``."""
        return {
            "collisions": self.collisions,
            "emergency_brakes": self.emergency_brakes,
            "cutins": self.cutins,
        }
