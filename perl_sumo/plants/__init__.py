"""Plants: what the controller drives. The point-mass plant and the SUMO plant (libsumo/TraCI,
imported only when a SUMO simulation starts)."""

from perl_sumo.plants.base import Plant, PlatoonState
from perl_sumo.plants.pointmass import PointMassPlant
from perl_sumo.plants.sumo import SumoOptions, SumoPlant

__all__ = ["Plant", "PlatoonState", "PointMassPlant", "SumoOptions", "SumoPlant"]
