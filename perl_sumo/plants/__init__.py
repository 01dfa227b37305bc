"""Plants: what the controller drives. The point-mass plant here; the SUMO plant next to it."""

from perl_sumo.plants.base import Plant, PlatoonState
from perl_sumo.plants.pointmass import PointMassPlant

__all__ = ["Plant", "PlatoonState", "PointMassPlant"]
