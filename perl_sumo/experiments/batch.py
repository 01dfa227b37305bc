"""Batches: an experiment's matrix, each run in its own process, resumable and loss-free.

Each run is identified by a hash of its resolved configuration (scenario with the sweep applied,
controller, error model, seed, plant). It is run in a fresh process (libsumo allows one
simulation per process) inside ``runs/.<run_id>.partial/``, which is renamed to
``runs/<run_id>/`` only when the run has ended, so a failed or killed run never leaves a
half-written result and never touches another run. A rerun skips finished runs; a failed run is
recorded (``record.json`` with its error) and is rerun only with ``retry_failed``.

Per run: ``record.json`` (resolved config, seed, versions, status, wall time, peak memory,
metrics), ``steps.parquet`` (the step log) and, in SUMO, ``fcd.xml[.gz]`` and
``collisions.xml``. For the batch: ``summary.csv`` and ``summary.md``.

Two executors share :func:`perl_sumo.experiments.execute.run_into` (one run into a folder, the
executor of every command): ``local`` (default; a fresh spawned process per run) and ``dask``
(:mod:`perl_sumo.experiments.dask_executor`; workers run in a temporary folder of their own and
send the files back, and this process writes them as above).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import itertools
import json
import multiprocessing
import os
import shutil
from collections.abc import Generator
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from perl_sumo import io
from perl_sumo.errors import ConfigError
from perl_sumo.experiments import dask_executor
from perl_sumo.experiments.execute import (
    RECORD,
    RunSpec,
    choose_plant,
    execute,
    failed_record,
    summarize,
)
from perl_sumo.scenario.loader import resolve_sweep
from perl_sumo.scenario.schema import Config, Experiment


def expand(cfg: Config, name: str) -> list[RunSpec]:
    """The runs of experiment ``name``, in a stable order."""

    if name not in cfg.experiments:
        valid = ", ".join(cfg.experiments) or "none defined"
        raise ConfigError(f"{cfg.path}: unknown experiment '{name}' (valid: {valid})")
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


def _done(runs_dir: Path, spec: RunSpec, retry_failed: bool) -> bool:
    path = runs_dir / spec.run_id / RECORD
    if not path.exists():
        return False
    status = json.loads(path.read_text()).get("status", "")
    return not (retry_failed and status.startswith("failed"))


EXECUTORS = ("local", "dask")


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

    ``executor="local"`` runs ``jobs`` processes on this machine, a fresh one per run.
    ``executor="dask"`` runs on a dask.distributed cluster
    (:mod:`perl_sumo.experiments.dask_executor`): the one at ``scheduler``
    (``tcp://host:8786``), or a local cluster of ``jobs`` single-threaded worker processes.
    Either way this process alone writes ``out``, so resuming and ``retry_failed`` behave the
    same.
    """
    if executor not in EXECUTORS:
        raise ConfigError(f"unknown executor '{executor}' (valid: {', '.join(EXECUTORS)})")
    if scheduler is not None and executor != "dask":
        raise ConfigError("--scheduler needs --executor dask")
    if executor == "dask":
        dask_executor.require_distributed()  # a missing dask fails before anything is touched
    out = Path(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    for stale in runs_dir.glob(".*.partial"):  # left by a killed batch
        shutil.rmtree(stale, ignore_errors=True)
    specs = expand(cfg, experiment)
    todo = [s for s in specs if not _done(runs_dir, s, retry_failed)]
    bar = tqdm(total=len(todo), desc=experiment, unit="run", disable=not progress)
    results: Generator[tuple[RunSpec, dict], None, None]
    if not todo:
        results = (r for r in ())
    elif executor == "dask":
        results = dask_executor.run_dask(todo, runs_dir, jobs, scheduler)
    else:
        results = _run_local(todo, runs_dir, jobs)
    with contextlib.closing(results), bar:  # a failure or Ctrl-C shuts the workers
        for spec, rec in results:
            bar.set_postfix_str(f"{spec.controller} seed {spec.seed}: {rec['status'][:30]}")
            bar.update()
    summary = summarize(runs_dir, [s.run_id for s in specs])
    io.write_csv(out / "summary.csv", summary)
    io.write_text(out / "summary.md", summary_markdown(summary, experiment))
    return summary


def _run_local(
    todo: list[RunSpec], runs_dir: Path, jobs: int
) -> Generator[tuple[RunSpec, dict], None, None]:
    """The local executor: ``jobs`` spawned processes, a fresh one per run; yields each run's
    spec and record as it ends."""
    ctx = multiprocessing.get_context("spawn")
    with (
        _single_threaded_children(),
        cf.ProcessPoolExecutor(
            max_workers=max(1, jobs), mp_context=ctx, max_tasks_per_child=1
        ) as pool,
    ):
        futures = {pool.submit(execute, s, runs_dir): s for s in todo}
        for fut in cf.as_completed(futures):
            spec = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:  # the worker process itself died
                rec = failed_record(runs_dir, spec, exc)
            yield spec, rec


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


def summary_markdown(summary: pd.DataFrame, experiment: str) -> str:
    """The summary as a Markdown table (one row per run)."""
    cols = [
        c
        for c in (
            "scenario",
            "error",
            "controller",
            "seed",
            "status",
            "CAE_p",
            "CAE_v",
            "MAE_p",
            "MAE_v",
            "min_spacing_m",
            "collisions",
            "cutins",
            "solver_failures",
            "wall_time_s",
        )
        if c in summary.columns
    ]
    cols[4:4] = [c for c in summary.columns if c.startswith("param:")]
    lines = [
        f"# Batch `{experiment}`: {len(summary)} runs",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for _, r in summary.iterrows():
        cells = [f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]) for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
