"""One SUMO run's outputs and settings (:class:`SumoRun`) and the SUMO command line built from them.

The scenario's :class:`~perl_sumo.scenario.schema.SumoScenario` says where and how the platoon
drives; a :class:`SumoRun` says what a single run writes (FCD, collisions), with which seed, in
the GUI or not, and, for a car-following baseline (``sumo:<model>``), the followers' model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from perl_sumo.scenario.controllers import sumo_model
from perl_sumo.sim.sumo.baselines import INTERCEPTED
from perl_sumo.sim.sumo.files import read_sumocfg
from perl_sumo.sim.sumo.traffic_outputs import TrafficFiles, TrafficOutputs, sumo_options


@dataclass(frozen=True)
class SumoRun:
    """What one SUMO run writes and how SUMO is started for it (not part of the scenario)."""

    fcd_output: Path | None = None
    """Write SUMO's floating-car data (with accelerations) to this file."""
    fcd_gzip: bool | None = None
    """Write the FCD file gzipped (``.gz`` is appended to its name if missing); ``None``: as the
    scenario's ``fcd_gzip``."""
    collision_output: Path | None = None
    """Write SUMO's collision output to this file."""
    seed: int = 0
    """SUMO's random seed (``--seed``)."""
    gui: bool = False
    """Run ``sumo-gui`` through TraCI instead of libsumo."""
    extra_args: tuple[str, ...] = ()
    """More SUMO command-line arguments, appended last (an option given here replaces ours)."""
    follower_model: str | None = None
    """Give the followers this SUMO car-following model (a ``carFollowModel`` id or a
    :data:`perl_sumo.scenario.controllers.MODELS` name, e.g. ``IDM``, ``sumo:cacc``): they drive
    with vType ``perl_<model>``, a copy of the scenario's ``vtype`` (as its files define it) with
    that model and ``follower_model_params``. ``None``: the followers keep ``vtype``."""
    follower_model_params: Mapping[str, str] | tuple[tuple[str, str], ...] = ()
    """vType attributes of ``perl_<model>`` on top of the copy (``tau``, gains; see
    :func:`perl_sumo.sim.sumo.baselines.default_params`); stored as ``(key, value)`` string
    pairs."""
    follower_native: bool | None = None
    """With ``follower_model``: ``True`` lets SUMO drive the followers with the model (not
    speed-commanded: no actuation error or lag, ``step`` ignores the commands); ``False`` keeps
    them speed-commanded (see :meth:`~perl_sumo.sim.sumo.plant.SumoPlant.follow_speeds`);
    ``None``: native unless the model is in :data:`perl_sumo.sim.sumo.baselines.INTERCEPTED`."""

    user_outputs: tuple[tuple[str, str], ...] = ()
    """The outputs the user asks for (the ``.sumocfg``'s own and ``sumo.extra_args``'), as
    ``(long option name, file)`` pairs: each written to that file (in the run folder: see
    :mod:`perl_sumo.sim.sumo.user_options`)."""
    log_file: Path | None = None
    """SUMO's warnings and errors go to this file (``--error-log``; ``--no-warnings`` keeps
    them off the terminal); ``None``: SUMO's warnings are not kept."""
    log_notes: tuple[str, ...] = ()
    """perl-sumo's own warnings about the SUMO settings (a ``.sumocfg`` without the ballistic
    step method), written at the head of ``log_file`` when SUMO closes."""

    traffic: TrafficOutputs | None = None
    """SUMO's traffic-level outputs to request (tripinfo with the emissions device, edge/lane
    data: :mod:`perl_sumo.sim.sumo.traffic_outputs`); ``None``: none."""
    traffic_files: TrafficFiles | None = None
    """Where ``traffic`` is written (its additional file already written by the caller:
    :func:`~perl_sumo.sim.sumo.traffic_outputs.write_additional`); needed with ``traffic``."""

    def __post_init__(self) -> None:
        if (self.traffic is None) != (self.traffic_files is None):
            raise ValueError("SumoRun: traffic and traffic_files go together")
        params = self.follower_model_params
        pairs = params.items() if isinstance(params, Mapping) else params
        object.__setattr__(self, "follower_model_params", tuple((str(k), str(v)) for k, v in pairs))
        object.__setattr__(self, "extra_args", tuple(self.extra_args))
        outs = tuple((str(k), str(v)) for k, v in self.user_outputs)
        object.__setattr__(self, "user_outputs", outs)
        object.__setattr__(self, "log_notes", tuple(self.log_notes))
        if self.follower_model is not None:
            model = sumo_model(self.follower_model, "SumoRun.follower_model")
            object.__setattr__(self, "follower_model", model)
        elif self.follower_model_params or self.follower_native:
            raise ValueError("follower_model_params / follower_native need a follower_model")

    @property
    def native_followers(self) -> bool:
        """Whether SUMO drives the followers with ``follower_model`` (not speed-commanded):
        ``follower_native``, by default for the models not in
        :data:`~perl_sumo.sim.sumo.baselines.INTERCEPTED`; never without a model."""
        if self.follower_model is None:
            return False
        if self.follower_native is None:
            return self.follower_model not in INTERCEPTED
        return self.follower_native


