"""Command line: ``perl-sumo paper`` (Table 1 and figures), ``perl-sumo run`` (one run, in SUMO
or on the point-mass plant), ``perl-sumo batch`` (an experiment matrix, resumable, locally or on
dask) and ``perl-sumo report`` (tables and figures re-read from saved runs). Every run is
written the same way: a folder with ``record.json``, ``steps.parquet`` and, in SUMO, SUMO's FCD
and collision output. Errors print one line, no traceback."""

from __future__ import annotations

import argparse
import errno
import logging
import signal
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import perl_sumo
from perl_sumo.errors import ConfigError, PerlSumoError, clip
from perl_sumo.records import status as st
from perl_sumo.scenario.controllers import MODELS

if TYPE_CHECKING:
    from perl_sumo.scenario.schema import Config

# The subcommands import their modules inside their functions, for start-up time: pandas,
# scipy, osqp and matplotlib are not needed for `perl-sumo --help` or a bad option.

BUG_HINT = "this is a bug in perl-sumo: please report it with the traceback above"


def _check_seed(seed: int, option: str = "--seed") -> None:
    if seed < 0:
        raise ConfigError(f"{option} {seed}: a seed must be >= 0")


SUMO_PATH_SEPARATORS = ",:"
"""Characters SUMO reads in an output option's value as a list separator (``,``) or a
``host:port`` socket (``:``): an output folder whose path holds one is refused."""


def _check_out(out: Path | None) -> None:
    if out is None:
        return
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: is a file, not a folder")
    bad = sorted({c for c in str(out.absolute()) if c in SUMO_PATH_SEPARATORS})
    if bad:
        raise ConfigError(
            f"--out {out}: its path holds {' and '.join(repr(c) for c in bad)}, which SUMO "
            "reads in an output file's name as a list separator (',') or host:port (':'); "
            "choose a folder without them"
        )


def _overridden(cfg: Config, scenarios: Iterable[str], args: argparse.Namespace) -> Config:
    """``cfg`` with the command's ``--set KEY=VALUE`` applied to ``scenarios``
    (:mod:`perl_sumo.scenario.overrides`)."""
    from perl_sumo.scenario.overrides import apply, parse_sets

    return apply(cfg, scenarios, parse_sets(args.set))


def _add_set(sub: argparse.ArgumentParser, which: str) -> None:
    sub.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help=f"override a key of {which} as the YAML file would set it, dotted for nested "
        "keys, the value read as YAML; repeatable (e.g. --set duration_s=60 "
        "--set sumo.fcd=all --set mpc.horizon=20)",
    )


def _paper(args: argparse.Namespace) -> int:
    _check_out(args.out)
    for seed in args.seeds:
        _check_seed(seed, "--seeds")
    if len(set(args.seeds)) != len(args.seeds):
        raise ConfigError(f"--seeds {' '.join(map(str, args.seeds))}: a seed is listed twice")
    from perl_sumo.experiments.paper import run_paper  # heavy: for start-up time
    from perl_sumo.scenario.loader import load_config

    if args.config is not None and args.config_option is not None:
        raise ConfigError("paper: give the experiment file once (positionally; --config is old)")
    cfg = load_config(args.config or args.config_option or Path("scenarios.yaml"))
    cfg = _overridden(cfg, cfg.paper.scenarios if cfg.paper is not None else (), args)
    t0 = time.perf_counter()
    runs = run_paper(
        cfg, args.out, args.seeds, progress=lambda msg: print(msg, flush=True), plant=args.plant
    )
    print(
        f"wrote {args.out}/table1.md, table1.csv, runs.csv, fig4_time_space.png, "
        f"fig5_velocity_error.png and {len(runs)} runs in {args.out}/runs/ "
        f"in {time.perf_counter() - t0:.1f} s; {st.counts_line(runs['status'])}"
    )
    code = st.exit_code(runs["status"])
    if code:
        print(
            f"perl-sumo: error: not every run ended ok ({st.counts_line(runs['status'])}); "
            f"see {args.out}/runs.csv",
            file=sys.stderr,
        )
    return code


