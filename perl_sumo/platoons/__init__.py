"""Platoons of connected automated vehicles (CAVs) in traffic: which background vehicles are
CAVs (:mod:`~perl_sumo.platoons.draw`) and how they form, join, split and leave platoons
(:mod:`~perl_sumo.platoons.manager`), as pure logic fed by observations: nothing here starts
SUMO."""
