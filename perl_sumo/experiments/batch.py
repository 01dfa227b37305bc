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

Two executors share :func:`run_into` (one run into a folder): ``local`` (default; a fresh
spawned process per run) and ``dask`` (:mod:`perl_sumo.experiments.dask_executor`; workers run in a
temporary folder of their own and send the files back, and this process writes them as above).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import hashlib
import itertools
import json
import multiprocessing
import os
import shutil
import sys
import time
import traceback
from collections.abc import Generator
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import pandas as pd

from perl_sumo import io
from perl_sumo.analysis.safety import extended_metrics
from perl_sumo.errors import ConfigError
from perl_sumo.scenario.loader import resolve_sweep
from perl_sumo.scenario.schema import Config, ErrorModel, Experiment, Scenario

RECORD = "record.json"


@dataclass(frozen=True)
class RunSpec:
    """One run of a batch, fully resolved."""

    experiment: str
    scenario: Scenario
    controller: str
    error_name: str
    error: ErrorModel
    seed: int
    plant: str
    params: tuple[tuple[str, float], ...]
    """The sweep values of this run (empty without a sweep)."""
    config_path: str
    baseline_params: tuple[tuple[str, str, float], ...] = ()
    """vType overrides for SUMO baselines (see ``Experiment.baseline_params``)."""

    @property
    def resolved(self) -> dict:
        """Everything that determines the run's numbers (what the hash covers)."""
        out = {
            "scenario": dataclasses.asdict(self.scenario),
            "controller": self.controller,
            "error": dataclasses.asdict(self.error),
            "seed": self.seed,
            "plant": self.plant,
        }
        if self.controller.startswith("sumo:"):
            out["baseline_params"] = [list(t) for t in self.baseline_params]
        return out

    @property
    def run_id(self) -> str:
        digest = hashlib.sha256(
            json.dumps(self.resolved, sort_keys=True, default=str).encode()
        ).hexdigest()[:10]
        label = "__".join(
            [
                self.scenario.name,
                self.error_name,
                self.controller.replace("+", "-").replace(":", "-"),
                f"seed{self.seed}",
            ]
        )
        return f"{label}__{digest}"


def expand(cfg: Config, name: str) -> list[RunSpec]:
    """The runs of experiment ``name``, in a stable order."""
    from perl_sumo.experiments.single import choose_plant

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


