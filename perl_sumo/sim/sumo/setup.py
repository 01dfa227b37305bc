"""Setting up a scenario's SUMO plant: validate its files, choose the baseline's vType, open it.

:func:`sumo_plant` is what every command calls to get a :class:`SumoPlant` for a scenario; its
outputs (SUMO's FCD, collision, tripinfo and edgeData output) are written next to a given file
stem.
"""

from __future__ import annotations

import logging
from pathlib import Path

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.schema import Scenario
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.baselines import default_params, is_baseline, is_native, sumo_model
from perl_sumo.sim.sumo.check import check_sumo_scenario
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.files import defines_signals, find_vtype, read_sumocfg
from perl_sumo.sim.sumo.placement import DEPART_MARGIN_M, check_ids_unused
from perl_sumo.sim.sumo.plant import SumoPlant
from perl_sumo.sim.sumo.traffic_outputs import TrafficOutputs, traffic_files, write_additional
from perl_sumo.sim.sumo.user_options import run_settings

log = logging.getLogger(__name__)


def fcd_suffix(sumo: SumoScenario) -> str:
    """The FCD file's suffix: ``.fcd.xml``, ``.fcd.xml.gz`` (``fcd_gzip``) or ``.fcd.parquet``
    (``fcd_format: parquet``)."""
    if sumo.fcd_format == "parquet":
        return ".fcd.parquet"
    return ".fcd.xml" + (".gz" if sumo.fcd_gzip else "")


def baseline_options(
    scenario: Scenario, controller: str, overrides: tuple[tuple[str, str, float], ...] = ()
) -> dict:
    """The :class:`~perl_sumo.sim.sumo.command.SumoRun` fields for controller ``sumo:<model>``:
    its vType parameters are set so its equilibrium spacing at the leader's ``speed_mps`` is
    the scenario's spacing policy's (``spacing_m``, or s0 + L + h v with ``minGap`` = s0:
    :func:`~perl_sumo.sim.sumo.baselines.default_params`); ``overrides`` are
    ``(model, vType attribute, value)`` triples (model names as in ``sumo:<model>``). A
    ``:native`` suffix lets SUMO drive the followers (no injected error, no lag)."""
    assert scenario.sumo is not None
    model = sumo_model(controller)
    speed = scenario.leader.speed_mps
    factor = scenario.sumo.follower_speed_factor
    given: dict[str, str | float] = {"speedFactor": factor}
    given |= {key: value for name, key, value in overrides if sumo_model(name) == model}
    params = default_params(
        model, scenario.spacing_rule, speed, desired_speed_mps=factor * speed, overrides=given
    )
    return {
        "follower_model": model,
        "follower_model_params": tuple(sorted(params.items())),
        "follower_native": True if is_native(controller) else None,
    }


def clear_outputs(*paths: Path) -> None:
    """Remove whatever is at each of ``paths`` (an earlier run's file, or a symbolic link that
    SUMO would otherwise follow and write through, outside the output folder) before SUMO
    writes them; a :class:`ConfigError` naming a path that is a folder."""
    for path in paths:
        if path.is_dir() and not path.is_symlink():
            raise ConfigError(f"{path}: is a folder where SUMO writes an output file")
        path.unlink(missing_ok=True)  # a link itself, never its target


def _own_model(sumocfg: Path, scenario: Scenario) -> str:
    """The car-following model of the scenario's platoon vType (SUMO's default Krauss when its
    files do not set one)."""
    assert scenario.sumo is not None
    attrs = find_vtype(read_sumocfg(sumocfg), scenario.sumo.vtype) or {}
    return attrs.get("carFollowModel", "Krauss")