def sumo_args(
    sumocfg: Path,
    step_length_s: float,
    run: SumoRun,
    fcd_path: Path | None,
    vtype_file: Path | None = None,
    fcd_vehicles: Sequence[str] | None = None,
) -> list[str]:
    """SUMO's command line (without the binary) for ``run``; an option in ``run.extra_args``
    replaces ours. ``vtype_file`` (the baseline's vType) is loaded after the configuration's own
    additional files, or appended to an ``--additional-files`` / ``-a`` of ``extra_args``.
    ``fcd_vehicles``: the FCD output holds only these vehicles (SUMO's fcd device given to
    them alone, ``--device.fcd.explicit``); ``None``: every vehicle. ``run.traffic``'s options
    (tripinfo, emissions device) are added, its additional file after the vType file. SUMO's
    ballistic step method is always set; ``run.log_file`` keeps SUMO's warnings and errors;
    ``run.user_outputs`` go where they say."""
    ours = [
        ("-c", str(sumocfg)),
        ("--step-length", repr(float(step_length_s))),
        ("--begin", "0"),
        ("--seed", str(run.seed)),
        ("--collision.action", "warn"),
        ("--collision.check-junctions", "true"),
        # only physical collisions (bumpers meet), as the project's own gap < 0; SUMO's default
        # also registers a gap below the vType's minGap (a Krauss car at standstill exactly at
        # its minGap counted as a collision)
        ("--collision.mingap-factor", "0"),
        ("--no-step-log", "true"),
        ("--no-warnings", "true"),
        ("--duration-log.disable", "true"),
        # the plant's equivalence with the paper's model rests on the ballistic update
        ("--step-method.ballistic", "true"),
    ]
    if run.log_file is not None:
        ours.append(("--error-log", str(run.log_file)))
    ours += [(f"--{name}", path) for name, path in run.user_outputs]
    if fcd_path is not None:
        ours += [("--fcd-output", str(fcd_path)), ("--fcd-output.acceleration", "true")]
        if fcd_vehicles is not None:
            ours.append(("--device.fcd.explicit", ",".join(fcd_vehicles)))
    if run.collision_output is not None:
        ours.append(("--collision-output", str(run.collision_output)))
    added = [] if vtype_file is None else [str(vtype_file)]
    if run.traffic is not None and run.traffic_files is not None:
        opts = sumo_options(run.traffic, run.traffic_files)
        ours += list(zip(opts[::2], opts[1::2], strict=True))
        if run.traffic_files.additional is not None:
            added.append(str(run.traffic_files.additional))
    extra = list(run.extra_args)
    if added:
        extra, merged = append_additional(extra, ",".join(added))
        if not merged:  # the configuration's own additional files, then ours
            files = read_sumocfg(sumocfg).additional_files
            ours.append(("--additional-files", ",".join([*map(str, files), *added])))
    given = {a.split("=")[0] for a in extra if a.startswith("-")}
    return [a for pair in ours if pair[0] not in given for a in pair] + extra


def append_additional(args: Sequence[str], path: str) -> tuple[list[str], bool]:
    """``args`` with ``path`` appended to its ``--additional-files`` (or ``-a``,
    ``--additional``) option; whether there was one."""
    out = list(args)
    for j, arg in enumerate(out):
        if arg in ("-a", "--additional-files", "--additional") and j + 1 < len(out):
            out[j + 1] = f"{out[j + 1]},{path}"
            return out, True
        for long in ("--additional-files=", "--additional="):
            if arg.startswith(long):
                out[j] = f"{arg},{path}"
                return out, True
    return out, False