def _versions() -> dict[str, str]:
    out = {}
    for pkg in ("perl-sumo", "eclipse-sumo", "libsumo", "numpy", "osqp"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def run_into(spec: RunSpec, folder: Path) -> dict:
    """Run ``spec`` with its outputs in ``folder`` (which must exist); return the record.

    Writes ``steps.parquet``, SUMO's ``fcd.xml[.gz]`` and ``collisions.xml`` and, last,
    ``record.json``. An exception inside the run is recorded as ``failed`` (status and
    traceback), not raised. The SUMO plant is closed whatever happens, so that another run can
    start in the same process (a dask worker runs many runs in sequence). Shared by both
    executors: the local one runs it in ``runs/.<id>.partial``, a dask worker in a temporary
    folder of its own (:mod:`perl_sumo.experiments.dask_executor`).
    """
    from perl_sumo.experiments.runner import run
    from perl_sumo.experiments.single import plant_counts
    from perl_sumo.sim.sumo.setup import sumo_plant

    record = _base_record(spec)
    t0 = time.perf_counter()
    plant = None
    try:
        if spec.plant == "sumo":
            plant = sumo_plant(
                spec.scenario,
                Path(spec.config_path),
                folder / "run",
                spec.seed,
                controller=spec.controller,
                baseline_params=spec.baseline_params,
            )
        result = run(
            spec.scenario, spec.controller, spec.error, spec.seed, spec.error_name, plant=plant
        )
        io.atomic_write(
            folder / "steps.parquet", lambda tmp: result.steps.to_parquet(tmp, index=False)
        )
        record["status"] = result.status
        if plant is not None and getattr(plant.options, "follower_model", None):
            record["baseline_vtype"] = {
                "carFollowModel": plant.options.follower_model,
                **dict(plant.options.follower_model_params),
            }
        record["metrics"] = (
            result.metrics
            | extended_metrics(result.steps, spec.scenario.dt_s)
            | plant_counts(plant)
        )
    except Exception as exc:  # recorded, and the batch goes on
        record["status"] = f"failed: {type(exc).__name__}: {exc}".splitlines()[0]
        record["message"] = traceback.format_exc()
    finally:
        if plant is not None:  # runner.run closes it too; this covers a failure before that
            plant.close()
    record["wall_time_s"] = time.perf_counter() - t0
    record["peak_rss_mb"] = peak_rss_mb()
    for old, new in (
        ("run.fcd.xml", "fcd.xml"),
        ("run.fcd.xml.gz", "fcd.xml.gz"),
        ("run.collisions.xml", "collisions.xml"),
    ):
        if (folder / old).exists():
            (folder / old).rename(folder / new)
    io.write_text(folder / RECORD, json.dumps(record, indent=1, default=str))
    return record


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far [MiB] (``getrusage``'s ``ru_maxrss``);
    NaN where the ``resource`` module is missing (Windows)."""
    try:
        import resource
    except ImportError:
        return float("nan")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024**2 if sys.platform == "darwin" else peak / 1024  # bytes / KiB


def execute(spec: RunSpec, runs_dir: Path) -> dict:
    """Run ``spec`` into ``runs_dir/.<id>.partial`` and move it to ``runs_dir/<id>`` when done.

    Runs in a worker process of the local executor. Returns the record; an exception is
    recorded as ``failed``.
    """
    partial = _partial(runs_dir, spec)
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    record = run_into(spec, partial)
    _publish(runs_dir, spec, partial)
    return record


def _partial(runs_dir: Path, spec: RunSpec) -> Path:
    return runs_dir / f".{spec.run_id}.partial"


def _publish(runs_dir: Path, spec: RunSpec, partial: Path) -> None:
    """Replace ``runs_dir/<id>`` by the finished ``partial`` folder."""
    final = runs_dir / spec.run_id
    shutil.rmtree(final, ignore_errors=True)
    partial.rename(final)


def write_run(runs_dir: Path, spec: RunSpec, files: dict[str, bytes]) -> None:
    """Write a run's ``files`` (relative path -> content, ``record.json`` among them) into
    ``runs_dir/.<id>.partial`` and rename that to ``runs_dir/<id>``: what :func:`execute` leaves,
    for runs made elsewhere (a dask worker)."""
    partial = _partial(runs_dir, spec)
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    root = partial.resolve()
    for name, data in sorted(files.items(), key=lambda kv: kv[0] == RECORD):  # record last
        path = (partial / name).resolve()
        if root not in path.parents:
            raise ValueError(f"run {spec.run_id}: file '{name}' is outside the run's folder")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    _publish(runs_dir, spec, partial)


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
    from tqdm import tqdm

    if executor not in EXECUTORS:
        raise ConfigError(f"unknown executor '{executor}' (valid: {', '.join(EXECUTORS)})")
    if scheduler is not None and executor != "dask":
        raise ConfigError("--scheduler needs --executor dask")
    if executor == "dask":
        from perl_sumo.experiments.dask_executor import require_distributed

        require_distributed()  # a missing dask fails before anything is touched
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
        from perl_sumo.experiments.dask_executor import run_dask

        results = run_dask(todo, runs_dir, jobs, scheduler)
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
                rec = _failed_record(runs_dir, spec, exc)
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


def _base_record(spec: RunSpec) -> dict:
    return {
        "run_id": spec.run_id,
        "experiment": spec.experiment,
        "scenario": spec.scenario.name,
        "controller": spec.controller,
        "error": spec.error_name,
        "seed": spec.seed,
        "plant": spec.plant,
        "params": dict(spec.params),
        "config": spec.resolved,
        "versions": _versions(),
        "status": "failed",
        "message": "",
        "metrics": {},
        "wall_time_s": float("nan"),
        "peak_rss_mb": float("nan"),
    }


def _failed_record(
    runs_dir: Path, spec: RunSpec, exc: BaseException, why: str = "worker died"
) -> dict:
    """Record a run whose worker never returned (it died, or the result was lost)."""
    record = _base_record(spec) | {
        "status": f"failed: {why}: {exc}".splitlines()[0],
        "message": repr(exc),
    }
    final = runs_dir / spec.run_id
    final.mkdir(parents=True, exist_ok=True)
    io.write_text(final / RECORD, json.dumps(record, indent=1, default=str))
    shutil.rmtree(runs_dir / f".{spec.run_id}.partial", ignore_errors=True)
    return record


def summarize(runs_dir: Path, run_ids: list[str] | None = None) -> pd.DataFrame:
    """One row per recorded run (identity, params, status, metrics, wall time, peak memory of
    the process that ran it; NaN in records written before it was recorded)."""
    ids = (
        run_ids
        if run_ids is not None
        else sorted(p.name for p in runs_dir.iterdir() if (p / RECORD).exists())
    )
    rows = []
    for rid in ids:
        path = runs_dir / rid / RECORD
        if not path.exists():
            continue
        rec = json.loads(path.read_text())
        rows.append(
            {
                "run_id": rid,
                "experiment": rec["experiment"],
                "scenario": rec["scenario"],
                "controller": rec["controller"],
                "error": rec["error"],
                "seed": rec["seed"],
                "plant": rec["plant"],
                **{f"param:{k}": v for k, v in rec["params"].items()},
                "status": rec["status"],
                **rec["metrics"],
                "wall_time_s": rec["wall_time_s"],
                "peak_rss_mb": rec.get("peak_rss_mb", float("nan")),
            }
        )
    return pd.DataFrame(rows)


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
