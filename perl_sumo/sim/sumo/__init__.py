"""SUMO co-simulation: ``bridge`` (libsumo/TraCI), ``files`` (the one reader of SUMO's files),
``demand``/``network``/``takeover``/``check`` (validation before SUMO starts), ``command``
(a run's outputs, SUMO's command line), ``plant``/``placement``/``observe`` (the SUMO plant),
``baselines`` (SUMO's car-following models as controllers) and ``setup`` (a scenario's plant)."""
