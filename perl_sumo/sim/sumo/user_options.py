"""The SUMO options a user gives (the ``.sumocfg``'s own and ``sumo.extra_args``): which are
outputs that go to the run folder, which are refused, and the ballistic step method.

* **Outputs** (:func:`is_output`: every ``FILE`` option of SUMO's ``output`` and ``report``
  sections, such as ``summary-output``, ``queue-output``, ``statistic-output``,
  ``lanechange-output``, ``emission-output``, ``netstate-dump``, ``log``, and the devices'
  ``*.output`` / ``*.file`` options such as ``device.ssm.file``): each one the user asks for is
  written into the run folder as ``<name><suffix>`` (:func:`output_file`: the option's name
  without ``-output``, e.g. ``summary.xml``; the suffix of the user's file name when it is one
  SUMO writes another format for, ``.csv``, ``.parquet``, ``.gz``), so the runs of a batch never
  share one. Those perl-sumo writes itself (``fcd-output``, ``collision-output``,
  ``tripinfo-output``, ``error-log``) are replaced by its own, in the run folder as well.
* **Refused** (one line naming the option): in ``extra_args``, the options perl-sumo sets
  (:data:`OURS`), the scenario's inputs (they belong in the ``.sumocfg``, where the checks read
  them), options that end SUMO or the co-simulation early or change its clock
  (:data:`BREAKING`), and an output given with a folder (it is written to the run folder); in
  either, ``output-prefix`` and ``save-state.*`` (files named outside perl-sumo's control).
* **Ballistic**: the plant's equivalence with the paper's model (``x += v dt + a dt^2 / 2``)
  rests on SUMO's ballistic position update; perl-sumo always sets
  ``--step-method.ballistic true`` (refused in ``extra_args``), and :func:`ballistic_note` is
  the warning written to the run's ``sumo.log`` when the ``.sumocfg`` does not set it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from perl_sumo.errors import ConfigError
from perl_sumo.sim.sumo.options import Option, is_true, option, split_args, sumocfg_options

OURS = frozenset(
    {
        "configuration-file",
        "step-length",
        "begin",
        "seed",
        "collision.action",
        "collision.check-junctions",
        "collision.mingap-factor",
        "no-step-log",
        "no-warnings",
        "duration-log.disable",
        "fcd-output",
        "fcd-output.acceleration",
        "device.fcd.explicit",
        "collision-output",
        "tripinfo-output",
        "tripinfo-output.write-unfinished",
        "device.emissions.probability",
        "scale",
        "step-method.ballistic",
        "error-log",
    }
)
"""Options perl-sumo sets on SUMO's command line (``scale`` is ``sumo.demand_scale``)."""

INPUTS = frozenset({"net-file", "route-files", "additional-files"})
"""The scenario's inputs: given in the ``.sumocfg``, where perl-sumo's checks read them."""

BREAKING = frozenset(
    {
        "end",
        "remote-port",
        "num-clients",
        "load-state",
        "load-state.offset",
        "save-configuration",
        "save-template",
        "save-schema",
        "help",
        "version",
        "print-options",
        "output-prefix",
        "save-state.times",
        "save-state.period",
        "save-state.prefix",
        "save-state.files",
    }
)
"""Options that end SUMO before the run (``end``, the ``save-*`` and ``help`` family), take the
co-simulation's clock or connection (``remote-port``, ``load-state``), or name output files
outside perl-sumo's control (``output-prefix``, ``save-state.*``)."""

DEVICE_OUTPUTS = frozenset(
    {
        "device.rerouting.output",
        "device.taxi.dispatch-algorithm.output",
        "device.taxi.idle-algorithm.output",
        "device.ssm.file",
        "device.toc.file",
    }
)
"""Output files of SUMO's devices (outside its ``output`` section)."""

KEEP_SUFFIXES = (".csv.gz", ".xml.gz", ".parquet", ".csv", ".gz", ".txt", ".log")
"""Suffixes of a user's output name kept in the run folder (SUMO picks CSV or Parquet by the
name; ``.gz`` gzips)."""

OUR_FILES = frozenset(
    {
        "fcd",
        "collisions",
        "tripinfo",
        "edgedata",
        "lanedata",
        "netdata",
        "netemissions",
        "signals",
        "sumo",
        "steps",
    }
)
"""Names perl-sumo's own outputs use in a run folder (a user output that would take one is
named after its whole option instead, e.g. ``edgedata-output.xml``)."""

LOG_NAME = "sumo.log"
"""The run folder's log of SUMO's warnings and errors (``--error-log``)."""


@dataclass(frozen=True)
class UserOutput:
    """One output the user asks SUMO for, redirected into the run folder."""

    option: str
    """SUMO's long option name (``summary-output``)."""
    name: str
    """Its file name in the run folder (``summary.xml``)."""


def is_output(opt: Option) -> bool:
    """Whether ``opt`` makes SUMO write a file (module doc)."""
    if opt.name in DEVICE_OUTPUTS:
        return True
    if opt.type != "FILE" or opt.section not in ("output", "report"):
        return False
    return not opt.name.endswith("input-file") and not opt.name.startswith("save-state.")