def _run(args: argparse.Namespace) -> int:
    _check_seed(args.seed)
    from perl_sumo.experiments.single import run_one  # heavy: for start-up time
    from perl_sumo.scenario.loader import load_config

    cfg = _overridden(load_config(args.config), [args.scenario], args)
    _check_out(args.out)
    record = run_one(
        cfg,
        args.scenario,
        args.controller,
        args.error,
        args.seed,
        args.out,
        plant=args.plant,
        gui=args.gui,
    )
    m = record["metrics"]
    numbers = (
        f": CAE_p {m['CAE_p']:.1f} m, CAE_v {m['CAE_v']:.1f} m/s, "
        f"min spacing {m['min_spacing_m']:.2f} m, solver failures {m['solver_failures']}"
        if "CAE_p" in m
        else ""
    )
    if "platoons_formed" in m:  # CAV traffic
        numbers = (
            f": {m['cavs']:.0f} CAVs, {m['platoons_formed']:.0f} platoons formed, "
            f"{m['collisions']:.0f} collisions in SUMO, {m['near_miss_steps']:.0f} near-miss steps"
        )
    if record["status"] == st.OK and record.get("message"):  # ended before its duration
        numbers += f" ({clip(record['message'], 120)})"
    print(f"{clip(record['status'], 200)}{numbers}; wrote {args.out}/record.json and its run")
    return st.exit_code([record["status"]])


def _batch(args: argparse.Namespace) -> int:
    if args.jobs < 1:
        raise ConfigError(f"--jobs {args.jobs}: must be >= 1")
    _check_out(args.out)
    from perl_sumo.experiments.batch import run_batch  # heavy: start-up time
    from perl_sumo.experiments.summary import closing_line
    from perl_sumo.scenario.loader import load_config

    cfg = load_config(args.config)
    name = args.experiment
    if name is None:
        if len(cfg.experiments) != 1:
            raise ConfigError(
                f"{args.config}: name the experiment with --experiment "
                f"(defined: {', '.join(cfg.experiments) or 'none'})"
            )
        name = next(iter(cfg.experiments))
    from perl_sumo.scenario.overrides import experiment, with_seeds

    if args.seeds is not None:
        for seed in args.seeds:
            _check_seed(seed, "--seeds")
    cfg = with_seeds(cfg, name, args.seeds)
    cfg = _overridden(cfg, experiment(cfg, name).scenarios, args)
    out = args.out or Path("results") / name
    _check_out(out)
    summary = run_batch(
        cfg,
        name,
        out,
        jobs=args.jobs,
        retry_failed=args.retry_failed,
        executor=args.executor,
        scheduler=args.scheduler,
    )
    print(f"{closing_line(summary)}; wrote {out}/summary.csv, summary.md and runs/")
    return st.exit_code(summary["status"] if len(summary) else [])


