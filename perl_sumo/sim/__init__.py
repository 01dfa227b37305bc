"""What the controller drives: the point-mass plant, the followers' actuators and limits, the
injected actuation error, sensors and links, and the SUMO co-simulation
(:mod:`perl_sumo.sim.sumo`); the plant interface and platoon state are in
:mod:`perl_sumo.platoon`."""
