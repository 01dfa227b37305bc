"""Starting SUMO for the SUMO plant: its command line, the FCD selection, the baselines' vType
file and what the configuration's files define (traffic, lights).

* Car-following baselines (``SumoRun.follower_model``, :mod:`perl_sumo.sim.sumo.baselines`): at
  ``reset`` an additional file defining vType ``perl_<model>`` (a copy of ``vtype``'s attributes
  from the configuration's route/additional files, with the model and ``follower_model_params``)
  is written to a temporary folder and passed with ``--additional-files`` after the
  configuration's own additional files (or appended to an ``--additional-files`` of
  ``extra_args``). Inserted followers are added as ``vtype`` (so the insertion check uses the
  tau trick of :mod:`~perl_sumo.sim.sumo.placement`) and switched to ``perl_<model>`` with
  ``vehicle.setType`` right after the insertion step, before they move; taken-over followers are
  switched at the take-over. The leader keeps its vType. *Intercepted* followers stay
  speed-commanded and :meth:`SumoPlant.follow_speeds` gives the model's speeds; *native*
  followers keep SUMO's speed mode (and with it SUMO's cooperative speed adjustments for merging
  vehicles), ``step`` ignores their commands and their ``a`` is SUMO's measured acceleration.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo import baselines
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.command import SumoRun, sumo_args
from perl_sumo.sim.sumo.files import defines_signals, defines_traffic, find_vtype, read_sumocfg
from perl_sumo.sim.sumo.user_options import add_log_notes


class Launch:
    """How the SUMO plant starts SUMO, and what the configuration's files define.

    Parameters
    ----------
    sumocfg
        The SUMO configuration.
    sumo
        The scenario's SUMO block (``vtype``, ``fcd``, ``fcd_gzip``, ``leader``, ``followers``).
    run
        The run's outputs and SUMO settings (FCD file, seed, GUI, baseline model).
    dt_s
        SUMO's step length [s].
    platoon_ids
        The platoon's ids as known before SUMO starts (inserted, or taken over by
        ``followers``; the leader alone when followers are found by prefix or vType).
    """

    def __init__(
        self,
        sumocfg: Path,
        sumo: SumoScenario,
        run: SumoRun,
        dt_s: float,
        platoon_ids: Sequence[str],
    ):
        self.sumocfg = sumocfg
        self.sumo = sumo
        self.run = run
        self.dt_s = dt_s
        self.platoon_ids = tuple(platoon_ids)
        self.vtype_file: Path | None = None
        """The additional file defining the followers' baseline vType (written at
        :meth:`start` into a temporary folder removed at :meth:`cleanup`), or ``None`` without
        ``follower_model``."""
        self._vtype_dir: tempfile.TemporaryDirectory[str] | None = None
        self._traffic: bool | None = None
        self._started = False

    @property
    def follower_vtype_id(self) -> str:
        """The followers' vType: ``perl_<model>`` with ``follower_model``, else ``vtype``."""
        model = self.run.follower_model
        return self.sumo.vtype if model is None else baselines.vtype_id(model)

    @property
    def baseline_vtype_id(self) -> str | None:
        """The vType the followers are switched to once placed: ``perl_<model>`` with
        ``follower_model``, else ``None`` (they keep ``vtype``)."""
        return None if self.run.follower_model is None else self.follower_vtype_id

    def sumo_args(self) -> list[str]:
        """SUMO's command line (without the binary); an option in ``extra_args`` replaces ours."""
        return sumo_args(
            self.sumocfg,
            self.dt_s,
            self.run,
            self.fcd_path,
            self.vtype_file,
            self.fcd_vehicles,
        )

    @property
    def fcd_vehicles(self) -> list[str] | None:
        """The vehicles the FCD output holds: with ``fcd: platoon`` the platoon's ids when known
        before SUMO starts (inserted, or taken over by ``followers``); ``None`` (every vehicle)
        with ``fcd: all`` or followers found by ``follower_prefix`` / ``follower_vtype``."""
        sumo = self.sumo
        if sumo.fcd == "all" or (sumo.leader and not sumo.followers):
            return None
        return list(self.platoon_ids)

    @property
    def fcd_path(self) -> Path | None:
        """The FCD file SUMO writes (with ``.gz`` when gzipped), or ``None``."""
        fcd = self.run.fcd_output
        gzip = self.sumo.fcd_gzip if self.run.fcd_gzip is None else self.run.fcd_gzip
        if fcd is None or not gzip or str(fcd).endswith((".gz", ".parquet")):
            return fcd
        return Path(f"{fcd}.gz")

    def start(self, backend: SumoBackend) -> None:
        """Write the baseline's vType file (if any) and start SUMO on ``backend``."""
        self._write_follower_vtype()
        self._started = True
        backend.start(self.sumo_args())

    def cleanup(self) -> None:
        """Remove the baseline's vType file and write perl-sumo's notes at the head of SUMO's
        log (``SumoRun.log_notes``; SUMO closed first); safe to call more than once."""
        if self._started:
            self._started = False
            add_log_notes(self.run.log_file, self.run.log_notes)
        if self._vtype_dir is not None:
            self._vtype_dir.cleanup()
            self._vtype_dir = None
            self.vtype_file = None

    def _write_follower_vtype(self) -> None:
        """Write the additional file with the followers' baseline vType (``follower_model``):
        a copy of ``vtype``'s attributes from the configuration's additional and route files."""
        model = self.run.follower_model
        if model is None:
            return
        base = find_vtype(read_sumocfg(self.sumocfg), self.sumo.vtype) or {}
        text = baselines.vtype_xml(
            self.follower_vtype_id, base, model, dict(self.run.follower_model_params)
        )
        self._vtype_dir = tempfile.TemporaryDirectory(prefix="perl_sumo_vtype_")
        self.vtype_file = Path(self._vtype_dir.name) / f"{self.follower_vtype_id}.add.xml"
        self.vtype_file.write_text(text)

    @property
    def has_traffic(self) -> bool:
        """Whether other vehicles can cut in (so the MPC needs its cut-in rows): a take-over,
        or additional or route files of the configuration (read by
        :mod:`perl_sumo.sim.sumo.files`: any option spelling, gzipped files) that put vehicles,
        flows, trips, persons or containers on the road; ``True`` if a file cannot be read
        (better an unneeded constraint row than a missed cut-in); or traffic lights in the
        network or additional files (a stop line is a row like a cut-in)."""
        if self._traffic is None:
            try:
                files = read_sumocfg(self.sumocfg)
                traffic = defines_traffic(files) or defines_signals(files)
            except ConfigError:
                traffic = True
            self._traffic = bool(self.sumo.leader) or traffic
        return self._traffic
