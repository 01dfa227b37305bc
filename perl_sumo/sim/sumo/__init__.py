"""SUMO co-simulation: ``bridge`` (libsumo/TraCI), ``files`` (the one reader of SUMO's files),
``demand``/``network``/``takeover``/``check`` (validation before SUMO starts), ``command``
(a run's outputs, SUMO's command line), the SUMO plant by composition (``plant``: the
simulation and ``launch``; ``platoon``: the platoon in it, placed by ``placement`` through
``warmup``, ``insertion`` or ``formation``, read by ``observe``, counted by ``counters``;
``modes``, ``limits``, ``signals``, ``follow``), ``baselines`` (SUMO's car-following models as
controllers) and ``setup`` (a scenario's plant)."""
