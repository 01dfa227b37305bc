"""The ``dask`` executor of ``perl-sumo batch``: the runs on a dask.distributed cluster.

Each run is one task, :func:`run_on_worker`: the worker runs the spec
(:func:`perl_sumo.experiments.execute.run_into`, the local executor's own run code) in a
temporary folder of its own and returns the record and the run's files as bytes. This
process, the client, writes them into ``runs/.<id>.partial`` and renames that to
``runs/<id>``, exactly as the local executor leaves a run: the client is the only writer of
the output folder, so workers need not share its filesystem, and resuming and
``--retry-failed`` behave the same. A worker that dies (``KilledWorker``, after dask has
tried the run on other workers) or a lost result gives a ``failed`` record, as with the local
executor.

Workers need the same perl-sumo install (and SUMO) and the scenario files (the experiment file,
its ``.sumocfg`` and networks) at the same absolute paths: the experiment file's path is made
absolute here before the specs are sent.

libsumo holds one simulation per process and a worker process runs many runs in sequence, so
every worker must be single-threaded (``threads_per_worker=1`` for the local cluster,
``dask worker ... --nthreads 1`` on a real one). A lock makes the runs of one worker process run
one after another anyway; the SUMO plant is closed at the end of every run, failed or not.

dask is imported only here, and only for ``--executor dask``: the base install does not need it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import signal
import tempfile
import threading
import uuid
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import Any

from perl_sumo import io
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.execute import RunSpec, failed_record, run_into, write_run

log = logging.getLogger(__name__)

MISSING = "--executor dask needs dask.distributed: pip install 'perl-sumo[dask]'"
CONNECT_TIMEOUT_S = 10.0
"""How long to try to reach ``--scheduler`` before giving up with a one-line error."""
WORKER_WAIT_S = 60.0
"""How long to wait for the scheduler's first worker before giving up."""

_one_run_at_a_time = threading.Lock()
"""Held by a worker process while it runs a spec: libsumo holds one simulation per process."""


def require_distributed() -> Any:
    """The ``distributed`` module, or a :class:`ConfigError` saying how to install it."""
    try:
        import distributed  # a heavy optional dependency: imported only for --executor dask
    except ImportError:
        raise ConfigError(MISSING) from None
    return distributed


def run_on_worker(spec: RunSpec) -> tuple[dict, dict[str, bytes]]:
    """Run ``spec`` in a temporary folder on this worker; return its record and its files
    (path relative to the run's folder -> content). A failure inside the run is in the record,
    as with the local executor."""
    with _one_run_at_a_time, tempfile.TemporaryDirectory(prefix="perl_sumo_run_") as tmp:
        folder = Path(tmp)
        record = run_into(spec, folder)
        files = {
            p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*"))
            if p.is_file()
        }
    return record, files


def run_dask(
    todo: list[RunSpec], runs_dir: Path, jobs: int, scheduler: str | None
) -> Generator[tuple[RunSpec, dict], None, None]:
    """Run ``todo`` on the cluster at ``scheduler``, or on a local cluster of ``jobs``
    single-threaded worker processes; write each run into ``runs_dir`` as it ends and yield
    its spec and record."""
    distributed = require_distributed()
    quiet = logging.getLogger("distributed")  # its INFO lines would bury the progress bar
    if quiet.getEffectiveLevel() < logging.WARNING:
        quiet.setLevel(logging.WARNING)
    with _client(distributed, jobs, scheduler) as client, _quiet_when_stopped(quiet):
        futures = {}
        for spec in todo:
            sent = dataclasses.replace(spec, config_path=str(Path(spec.config_path).resolve()))
            # A fresh key per submission (dask never hands back a cached result), named after
            # the run so the dashboard and dask's errors say which run it is.
            key = f"perl-sumo-run-{spec.run_id}-{uuid.uuid4().hex[:8]}"
            futures[client.submit(run_on_worker, sent, key=key, pure=False)] = spec
        for fut in distributed.as_completed(futures):
            spec = futures.pop(fut)
            try:
                record, files = fut.result()
            except distributed.KilledWorker as exc:
                record = failed_record(runs_dir, spec, exc)
            except Exception as exc:  # lost result, cancelled task, scheduler gone
                if io.no_room(exc):  # a file-size limit, a full disk: the batch stops (exit 2)
                    raise
                record = failed_record(runs_dir, spec, exc, why=f"on dask: {type(exc).__name__}")
            else:
                write_run(runs_dir, spec, files)
            fut.release()  # frees the run's bytes on the cluster
            yield spec, record


@contextlib.contextmanager
def _client(distributed: Any, jobs: int, scheduler: str | None) -> Iterator[Any]:
    """A client of ``scheduler``, or of a local cluster started (and closed) here."""
    if scheduler is None:
        import dask  # the optional dependency, as in require_distributed

        # One thread per worker process: libsumo holds one simulation per process. A run whose
        # worker dies fails at once, as with the local executor (dask's default would retry it
        # on 3 more workers, and a run that crashes SUMO would take them all down).
        with (
            dask.config.set({"distributed.scheduler.allowed-failures": 0}),
            _quiet_workers(),
        ):
            cluster = distributed.LocalCluster(
                n_workers=max(1, jobs), threads_per_worker=1, processes=True
            )
        with cluster, distributed.Client(cluster) as client:
            yield client
        return
    try:
        client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except Exception as exc:  # OSError/TimeoutError (unreachable), ValueError (bad address)
        raise ConfigError(
            f"--scheduler {scheduler}: no dask scheduler reachable ({_one_line(exc)})"
        ) from None
    with client:
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except (TimeoutError, distributed.TimeoutError):
            raise ConfigError(
                f"--scheduler {scheduler}: no dask worker joined within "
                f"{WORKER_WAIT_S:.0f} s (start them with: dask worker "
                f"{scheduler} --nthreads 1)"
            ) from None
        threaded = {w: n for w, n in client.nthreads().items() if n > 1}
        if threaded:
            log.warning(
                "dask workers %s have more than one thread; each runs one perl-sumo "
                "run at a time (libsumo holds one simulation per process), so start "
                "them with --nthreads 1",
                ", ".join(sorted(threaded)),
            )
        yield client


WORKER_LOGGING = {"DASK_LOGGING__DISTRIBUTED": "critical"}
"""The local cluster's workers log only critical errors: a run that fails is in its record
(``failed``), and what they say while the cluster closes under them (Ctrl-C) is noise."""


@contextlib.contextmanager
def _quiet_workers() -> Iterator[None]:
    """Start the local cluster's processes with SIGINT ignored (they inherit it, and neither
    Python nor asyncio then installs a handler) and :data:`WORKER_LOGGING`: a terminal's Ctrl-C
    reaches the whole process group, and only this process must handle it (it closes the
    cluster), as the local executor's workers do. Restored right after."""
    added = {k: v for k, v in WORKER_LOGGING.items() if k not in os.environ}
    os.environ.update(added)
    main = threading.current_thread() is threading.main_thread()  # where handlers can change
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, old)
        for key in added:
            os.environ.pop(key, None)


@contextlib.contextmanager
def _quiet_when_stopped(log: logging.Logger) -> Iterator[None]:
    """When the batch stops early (Ctrl-C, an error), dask's warnings about the runs it
    cancels and the workers it kills are not the user's news: silenced while it closes."""
    try:
        yield
    except BaseException:
        log.setLevel(logging.CRITICAL)
        raise


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__