def sumo_plant(
    scenario: Scenario,
    config_path: Path,
    out_stem: Path,
    seed: int,
    gui: bool = False,
    controller: str = "mpc",
    baseline_params: tuple[tuple[str, str, float], ...] = (),
    reference: bool = False,
) -> SumoPlant:
    """The SUMO plant of ``scenario`` (paths relative to ``config_path``'s folder), its files
    validated first, writing FCD, collisions, tripinfo (emissions device on), the every-edge
    edgeData and emissions edgeData of the measurement window and the ``kpi_edges``' edgeData
    (all on the grid of ``kpi_period_s``) and, where the network has traffic lights, their
    states as SUMO switches them, next to ``out_stem``; for a ``sumo:<model>``
    controller, its followers get that car-following model (:func:`baseline_options`); with
    ``reference`` (the no-platoon reference run), SUMO's default model Krauss, natively, with
    the scenario vType's own parameters (none tuned); under the MPC the vType's own model,
    speed-commanded. Under every controller the followers' ``speedFactor`` is the scenario's
    ``follower_speed_factor`` (the same desired speed, the same time-loss measure). In
    insertion mode route files that define a vehicle with a platoon id (``leader``, ``f1``..)
    are refused (:func:`~perl_sumo.sim.sumo.placement.check_ids_unused`)."""

    assert scenario.sumo is not None
    out_stem.parent.mkdir(parents=True, exist_ok=True)
    base_dir = Path(config_path).parent
    room = scenario.followers * scenario.spacing_m + DEPART_MARGIN_M  # the default insertion point
    length = room if scenario.sumo.depart_pos_m is None else scenario.sumo.depart_pos_m
    check_sumo_scenario(
        scenario.sumo,
        base_dir,
        scenario.followers,
        f"{config_path}: scenarios.{scenario.name}.sumo",
        platoon_length_m=length,
        depart_lane=scenario.sumo.depart_lane,
    )
    if not scenario.sumo.leader:  # the route files' own `leader`, `f1`..: not also as traffic
        check_ids_unused(
            base_dir / scenario.sumo.sumocfg,
            scenario.followers,
            f"{config_path}: scenarios.{scenario.name}.sumo",
        )
    fcd = out_stem.with_name(out_stem.name + fcd_suffix(scenario.sumo))
    where = f"{config_path}: scenarios.{scenario.name}.sumo"
    sumocfg = base_dir / scenario.sumo.sumocfg
    user = run_settings(sumocfg, scenario.sumo.extra_args, out_stem.parent, where)
    for note in user["log_notes"]:
        log.warning("%s", note)
    extra = (
        baseline_options(scenario, controller, baseline_params) if is_baseline(controller) else {}
    )
    factor = {"speedFactor": repr(float(scenario.sumo.follower_speed_factor))}
    if reference:
        extra = {"follower_model": "Krauss", "follower_native": True}
    if not extra:  # the MPC's followers: the scenario vType's own model, speed-commanded
        extra = {"follower_model": _own_model(base_dir / scenario.sumo.sumocfg, scenario)}
        extra["follower_native"] = False
    if "follower_model_params" not in extra:
        extra["follower_model_params"] = tuple(factor.items())
    traffic = TrafficOutputs(
        edges=tuple(scenario.sumo.kpi_edges),
        network=True,
        period_s=scenario.sumo.kpi_period_s,
        signals=defines_signals(read_sumocfg(sumocfg, where)),
    )
    files = traffic_files(out_stem, traffic)
    collisions = out_stem.with_name(out_stem.name + ".collisions.xml")
    outputs = [Path(p) for _, p in user["user_outputs"]] + [user["log_file"]]
    clear_outputs(fcd, collisions, *files.outputs(), *filter(None, [files.additional]), *outputs)
    write_additional(traffic, files)
    scale = scenario.sumo.demand_scale
    user["extra_args"] = (() if scale == 1.0 else ("--scale", repr(float(scale)))) + user[
        "extra_args"
    ]
    run = SumoRun(
        **user,
        traffic=traffic,
        traffic_files=files,
        fcd_output=fcd,
        collision_output=collisions,
        seed=seed,
        gui=gui,
        **extra,
    )
    return SumoPlant.from_scenario(scenario, base_dir, run)
