"""Command line: ``perl-sumo paper`` (Table 1 and figures). Errors print one line, no traceback."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from perl_sumo.config import load_config
from perl_sumo.errors import PerlSumoError


def _paper(args: argparse.Namespace) -> int:
    from perl_sumo.paper import run_paper

    cfg = load_config(args.config)
    t0 = time.perf_counter()
    runs = run_paper(cfg, args.out, args.seeds, progress=lambda msg: print(msg, flush=True))
    failed = runs[runs["status"] != "ok"]
    print(f"wrote {args.out}/table1.md, table1.csv, runs.csv, fig4_time_space.png, "
          f"fig5_velocity_error.png and {len(runs) - len(failed)} step logs in "
          f"{time.perf_counter() - t0:.1f} s")
    if len(failed):
        print(f"perl-sumo: error: {len(failed)} run(s) did not finish; see {args.out}/runs.csv",
              file=sys.stderr)
        return 1
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="perl-sumo", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    paper = sub.add_parser("paper", help="reproduce the paper's Table 1 and Figures 4-5")
    paper.add_argument("--config", type=Path, default=Path("scenarios.yaml"),
                       help="experiment file (default: ./scenarios.yaml)")
    paper.add_argument("--out", type=Path, required=True, help="output directory")
    paper.add_argument("--seeds", type=int, nargs="+", default=[0], metavar="SEED",
                       help="seeds to run; mean and std are reported over them (default: 0)")
    paper.set_defaults(func=_paper)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except PerlSumoError as exc:
        print(f"perl-sumo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("perl-sumo: interrupted; finished runs are on disk", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
