"""The paper's Table 1 experiment: four tests x controllers x seeds, with the table and figures.

Every run's step log is written as soon as the run ends, so a later failure loses nothing.
Gap (%) is computed per seed against M+Q of the same seed (the same noise), then averaged.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from perl_sumo import io
from perl_sumo.analysis.metrics import METRICS
from perl_sumo.errors import ConfigError, PerlSumoError
from perl_sumo.experiments.runner import run
from perl_sumo.scenario.controllers import LABELS
from perl_sumo.scenario.schema import Config

log = logging.getLogger(__name__)

#: Table 1 of the paper: (scenario, error) -> controller -> (CAE_p, CAE_v, MAE_p, MAE_v).
PAPER_TABLE1: dict[tuple[str, str], dict[str, tuple[float, float, float, float]]] = {
    ("paper-s1", "affine"): {
        "mpc": (475.5, 47.9, 1.129, 0.260),
        "mpc+nn": (68.7, 35.0, 0.421, 0.267),
        "mpc+q": (62.2, 32.9, 0.370, 0.254),
    },
    ("paper-s1", "quadratic"): {
        "mpc": (542.5, 53.9, 1.356, 0.301),
        "mpc+nn": (86.9, 47.9, 0.493, 0.300),
        "mpc+q": (79.2, 38.6, 0.417, 0.302),
    },
    ("paper-s2", "affine"): {
        "mpc": (1388.2, 288.0, 5.220, 1.132),
        "mpc+nn": (199.9, 63.3, 0.616, 0.391),
        "mpc+q": (161.0, 41.7, 0.493, 0.251),
    },
    ("paper-s2", "quadratic"): {
        "mpc": (1137.0, 201.1, 3.978, 0.884),
        "mpc+nn": (181.5, 57.4, 0.618, 0.327),
        "mpc+q": (157.0, 48.4, 0.552, 0.312),
    },
}
#: The paper's Gap rows, as printed (they differ from recomputing Gap from its rounded values).
PAPER_GAPS: dict[tuple[str, str], dict[str, tuple[float, float, float, float]]] = {
    ("paper-s1", "affine"): {
        "mpc": (86.92, 31.32, 68.83, 2.32),
        "mpc+nn": (9.44, 6.02, 11.92, 4.88),
    },
    ("paper-s1", "quadratic"): {
        "mpc": (85.40, 28.33, 69.26, -0.41),
        "mpc+nn": (8.88, 19.38, 15.44, -0.58),
    },
    ("paper-s2", "affine"): {
        "mpc": (88.41, 85.53, 90.55, 77.80),
        "mpc+nn": (19.46, 34.19, 19.96, 35.73),
    },
    ("paper-s2", "quadratic"): {
        "mpc": (86.19, 75.94, 86.11, 64.68),
        "mpc+nn": (13.51, 15.71, 10.63, 4.68),
    },
}
ROWS = ("CAE_p", "GapCAE_p", "CAE_v", "GapCAE_v", "MAE_p", "GapMAE_p", "MAE_v", "GapMAE_v")
REFERENCE = "mpc+q"


def run_name(scenario: str, error: str, controller: str, seed: int) -> str:
    """File stem of one run's outputs."""
    return f"{scenario}__{error}__{controller.replace('+', '-').replace(':', '-')}__seed{seed}"


def run_paper(
    cfg: Config,
    out: Path,
    seeds: Sequence[int],
    progress: Callable[[str], None] = log.info,
    plant: str = "pointmass",
) -> pd.DataFrame:
    """Run the paper matrix of ``cfg`` for ``seeds``; write logs, table and figures to ``out``.

    ``plant`` is ``pointmass`` (the paper's setting) or ``sumo`` (each scenario's SUMO network,
    with SUMO's FCD and collision output beside each step log). Returns the per-run metrics
    (one row per run). A run that raises is recorded with status ``failed: <message>`` and the
    others go on.
    """
    from perl_sumo.experiments.single import choose_plant
    from perl_sumo.sim.sumo.setup import sumo_plant

    out = Path(out)
    exp = cfg.paper
    if exp is None:
        raise ConfigError(f"{cfg.path}: no 'paper' section (the Table 1 matrix) in the file")
    records, logs = [], {}
    total = len(exp.scenarios) * len(exp.errors) * len(exp.controllers) * len(seeds)
    done = 0
    for scen in exp.scenarios:
        for err in exp.errors:
            for ctrl in exp.controllers:
                for seed in seeds:
                    done += 1
                    name = run_name(scen, err, ctrl, seed)
                    try:
                        scenario = cfg.scenario(scen)
                        the_plant = None
                        if choose_plant(scenario, plant) == "sumo":
                            the_plant = sumo_plant(
                                scenario, Path(cfg.path), out / "runs" / name, seed, controller=ctrl
                            )
                        result = run(scenario, ctrl, cfg.error(err), seed, err, plant=the_plant)
                    except PerlSumoError as exc:
                        records.append(
                            dict(
                                scenario=scen,
                                error=err,
                                controller=ctrl,
                                seed=seed,
                                status=f"failed: {exc}",
                            )
                        )
                        progress(f"[{done}/{total}] {name}: FAILED: {exc}")
                        continue
                    io.write_csv(out / "runs" / f"{name}.csv", result.steps)
                    logs[(scen, err, ctrl, seed)] = result.steps
                    records.append(
                        dict(
                            scenario=scen,
                            error=err,
                            controller=ctrl,
                            seed=seed,
                            status=result.status,
                            **result.metrics,
                        )
                    )
                    progress(
                        f"[{done}/{total}] {name}: CAE_p {result.metrics['CAE_p']:.1f} m, "
                        f"CAE_v {result.metrics['CAE_v']:.1f} m/s"
                    )
    runs = pd.DataFrame(records)
    io.write_csv(out / "runs.csv", runs)
    table = table1(runs)
    io.write_csv(out / "table1.csv", table)
    io.write_text(out / "table1.md", table1_markdown(table, runs, seeds))
    if logs:
        from perl_sumo.analysis import figures  # matplotlib only when figures are drawn

        figures.write_paper_figures(logs, exp, seeds[0], out)
    return runs