def output_file(option: str, value: str) -> str:
    """The run folder's file name for output ``option`` that the user named ``value``."""
    stem = option.removeprefix("device.").removesuffix("-output").removesuffix(".output")
    stem = stem.removesuffix(".file").replace(".", "-")
    if stem in OUR_FILES:
        stem = option.replace(".", "-")
    given = Path(value.strip()).name.lower()
    suffix = next((s for s in KEEP_SUFFIXES if given.endswith(s)), "")
    if suffix in ("", ".gz"):
        suffix = (".log" if option in ("log", "message-log") else ".xml") + suffix
    return stem + suffix


def sumocfg_outputs(sumocfg: Path, key: str) -> list[UserOutput]:
    """The outputs the ``.sumocfg`` asks for that perl-sumo does not write itself; ConfigError
    ``"<key>: ..."`` for an option it refuses there (module doc)."""
    found = []
    for name, value in sumocfg_options(sumocfg, key).items():
        if name.startswith("save-state.") or name == "output-prefix":
            if value:
                raise ConfigError(
                    f"{key}: {sumocfg} sets {name}: its files would be named outside the run "
                    f"folder; remove it (perl-sumo writes every output into the run folder)"
                )
            continue
        opt = option(name)
        if opt is not None and is_output(opt) and value and name not in OURS:
            found.append(UserOutput(name, output_file(name, value)))
    return found


def check_extra_args(args: Sequence[str], key: str) -> list[UserOutput]:
    """Validate ``sumo.extra_args``; the outputs it asks for (each into the run folder).

    Raises
    ------
    ConfigError
        ``"<key>: ..."`` naming an argument SUMO does not know, an option perl-sumo sets, an
        input, an option that would break the run, or an output given with a folder.
    """
    outputs = []
    for opt, value in split_args(args, key):
        name = opt.name
        if name in OURS:
            raise ConfigError(f"{key}: --{name} is set by perl-sumo (see README, In SUMO)")
        if name in INPUTS:
            raise ConfigError(
                f"{key}: --{name} is an input of the scenario: give it in the .sumocfg"
            )
        if name in BREAKING:
            raise ConfigError(
                f"{key}: --{name} would end SUMO early, take the co-simulation's clock or name "
                f"files outside the run folder"
            )
        if is_output(opt):
            if Path(value).name != value or value in ("", ".", ".."):
                raise ConfigError(
                    f"{key}: --{name} {value!r}: outputs are written to the run folder; "
                    f"give a file name without a folder"
                )
            outputs.append(UserOutput(name, output_file(name, value)))
    return outputs


def sumocfg_ballistic(sumocfg: Path, key: str = "sumocfg") -> bool:
    """Whether the ``.sumocfg`` sets ``step-method.ballistic`` true."""
    return is_true(sumocfg_options(sumocfg, key).get("step-method.ballistic", "false"))


def ballistic_note(sumocfg: Path) -> str:
    """The run log's warning for a ``.sumocfg`` without the ballistic step method."""
    return (
        f"perl-sumo: Warning: {sumocfg} does not set step-method.ballistic; perl-sumo sets "
        f"--step-method.ballistic true (the plant's equivalence with the paper's model rests "
        f"on SUMO's ballistic update)"
    )


def run_settings(sumocfg: Path, extra_args: Sequence[str], folder: Path, key: str) -> dict:
    """The :class:`~perl_sumo.sim.sumo.command.SumoRun` fields for the user's SUMO options of a
    run in ``folder``: ``extra_args`` (validated, its outputs taken out), ``user_outputs`` (the
    ``.sumocfg``'s and ``extra_args``' outputs, as ``folder/run.<name>``; ``extra_args`` wins
    over the ``.sumocfg`` for the same option), ``log_file`` (``folder/run.sumo.log``) and
    ``log_notes`` (the ballistic warning); ConfigError ``"<key>...: ..."`` for a refused
    option."""
    outputs = {o.option: o for o in sumocfg_outputs(sumocfg, f"{key}.sumocfg")}
    extra = check_extra_args(extra_args, f"{key}.extra_args")
    outputs |= {o.option: o for o in extra}
    kept: list[str] = []
    for opt, value in split_args(extra_args, f"{key}.extra_args"):
        if not is_output(opt):
            kept += [f"--{opt.name}", value]
    names = [o.name for o in outputs.values()]
    if len(set(names)) != len(names):
        raise ConfigError(f"{key}: two SUMO outputs would write the same file ({names})")
    notes = () if sumocfg_ballistic(sumocfg, f"{key}.sumocfg") else (ballistic_note(sumocfg),)
    return {
        "extra_args": tuple(kept),
        "user_outputs": tuple((o.option, str(folder / f"run.{o.name}")) for o in outputs.values()),
        "log_file": folder / f"run.{LOG_NAME}",
        "log_notes": notes,
    }


def add_log_notes(log_file: Path | None, notes: Sequence[str]) -> None:
    """Write ``notes`` at the head of SUMO's log ``log_file`` (after SUMO closed it; created if
    SUMO wrote nothing)."""
    if log_file is None or not notes:
        return
    said = log_file.read_text(errors="replace") if log_file.exists() else ""
    log_file.write_text("".join(f"{n}\n" for n in notes) + said)
