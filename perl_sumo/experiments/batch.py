"""Batches: an experiment's matrix, each run in a worker process, resumable and loss-free.

Each run is identified by a hash of its resolved configuration (scenario with the sweep applied,
controller, error model, seed, plant); a matrix is deduplicated by that id, so two processes
never share a run folder. A worker process runs one run at a time (libsumo allows one
simulation per process) inside ``runs/.<run_id>.partial/``, which is renamed to
``runs/<run_id>/`` only when the run has ended, so a failed or killed run never leaves a
half-written result and never touches another run. A rerun skips complete runs
(:func:`perl_sumo.experiments.run_files.is_complete`) and redoes any other; a failed run is
recorded (``record.json`` with its error) and is rerun only with ``retry_failed``. The output
folder is locked while a batch writes it (:mod:`perl_sumo.experiments.lock`).

Per run: ``record.json`` (resolved config, seed, versions, status, wall time, peak memory,
metrics), ``steps.parquet`` (the step log) and, in SUMO, ``fcd.xml[.gz]`` and
``collisions.xml``. For the batch: ``summary.csv`` and ``summary.md``
(:mod:`perl_sumo.experiments.summary`).

Two executors share :func:`perl_sumo.experiments.execute.run_into` (one run into a folder, the
executor of every command): ``local`` (default; ``jobs`` spawned processes, reused) and ``dask``
(:mod:`perl_sumo.experiments.dask_executor`; workers run in a temporary folder of their own and
send the files back, and this process writes them as above).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import itertools
import multiprocessing
import os
import shutil
import signal
import threading
import time
from collections.abc import Generator
from pathlib import Path

import pandas as pd

from perl_sumo import io
from perl_sumo.errors import ConfigError, did_you_mean, show
from perl_sumo.experiments import dask_executor, lock
from perl_sumo.experiments.cav_run import (
    REFERENCE,
    SHARE,
    check_cav_spec,
    is_cav,
    is_reference_point,
    reference_scenario,
)
from perl_sumo.experiments.execute import (
    RunSpec,
    choose_plant,
    execute,
    failed_record,
    final_dir,
    reference_spec,
)
from perl_sumo.experiments.progress import progress as progress_bar
from perl_sumo.experiments.run_files import is_complete
from perl_sumo.experiments.summary import summarize, write_summary
from perl_sumo.records import status as st
from perl_sumo.records.files import read_record
from perl_sumo.records.schema import STATUS
from perl_sumo.scenario.loader import resolve_sweep
from perl_sumo.scenario.schema import ERROR_PRESETS, Config, Experiment, Scenario
from perl_sumo.sim.sumo.user_options import check_extra_args


def expand(cfg: Config, name: str) -> list[RunSpec]:
    """The runs of experiment ``name``, in a stable order."""

    if name not in cfg.experiments:
        raise ConfigError(
            f"{cfg.path}: unknown experiment {show(name)}{did_you_mean(name, cfg.experiments)}"
        )
    exp: Experiment = cfg.experiments[name]
    keys = [k for k, _ in exp.sweep]
    combos = list(itertools.product(*[v for _, v in exp.sweep])) or [()]
    specs = []
    for scen_name in exp.scenarios:
        base = cfg.scenario(scen_name)
        for combo in combos:
            scenario = base
            for key, value in zip(keys, combo, strict=True):
                scenario = resolve_sweep(
                    scenario, key, f"{cfg.path}: experiments.{name}.sweep", value
                )
            plant = choose_plant(scenario, exp.plant or None)
            params = tuple(zip(keys, combo, strict=True))
            if plant == "sumo" and scenario.sumo is not None:  # one line before any run
                where = f"{cfg.path}: scenarios.{scen_name}.sumo.extra_args"
                check_extra_args(scenario.sumo.extra_args, where)
            if is_cav(scenario):
                specs += _cav_specs(cfg, name, exp, scenario, plant, params)
                continue
            if "simpla" in exp.controllers:
                raise ConfigError(
                    f"{cfg.path}: experiments.{name}.controllers: simpla runs CAV traffic only; "
                    f"scenario {show(scen_name)} has no sumo.cavs"
                )
            if exp.reference_run:
                if plant != "sumo":
                    raise ConfigError(
                        f"{cfg.path}: experiments.{name}.reference_run: scenario "
                        f"{show(scen_name)} runs on the point-mass plant; the reference run "
                        "needs SUMO (a sumo block)"
                    )
                for seed in exp.seeds:
                    specs.append(reference_spec(name, scenario, seed, params, cfg.path))
            for err in exp.errors:
                for ctrl in exp.controllers:
                    for seed in exp.seeds:
                        specs.append(
                            RunSpec(
                                name,
                                scenario,
                                ctrl,
                                err,
                                cfg.error(err),
                                seed,
                                plant,
                                tuple(zip(keys, combo, strict=True)),
                                cfg.path,
                                exp.baseline_params,
                            )
                        )
    return specs


def _cav_specs(
    cfg: Config,
    name: str,
    exp: Experiment,
    scenario: Scenario,
    plant: str,
    params: tuple[tuple[str, float], ...],
) -> list[RunSpec]:
    """The runs of a CAV-traffic scenario (:mod:`perl_sumo.experiments.cav_run`), each checked
    (one line for what cannot run): its controllers x errors x seeds, except where it has no CAV
    at all (share 0, no CAV vTypes), which is the reference run, once per seed; with
    ``reference_run``, that reference run (share 0) for every sweep point (the same run, its
    id shared, run once)."""
    check_cav_spec(scenario, REFERENCE, ERROR_PRESETS["none"], plant, Path(cfg.path))
    for err in exp.errors:
        for ctrl in exp.controllers:
            check_cav_spec(scenario, ctrl, cfg.error(err), plant)
    specs = []
    if exp.reference_run or is_reference_point(scenario):
        ref = reference_scenario(scenario)
        ref_params = tuple((k, 0.0 if k == SHARE else v) for k, v in params)
        for seed in exp.seeds:
            specs.append(reference_spec(name, ref, seed, ref_params, cfg.path))
    if is_reference_point(scenario):
        return specs
    for err in exp.errors:
        for ctrl in exp.controllers:
            for seed in exp.seeds:
                specs.append(
                    RunSpec(
                        name, scenario, ctrl, err, cfg.error(err), seed, plant, params, cfg.path
                    )
                )
    return specs


def _done(runs_dir: Path, spec: RunSpec, retry_failed: bool) -> bool:
    """Whether ``spec`` has a complete run in ``runs_dir`` that need not be redone."""
    folder = final_dir(runs_dir, spec)
    if not is_complete(folder):
        return False  # missing, truncated record, lost or damaged output: redo it
    return not (retry_failed and st.kind(read_record(folder)[STATUS]) == st.FAILED)


def unique(specs: list[RunSpec]) -> list[RunSpec]:
    """``specs`` without repeats of a run id (first kept): two processes never share a run
    folder, whatever the matrix holds."""
    seen: dict[str, RunSpec] = {}
    for spec in specs:
        seen.setdefault(spec.run_id, spec)
    return list(seen.values())


EXECUTORS = ("local", "dask", "inline")


def run_batch(
    cfg: Config,
    experiment: str,
    out: Path,
    jobs: int = 1,
    retry_failed: bool = False,
    progress: bool = True,
    executor: str = "local",
    scheduler: str | None = None,
) -> pd.DataFrame:
    """Run every unfinished run of ``experiment`` into ``out``; write ``summary.csv`` and
    ``summary.md``; return the summary (one row per run of the matrix).

    ``executor="local"`` runs ``jobs`` worker processes on this machine, each running one run
    at a time and reused for the next. ``executor="dask"`` runs on a dask.distributed cluster
    (:mod:`perl_sumo.experiments.dask_executor`): the one at ``scheduler``
    (``tcp://host:8786``), or a local cluster of ``jobs`` single-threaded worker processes.
    ``executor="inline"`` runs them one after another in this process (``jobs`` unused): for a
    script without an ``if __name__ == "__main__":`` guard, which spawned workers would import
    and run again, and for a notebook; a run that crashes the interpreter ends the batch there.
    Either way this process alone writes ``out``, under the folder's lock
    (:mod:`perl_sumo.experiments.lock`), so resuming and ``retry_failed`` behave the same.

    A :class:`KeyboardInterrupt` (SIGINT; the CLI turns SIGTERM into one) cancels the queued
    runs, terminates the running ones, writes the summary of what finished and is raised again.
    """
    if executor not in EXECUTORS:
        raise ConfigError(f"unknown executor '{executor}' (valid: {', '.join(EXECUTORS)})")
    if scheduler is not None and executor != "dask":
        raise ConfigError("--scheduler needs --executor dask")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"--jobs {jobs}: must be a whole number >= 1")
    if executor == "dask":
        dask_executor.require_distributed()  # a missing dask fails before anything is touched
    specs = unique(expand(cfg, experiment))
    out = Path(out)
    with lock.holding(out):
        runs_dir = io.inside(out, "runs")
        runs_dir.mkdir(parents=True, exist_ok=True)
        for stale in runs_dir.glob(".*.partial"):  # left by a killed batch; we hold the lock
            shutil.rmtree(stale, ignore_errors=True)
        todo = [s for s in specs if not _done(runs_dir, s, retry_failed)]
        bar = progress_bar(len(todo), experiment, enabled=progress)
        results: Generator[tuple[RunSpec, dict], None, None]
        if not todo:
            nothing: tuple[tuple[RunSpec, dict], ...] = ()
            results = (r for r in nothing)
        elif executor == "dask":
            results = dask_executor.run_dask(todo, runs_dir, jobs, scheduler)
        elif executor == "inline":
            results = ((spec, execute(spec, runs_dir)) for spec in todo)
        else:
            results = _run_local(todo, runs_dir, jobs)
        try:
            with contextlib.closing(results), bar:  # a failure or Ctrl-C shuts the workers
                for spec, rec in results:
                    bar.set_postfix_str(f"{spec.controller} seed {spec.seed}: {rec['status'][:30]}")
                    bar.update()
        finally:  # interrupted or not: the summary of what finished
            summary = summarize(runs_dir, [s.run_id for s in specs])
            write_summary(out, summary, experiment)
    return summary


PARENT_POLL_S = 0.2
"""How often a local worker checks that its batch process is still there [s]."""

_parent_pid: int | None = None
"""In a local worker: the pid of the batch process that started it."""


def _worker_init(parent_pid: int) -> None:
    """A local worker ignores SIGINT (the batch process handles Ctrl-C and terminates it) and
    SIGXFSZ (a file-size limit raises in the write instead of killing the process), and exits
    at once when its batch process is gone (``kill -9`` of the parent alone): the output
    folder's lock went with it, so the worker must not publish a run unlocked."""
    global _parent_pid
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    _parent_pid = parent_pid
    threading.Thread(target=_exit_when_orphaned, daemon=True, name="perl-sumo-parent").start()


def _parent_alive() -> bool:
    return _parent_pid is None or os.getppid() == _parent_pid


def _exit_when_orphaned() -> None:
    while _parent_alive():
        time.sleep(PARENT_POLL_S)
    os._exit(st.EXIT_INTERRUPTED)  # mid-run: its .partial folder is removed by the next batch


def _execute(spec: RunSpec, runs_dir: Path) -> dict:
    """:func:`execute` in a local worker: a run finished after the batch process died is not
    published."""
    return execute(spec, runs_dir, publishing=_parent_alive)


def _run_local(
    todo: list[RunSpec], runs_dir: Path, jobs: int
) -> Generator[tuple[RunSpec, dict], None, None]:
    """The local executor: ``jobs`` spawned worker processes, each running one run at a time
    and reused for the next (imports paid once; :func:`execute` closes SUMO after every run
    and each run builds its state afresh); yields each run's spec and record as it ends.

    When the consumer stops early (Ctrl-C, an error), queued runs are cancelled and the
    workers terminated at once; their ``.partial`` folders are removed by the next batch.
    """
    ctx = multiprocessing.get_context("spawn")
    finished = False
    # Workers are spawned with SIGINT ignored, so a Ctrl-C during their start-up cannot print
    # a traceback from them; the parent's own handler is restored right after.
    old_sigint = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with _single_threaded_children():
            pool = cf.ProcessPoolExecutor(
                max_workers=min(jobs, len(todo)),
                mp_context=ctx,
                initializer=_worker_init,
                initargs=(os.getpid(),),
            )
            futures = {pool.submit(_execute, s, runs_dir): s for s in todo}
    finally:
        signal.signal(signal.SIGINT, old_sigint)
    try:
        for fut in cf.as_completed(futures):
            spec = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:  # the worker process itself died
                if io.no_room(exc):  # a file-size limit, a full disk: the batch stops (exit 2)
                    raise
                rec = failed_record(runs_dir, spec, exc)
            yield spec, rec
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:
            _stop(pool)


def _stop(pool: cf.ProcessPoolExecutor) -> None:
    """Terminate the workers now: the running runs end, and the pool marks every queued run
    broken (it is not run). Futures are not cancelled one by one: CPython 3.11's pool then
    fails on them in its own thread when it finds its workers gone."""
    workers = multiprocessing.active_children()  # this process starts no other children
    for proc in workers:
        proc.terminate()
    for proc in workers:
        proc.join(timeout=2.0)
        if proc.is_alive():
            proc.kill()
    pool.shutdown(wait=False, cancel_futures=False)


BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded_children() -> Generator[None, None, None]:
    """One BLAS thread in each worker (as dask's nanny does): a run's matrices are small, and
    ``jobs`` workers with a BLAS thread pool each would oversubscribe the cores. Variables the
    user set are kept; the parent's environment is restored afterwards."""
    added = [k for k in BLAS_THREADS if k not in os.environ]
    os.environ.update(dict.fromkeys(added, "1"))
    try:
        yield
    finally:
        for key in added:
            os.environ.pop(key, None)
