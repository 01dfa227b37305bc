"""Test helper: a SUMO plant from a configuration path and settings given by field name."""

import dataclasses
from pathlib import Path

from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.plant import SumoPlant

SCENARIO_FIELDS = frozenset(f.name for f in dataclasses.fields(SumoScenario)) - {"extra_args"}
"""The scenario's fields (``extra_args`` goes to the SumoRun: the plant reads SUMO's options from
it, ``perl_sumo.sim.sumo.setup`` turns the scenario's into the run's)."""


def sumo_plant_at(sumocfg, profile, n, spacing_m, dt_s, dynamics, cls=SumoPlant, **fields):
    """``cls`` on ``sumocfg``: the keyword arguments that are fields of SumoScenario go into the
    scenario's sumo block, the others into the SumoRun."""
    block = {k: v for k, v in fields.items() if k in SCENARIO_FIELDS}
    run = {k: v for k, v in fields.items() if k not in SCENARIO_FIELDS}
    sumo = SumoScenario(sumocfg=str(Path(sumocfg)), **block)
    return cls(sumo, profile, n, spacing_m, dt_s, dynamics, SumoRun(**run))
