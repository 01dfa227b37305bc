"""The only module that imports libsumo/traci: start, step and close one SUMO simulation.

:class:`SumoBackend` is a thin handle on one running simulation. ``api`` is the TraCI-style API
object (the ``libsumo`` module by default; a ``traci`` connection when ``gui=True``, which runs
``sumo-gui``), so callers write ``backend.api.vehicle.setSpeed(...)`` for either. Both libraries
are imported lazily in :meth:`SumoBackend.start`, so ``import perl_sumo`` does not need them.

libsumo holds at most one simulation per process, and a second ``libsumo.start`` while one runs
is silently accepted by SUMO 1.28 (it does not raise), so this module keeps track of the open
libsumo simulation and refuses to start another until it is closed.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from perl_sumo.errors import PlantError

_libsumo_owner: SumoBackend | None = None
"""The backend whose libsumo simulation is open in this process, if any."""
_labels = itertools.count()


class SumoBackend:
    """One SUMO simulation: ``start(args)``, ``step()`` as often as needed, ``close()``.

    Parameters
    ----------
    gui
        Run ``sumo-gui`` through a TraCI socket instead of libsumo in-process.
    """

    def __init__(self, gui: bool = False):
        self.gui = gui
        self.api: Any = None
        """``libsumo`` or a ``traci`` connection; ``None`` while no simulation is open."""
        self.errors: tuple[type[BaseException], ...] = ()
        """The exception classes the API raises for a refused command."""
        self.tc: Any = None
        """The TraCI constants module (variable ids such as ``tc.VAR_SPEED``)."""

    @property
    def running(self) -> bool:
        """Whether this backend has an open simulation."""
        return self.api is not None

    def binary(self) -> str:
        """Path of the ``sumo`` (or ``sumo-gui``) executable."""
        import sumolib

        return sumolib.checkBinary("sumo-gui" if self.gui else "sumo")

    def start(self, args: Sequence[str]) -> None:
        """Start SUMO with the command-line ``args`` (without the binary).

        Raises
        ------
        PlantError
            SUMO refused to start (bad configuration, unknown option), or another libsumo
            simulation is still open in this process.
        """
        global _libsumo_owner
        if self.running:
            raise PlantError("this SUMO backend is already running; close() it first")
        cmd = [self.binary(), *args]
        if self.gui:
            import traci

            label = f"perl_sumo_{next(_labels)}"
            try:
                traci.start(cmd, label=label)
            except (traci.TraCIException, traci.FatalTraCIError, OSError) as exc:
                raise PlantError(f"sumo-gui did not start: {_one_line(exc)}") from None
            self.api = traci.getConnection(label)
            self.errors = (traci.TraCIException, traci.FatalTraCIError)
            self.tc = traci.constants
            return
        if _libsumo_owner is not None:
            raise PlantError(
                "another libsumo simulation is still open in this process "
                "(libsumo allows one); close() the previous SUMO plant first"
            )
        import libsumo

        with tempfile.TemporaryFile() as said:
            try:
                with _stderr_into(said):  # SUMO's own message, for the record
                    libsumo.start(cmd)
            except libsumo.TraCIException as exc:
                if libsumo.isLoaded():
                    libsumo.close()
                words = _sumo_said(said)
                raise PlantError(f"SUMO did not start: {words or _one_line(exc)}") from None
            _replay(said)  # what SUMO said on a good start (a warning) stays on stderr
        self.api = libsumo
        self.errors = (libsumo.TraCIException,)
        self.tc = libsumo.constants
        _libsumo_owner = self

    def subscribe_vehicle(
        self, vid: str, var_ids: Sequence[int], leader_dist: float | None = None
    ) -> None:
        """Subscribe to ``var_ids`` of vehicle ``vid`` (replacing its earlier subscription).

        With ``leader_dist``, ``var_ids`` holds ``VAR_LEADER`` and this is its look-ahead [m]
        (libsumo takes the number, TraCI a typed ``("d", value)`` pair).
        """
        params = {}
        if leader_dist is not None:
            value = float(leader_dist)
            params = {self.tc.VAR_LEADER: ("d", value) if self.gui else value}
        never = self.tc.INVALID_DOUBLE_VALUE  # begin/end: the whole simulation
        self.api.vehicle.subscribe(vid, list(var_ids), never, never, params)

    def step(self) -> None:
        """Advance the simulation by one step length."""
        self.api.simulationStep()

    def close(self) -> None:
        """Close the simulation (and the GUI); safe to call more than once."""
        global _libsumo_owner
        api, self.api = self.api, None
        if api is None:
            return
        try:
            api.close()
        except self.errors:
            pass  # already gone (e.g. the GUI window was closed by hand)
        finally:
            if _libsumo_owner is self:
                _libsumo_owner = None


@contextlib.contextmanager
def _stderr_into(file: IO[bytes]) -> Iterator[None]:
    """Send this process's standard error (file descriptor 2, where SUMO writes) to ``file``
    while the block runs."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        os.dup2(file.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _sumo_said(file: IO[bytes]) -> str:
    """SUMO's error lines in ``file`` on one line (``Error: ...; Error: ...``), without its
    closing ``Quitting (on error).``."""
    file.seek(0)
    lines = file.read().decode(errors="replace").splitlines()
    keep = [" ".join(ln.split()) for ln in lines if ln.strip() and "Quitting" not in ln]
    return "; ".join(keep)


def _replay(file: IO[bytes]) -> None:
    file.seek(0)
    text = file.read().decode(errors="replace")
    if text:
        sys.stderr.write(text)
        sys.stderr.flush()


def libsumo_as_traci() -> None:
    """Make ``import traci`` give libsumo in this process (for SUMO's Python tools, such as
    simpla, that drive ``traci``): the start of a process of its own, before anything imports
    ``traci`` or libsumo (importing libsumo imports ``traci.step``, i.e. the ``traci`` package,
    which then copies a half-imported libsumo)."""
    os.environ["LIBSUMO_AS_TRACI"] = "quiet"
    import traci  # noqa: F401


def traci_as_libsumo() -> Any:
    """The ``traci`` module, libsumo after :func:`libsumo_as_traci`, with SUMO's ``tools``
    importable; PlantError if this process imported the socket TraCI as ``traci``."""
    import sumo  # type: ignore[import-untyped]  # SUMO_HOME (SUMO's tools exit without it)

    tools = str(Path(sumo.SUMO_HOME) / "tools")
    if tools not in sys.path:
        sys.path.append(tools)
    import libsumo
    import traci

    if getattr(traci, "vehicle", None) is not libsumo.vehicle:
        raise PlantError(
            "simpla needs traci as libsumo, but this process imported the socket TraCI "
            "(run it through run_isolated)"
        )
    return traci


def _one_line(exc: BaseException) -> str:
    """The exception's message on one line."""
    text = " ".join(str(exc).split())
    if text == "Process Error":  # libsumo's message when option parsing failed
        text += " (SUMO's own message is on stderr)"
    return text or type(exc).__name__
