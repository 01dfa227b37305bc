"""CAV traffic: every platoon the CAVs of the background demand form, each under PERL, in one
SUMO run.

:func:`run_cav_traffic` starts SUMO with the scenario's configuration and, every step: tags the
departing CAVs (:class:`~perl_sumo.sim.sumo.cavs.CavFleet`, the ``sumo.cavs`` share or vTypes),
lets the platoon manager form and maintain platoons from what is observed
(:class:`~perl_sumo.platoons.manager.PlatoonManager`), and gives each platoon's followers their
commands from the platoon's own centralised MPC (the paper's, :class:`~perl_sumo.control.mpc.
PlatoonMPC`), each vehicle's own residual learner and its own injected actuation error, through
the MPC's lag model (eq. 1) as in the SUMO plant. Platoon leaders and free CAVs are driven by
SUMO. It runs SUMO from its begin for ``sumo.depart_s + duration_s``; the scenario's own
platoon keys (``leader``, ``followers``, ``route``) are not used: the platoons are the CAVs'.

* Coordinates: a platoon's positions are odometers plus a per-vehicle offset fixed when the
  vehicle joins (the gap SUMO reports then, plus its predecessor's length), so that a platoon's
  spacings are SUMO's at the join and the odometers' afterwards (also across a foreign vehicle
  that cuts in, which the MPC then sees as an ``ahead`` row).
* A join's catch-up is a reference change: over the horizon, the joiner's desired spacing is
  its spacing now closing at :data:`CATCH_UP_MPS` to the platoon's spacing policy (its speed
  reference the leader's plus that), so it closes at that speed whatever it lost before; its
  platoon's MPC allows spacings up to the widest at the join (``d_max_m`` raised while someone
  joins, in steps of :data:`D_MAX_STEP_M`). MPCs are pooled by size and bound and reset when a
  platoon takes one.
* Learners are keyed by vehicle id: each controlled CAV's residual learner (one follower's) and
  actuation error (its own noise stream, in the order CAVs are first controlled) keep their
  state when it moves between platoons or is free for a while.
* Baseline ``sumo:<model>`` (e.g. ``sumo:cacc``, ``sumo:acc``): the CAVs at the same share and
  seed, each switched to a vType with SUMO's model (``cavs.vtype``'s attributes, its parameters
  matched to the spacing policy as the one-platoon baselines') and driven by SUMO, without a
  manager: what a user gets from plain per-vehicle ACC/CACC.
* Baseline ``simpla``: the same CAVs under SUMO's simpla and CACC, no MPC, no error
  (:mod:`~perl_sumo.sim.sumo.simpla`, :mod:`~perl_sumo.experiments.cav_simpla`).
* Step log: one row per CAV in the simulation and step (``platoon_id``, ``role``); events: the
  manager's, one row each (``events.parquet``).
* Speed: a follower's commanded speed is capped at what its lane allows (SUMO's
  ``getAllowedSpeed``: the limit times its speed factor), a joiner's at that plus
  :data:`CATCH_UP_MPS` (as simpla's catch-up vType drives faster), counted in
  ``speed_capped_steps``.
* Status: ``collision`` when SUMO reports a CAV in a collision, else ``ok``; SUMO's collisions
  with a CAV in them are counted (``cav_collisions``: collisions, not vehicles; the CAVs in
  them ``cav_collided_vehicles``), and gaps below ``NEAR_MISS_GAP_M`` between a
  controlled CAV and the vehicle ahead are counted as near misses (steps).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from perl_sumo.errors import ConfigError, PlantError
from perl_sumo.experiments.cav_control import CavTraffic, check_cav_run
from perl_sumo.experiments.cav_log import CavTrafficResult
from perl_sumo.experiments.cav_simpla import simpla_files
from perl_sumo.records import status as run_status
from perl_sumo.scenario.schema import ErrorModel, Scenario
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.cavs import baseline_vtype_file
from perl_sumo.sim.sumo.command import SumoRun, sumo_args
from perl_sumo.sim.sumo.simpla import SIMPLA, isolated, run_isolated
from perl_sumo.sim.sumo.user_options import add_log_notes


def run_cav_traffic(
    scenario: Scenario,
    controller: str,
    error: ErrorModel,
    seed: int = 0,
    error_name: str = "custom",
    base_dir: Path | str = ".",
    run: SumoRun | None = None,
    fcd_path: Path | None = None,
) -> CavTrafficResult:
    """Run ``scenario``'s CAV traffic (module doc) with ``controller`` under ``error``;
    ``sumo.sumocfg`` is relative to ``base_dir``, ``run`` has SUMO's settings (its seed; default
    ``seed``), ``fcd_path`` an FCD output of every vehicle (none by default); ``simpla`` in a
    process of its own (:func:`~perl_sumo.sim.sumo.simpla.run_isolated`)."""
    check_cav_run(scenario, controller, error)
    if controller == SIMPLA and not isolated():
        args = (scenario, controller, error, seed, error_name, base_dir, run, fcd_path)
        return run_isolated(run_cav_traffic, *args)
    assert scenario.sumo is not None
    run = run or SumoRun(seed=seed)
    sumocfg = Path(base_dir) / scenario.sumo.sumocfg
    if not sumocfg.is_file():
        raise ConfigError(f"scenarios.{scenario.name}.sumo.sumocfg: not found: {sumocfg}")
    backend = SumoBackend()
    steps = round((scenario.sumo.depart_s + scenario.duration_s) / scenario.dt_s)
    status, message = run_status.OK, ""
    cav = CavTraffic(scenario, controller, error, seed, backend)
    folder = tempfile.TemporaryDirectory(prefix="perl_sumo_cavs_")
    vtype_file = None
    if cav.baseline is not None:
        vtype_file = baseline_vtype_file(scenario, cav.baseline, sumocfg, Path(folder.name))
    elif cav.simpla is not None:
        vtype_file, simpla_cfg = simpla_files(scenario, sumocfg, Path(folder.name))
    try:
        backend.start(sumo_args(sumocfg, scenario.dt_s, run, fcd_path, vtype_file))
        if cav.simpla is not None:
            cav.simpla.simpla.load(simpla_cfg)
        for k in range(steps):
            cav.step(round(k * scenario.dt_s, 9))
            backend.step()
        cav.count_collisions()  # (the last step's)
        if cav.counts["cav_collisions"]:
            status = run_status.COLLISION
            message = (
                f"collision: {cav.counts['cav_collisions']} CAV collision(s), "
                f"{len(cav.collided)} CAV(s) in them ({', '.join(sorted(cav.collided))})"
            )
    except backend.errors as exc:
        status = message = f"aborted: SUMO refused a command ({' '.join(str(exc).split())})"
    except PlantError as exc:
        status = message = f"aborted: {exc}"
    finally:
        if cav.simpla is not None:
            cav.simpla.simpla.stop()
        backend.close()
        add_log_notes(run.log_file, run.log_notes)
        folder.cleanup()
    steps_table, events = cav.tables()
    return CavTrafficResult(
        scenario.name,
        controller,
        error_name,
        seed,
        status,
        steps_table,
        events,
        cav.metrics(),
        message,
    )
