"""What the controller drives: the plant interface and platoon state, the point-mass plant, the
injected actuation error, and the SUMO co-simulation (:mod:`perl_sumo.sim.sumo`)."""