def table1(runs: pd.DataFrame) -> pd.DataFrame:
    """Tidy Table 1: one row per (scenario, error, controller, row) with mean, std, n_seeds and
    the paper's value (NaN where the paper has none). The statistics are those of
    :func:`perl_sumo.analysis.report.table1_any` with M+Q as the Gap reference."""
    from perl_sumo.analysis.report import table1_any  # the report module builds on this one

    table = table1_any(runs.assign(params="")).drop(columns=["params", "reference"])

    def paper_value(r: pd.Series) -> float:
        metric = r["row"].removeprefix("Gap")
        j = METRICS.index(metric)
        if r["row"].startswith("Gap"):
            if r["controller"] == REFERENCE and (r["scenario"], r["error"]) in PAPER_TABLE1:
                return 0.0
            values = PAPER_GAPS.get((r["scenario"], r["error"]), {}).get(r["controller"])
        else:
            values = PAPER_TABLE1.get((r["scenario"], r["error"]), {}).get(r["controller"])
        return values[j] if values else np.nan

    table["paper"] = table.apply(paper_value, axis=1) if len(table) else []
    return table


def _cell(mean: float, std: float, n: int, paper: float, is_gap: bool) -> str:
    fmt = "{:.2f}" if is_gap or abs(mean) < 10 else "{:.1f}"
    text = fmt.format(mean) + (f" ± {fmt.format(std)}" if n > 1 else "")
    if not np.isnan(paper):
        text += f" ({fmt.format(paper)})"
    return text


def table1_markdown(table: pd.DataFrame, runs: pd.DataFrame, seeds: Sequence[int]) -> str:
    """Table 1 laid out as in the paper, ours with the paper's value in parentheses."""
    tests = list(dict.fromkeys(zip(table["scenario"], table["error"], strict=True)))
    ctrls = list(dict.fromkeys(table["controller"]))
    idx = table.set_index(["scenario", "error", "controller", "row"])
    head = ["Test results"] + [f"{s} / {e}: {LABELS.get(c, c)}" for s, e in tests for c in ctrls]
    lines = [
        "# Table 1: ours vs the paper",
        "",
        f"Seeds: {', '.join(map(str, seeds))} (mean ± std over seeds where more than one). "
        "Each cell: ours (paper). Gap = (E - E_M+Q) / E x 100, per seed against M+Q. "
        "M+Oracle knows the injected error and is a ceiling, not a controller; the paper has "
        "no such column. Units: m (position), m/s (velocity).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in ROWS:
        cells = [row]
        for s, e in tests:
            for c in ctrls:
                if (s, e, c, row) in idx.index:
                    r = idx.loc[(s, e, c, row)]
                    cells.append(
                        _cell(
                            r["mean"],
                            r["std"],
                            int(r["n_seeds"]),
                            r["paper"],
                            row.startswith("Gap"),
                        )
                    )
                else:
                    cells.append("n/a")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", *headline(table), ""]
    failed = runs[runs["status"] != "ok"]
    for _, r in failed.iterrows():
        lines.append(f"- run {run_name(r.scenario, r.error, r.controller, r.seed)}: {r.status}")
    return "\n".join(lines) + "\n"


def headline(table: pd.DataFrame) -> list[str]:
    """The paper's claims, measured: ordering, mean reductions, share of the oracle gap closed."""
    m = table[~table["row"].str.startswith("Gap")].pivot_table(
        index=["scenario", "error"], columns=["controller", "row"], values="mean", sort=False
    )
    out = ["## Headline (measured)", ""]
    have = {c for c, _ in m.columns}
    if not {"mpc", "mpc+q"} <= have:
        return [*out, "(needs mpc and mpc+q)"]
    for metric in ("CAE_p", "CAE_v"):
        red = 100 * (1 - m[("mpc+q", metric)] / m[("mpc", metric)])
        out.append(
            f"- M+Q's {metric} is on average {red.mean():.2f}% below M's "
            f"(per test: {', '.join(f'{x:.1f}%' for x in red)}; paper: "
            f"{'86.73' if metric == 'CAE_p' else '55.28'}%)."
        )
        if "mpc+nn" in have:
            red_n = 100 * (1 - m[("mpc+q", metric)] / m[("mpc+nn", metric)])
            out.append(
                f"- M+Q's {metric} is on average {red_n.mean():.2f}% below M+N's "
                f"(per test: {', '.join(f'{x:.1f}%' for x in red_n)}; paper: "
                f"{'12.82' if metric == 'CAE_p' else '18.83'}%)."
            )
    if "mpc+nn" in have:
        order = (m[("mpc+q", "CAE_p")] < m[("mpc+nn", "CAE_p")]) & (
            m[("mpc+nn", "CAE_p")] < m[("mpc", "CAE_p")]
        )
        out.append(f"- M+Q < M+N < M in CAE_p in {int(order.sum())} of {len(order)} tests.")
    if "mpc+oracle" in have:
        closed = (
            100
            * (m[("mpc", "CAE_p")] - m[("mpc+q", "CAE_p")])
            / (m[("mpc", "CAE_p")] - m[("mpc+oracle", "CAE_p")])
        )
        out.append(
            f"- M+Q closes {closed.mean():.1f}% of the M-to-oracle CAE_p gap on average "
            f"(per test: {', '.join(f'{x:.1f}%' for x in closed)})."
        )
    return out