def _report(args: argparse.Namespace) -> int:
    from perl_sumo.analysis.report import report_main  # heavy (pandas, matplotlib): start-up

    return report_main(args.dir)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="perl-sumo", description=__doc__, epilog=st.EXIT_CODES_HELP)
    p.add_argument("--version", action="version", version=f"perl-sumo {perl_sumo.__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    paper = sub.add_parser(
        "paper", help="reproduce the paper's Table 1 and Figures 4-5", epilog=st.EXIT_CODES_HELP
    )
    paper.add_argument(
        "config",
        type=Path,
        nargs="?",
        default=None,
        help="experiment file, as for run and batch (default: ./scenarios.yaml)",
    )
    paper.add_argument(
        "--config",
        dest="config_option",
        type=Path,
        default=None,
        help="deprecated alias of the positional experiment file (kept working)",
    )
    paper.add_argument("--out", type=Path, required=True, help="output directory")
    paper.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=[0],
        metavar="SEED",
        help="seeds to run; mean and std are reported over them (default: 0)",
    )
    paper.add_argument(
        "--plant",
        choices=("pointmass", "sumo"),
        default="pointmass",
        help="pointmass (the paper's setting, default) or sumo (the scenarios' SUMO networks)",
    )
    _add_set(paper, "every paper scenario")
    paper.set_defaults(func=_paper)
    one = sub.add_parser(
        "run", help="one scenario x controller x error x seed", epilog=st.EXIT_CODES_HELP
    )
    one.add_argument("config", type=Path, help="experiment file, e.g. scenarios.yaml")
    one.add_argument("--scenario", required=True, help="a scenario of the file")
    one.add_argument(
        "--controller",
        default="mpc+q",
        help="mpc, mpc+q (fuzzy Q-learning residual), mpc+nn (MLP residual), mpc+oracle (the "
        "ceiling, not a controller: it knows the injected error) or sumo:<model>[:native] "
        "(SUMO's car-following, e.g. sumo:idm, sumo:krauss:native; models: "
        + ", ".join(sorted(MODELS))
        + ") (default: mpc+q)",
    )
    one.add_argument(
        "--error",
        default="affine",
        help="error preset: none, affine (0.1 + 1.1 u), quadratic (0.1 + u + 0.01 u^2), both "
        "with noise std 0.3 m/s, or one defined under errors: in the file (default: affine)",
    )
    one.add_argument("--seed", type=int, default=0, help="the run's seed (default: 0)")
    one.add_argument(
        "--out",
        type=Path,
        required=True,
        help="the run's folder (record.json, steps.parquet, SUMO output)",
    )
    one.add_argument(
        "--plant",
        choices=("sumo", "pointmass"),
        default=None,
        help="default: sumo when the scenario has a sumo block, else pointmass",
    )
    one.add_argument("--gui", action="store_true", help="watch the run in sumo-gui (TraCI)")
    _add_set(one, "the scenario")
    one.set_defaults(func=_run)
    bat = sub.add_parser(
        "batch",
        help="an experiment matrix, resumable, worker processes reused",
        epilog=st.EXIT_CODES_HELP,
    )
    bat.add_argument("config", type=Path, help="experiment file, e.g. scenarios.yaml")
    bat.add_argument("--experiment", default=None, help="experiment name (default: the only one)")
    bat.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="parallel processes, or the local dask cluster's workers (default: 1)",
    )
    bat.add_argument("--out", type=Path, default=None, help="default: results/<experiment>")
    bat.add_argument("--retry-failed", action="store_true", help="rerun only the failed runs")
    bat.add_argument(
        "--executor",
        choices=("local", "dask"),
        default="local",
        help="local: --jobs worker processes on this machine, reused (default); dask: "
        "dask.distributed workers (pip install 'perl-sumo[dask]')",
    )
    bat.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="with --executor dask: the scheduler to use, e.g. tcp://host:8786 "
        "(default: a local cluster of --jobs single-threaded workers)",
    )
    bat.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        metavar="SEED",
        help="run the experiment for these seeds instead of its own",
    )
    _add_set(bat, "every scenario of the experiment")
    bat.set_defaults(func=_batch)
    rep = sub.add_parser(
        "report",
        help="re-read a batch's saved runs; tables and figures",
        epilog="exit codes: 0 report written; 2 no readable run in DIR, or an output that "
        "cannot be written",
    )
    rep.add_argument(
        "dir", type=Path, help="a batch or paper output folder, or one run's (run --out)"
    )
    rep.set_defaults(func=_report)
    return p


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM stops a batch exactly as Ctrl-C does


def _os_error(exc: OSError) -> str:
    """An operating-system error on one line, naming the file."""
    where = f"{exc.filename}: " if exc.filename else ""
    if exc.errno == errno.EFBIG:
        return f"{where}file too large (a file-size limit, ulimit -f, stopped the write)"
    return f"{where}{exc.strerror or exc}"


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code (see :data:`st.EXIT_CODES_HELP`)."""
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # A file-size limit makes the write raise EFBIG (one line) instead of killing the process.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    old_term = signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.func(args)
    except PerlSumoError as exc:
        print(f"perl-sumo: error: {clip(str(exc), 400)}", file=sys.stderr)
        return st.EXIT_BAD_INPUT
    except OSError as exc:  # files, permissions, a full disk, a file-size limit
        print(f"perl-sumo: error: {clip(_os_error(exc), 400)}", file=sys.stderr)
        return st.EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(
            "perl-sumo: interrupted; finished runs are on disk, rerun the command to resume",
            file=sys.stderr,
        )
        return st.EXIT_INTERRUPTED
    except Exception:
        import traceback  # a real bug: the traceback, then how to report it

        traceback.print_exc()
        print(f"perl-sumo: error: {BUG_HINT}", file=sys.stderr)
        return st.EXIT_FAILED
    finally:
        signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())
