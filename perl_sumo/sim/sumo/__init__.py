"""SUMO co-simulation: the libsumo/TraCI bridge, the SUMO plant, validation of a scenario's SUMO
files, and SUMO's car-following models as baseline controllers."""
