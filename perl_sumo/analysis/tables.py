"""Table 1 in one place: its statistics for any matrix and its Markdown, for paper and report.

The statistics (:func:`table1_stats`): mean and sample std over seeds of Table 1's metrics, and
Gap per seed against a reference controller of the same seed, then averaged. Two layouts share
the cells (:func:`cell`): the paper's (:func:`paper_table1_markdown`, the paper's values in
parentheses and its headline claims measured) and the report's
(:func:`report_table1_markdown`, any matrix, swept parameters in the test names).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from perl_sumo.analysis.metrics import METRICS, gap
from perl_sumo.scenario.controllers import LABELS

ROWS = ("CAE_p", "GapCAE_p", "CAE_v", "GapCAE_v", "MAE_p", "GapMAE_p", "MAE_v", "GapMAE_v")
REFERENCE = "mpc+q"


BARE_WHOLE_BELOW = 1e9
"""A whole float below this magnitude is a Markdown cell without decimals (``12``, not
``12.0``); above it, 4 significant digits."""
TWO_DECIMALS_BELOW = 10.0
"""A Table 1 value below this magnitude has two decimals, one otherwise (Gap rows always two)."""

TEST = ("scenario", "error", "params")
"""What identifies a test: scenario, error and the label of its swept parameters."""


def controller_order(ctrl: str) -> tuple[int, int, str]:
    """Sort key: the PERL controllers in their paper order, then the others by name."""
    names = list(LABELS)
    return (0, names.index(ctrl), "") if ctrl in names else (1, 0, ctrl)


def md_value(value: Any) -> str:
    """A value as a Markdown table cell: 4 significant digits, a number of 10^4 or more without
    an exponent and without decimals (``225743``, beside ``13.45``; below 10^-4, as solve times,
    ``4.53e-05``), whole numbers bare, NaN empty."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float | np.floating):
        x = float(value)
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        if x.is_integer() and abs(x) < BARE_WHOLE_BELOW:
            return str(int(x))
        text = f"{x:.4g}"
        if "e" in text and 1.0 <= abs(x) < BARE_WHOLE_BELOW:
            return f"{x:.0f}"  # not 2.257e+05 beside 13.45
        return text
    return str(value).replace("|", "\\|").replace("\n", " ")


def md_table(frame: pd.DataFrame) -> list[str]:
    """``frame`` as the lines of a Markdown table."""
    lines = ["| " + " | ".join(map(str, frame.columns)) + " |", "|" + "---|" * len(frame.columns)]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(md_value(v) for v in row) + " |")
    return lines


def cell(mean: float, std: float, n: int, paper: float, is_gap: bool) -> str:
    """One Table 1 cell: ours (± std over seeds when more than one) and the paper's value in
    parentheses (when it has one); Gap rows and values below 10 with two decimals."""
    fmt = "{:.2f}" if is_gap or abs(mean) < TWO_DECIMALS_BELOW else "{:.1f}"
    text = fmt.format(mean) + (f" ± {fmt.format(std)}" if n > 1 else "")
    if not np.isnan(paper):
        text += f" ({fmt.format(paper)})"
    return text


def test_title(scenario: str, error: str, params: str = "") -> str:
    """How a test is named in tables and titles: ``scenario / error [params]``."""
    return f"{scenario} / {error}" + (f" [{params}]" if params else "")


def table1_stats(summary: pd.DataFrame) -> pd.DataFrame:
    """Tidy Table 1 of any matrix: one row per (test, controller, row) with mean, std, n_seeds.

    Mean and sample std over the ok seeds; Gap per seed against the reference of the same seed,
    then averaged. Tests are keyed by (scenario, error, params); the reference is M+Q where the
    test has it, otherwise the test's first controller. ``perl-sumo paper``'s Table 1 is this
    with ``params`` empty.
    """
    ok = summary[summary["status"] == "ok"]
    ok = ok[[c for c in (*TEST, "controller", "seed", *METRICS) if c in ok.columns]]
    ok = ok.drop_duplicates([*TEST, "controller", "seed"])  # one run per seed (the first)
    if not set(METRICS) <= set(ok.columns):
        return pd.DataFrame(
            columns=[*TEST, "controller", "reference", "row", "mean", "std", "n_seeds"]
        )
    rows = []
    for (scen, err, params), test in ok.groupby(list(TEST), sort=False, dropna=False):
        ctrls = sorted(test["controller"].unique(), key=controller_order)
        reference = REFERENCE if REFERENCE in ctrls else ctrls[0]
        ref = test[test["controller"] == reference].set_index("seed")
        for ctrl in ctrls:
            g = test[test["controller"] == ctrl].set_index("seed")
            for metric in METRICS:
                values = g[metric].to_numpy(float)
                gaps = np.array(
                    [
                        gap(g[metric][s], ref[metric][s]) if s in ref.index else np.nan
                        for s in g.index
                    ],
                    float,
                )
                for row, vals in ((metric, values), (f"Gap{metric}", gaps)):
                    vals = vals[np.isfinite(vals)]
                    rows.append(
                        dict(
                            scenario=scen,
                            error=err,
                            params=params,
                            controller=ctrl,
                            reference=reference,
                            row=row,
                            mean=float(np.mean(vals)) if len(vals) else np.nan,
                            std=float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0,
                            n_seeds=len(vals),
                        )
                    )
    return pd.DataFrame(rows)


def _tests(table: pd.DataFrame) -> pd.DataFrame:
    return table if "params" in table.columns else table.assign(params="")


def table1_grid(table: pd.DataFrame) -> list[str]:
    """The Markdown lines of Table 1 laid out as in the paper: rows CAE_p, GapCAE_p, ...; one
    column per test (in order of appearance) and controller of that test. Each cell is
    :func:`cell`, with the paper's value when ``table`` has a ``paper`` column; ``n/a`` where
    there is no value."""
    table = _tests(table)
    columns = list(
        dict.fromkeys(
            zip(
                table["scenario"], table["error"], table["params"], table["controller"], strict=True
            )
        )
    )
    idx = table.set_index([*TEST, "controller", "row"])
    head = ["Test results"] + [
        f"{test_title(s, e, p)}: {LABELS.get(c, c)}" for s, e, p, c in columns
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in ROWS:
        cells = [row]
        for key in columns:
            r = idx.loc[(*key, row)] if (*key, row) in idx.index else None
            if r is None or np.isnan(r["mean"]):
                cells.append("n/a")
                continue
            paper = r["paper"] if "paper" in r.index else np.nan
            cells.append(cell(r["mean"], r["std"], int(r["n_seeds"]), paper, row.startswith("Gap")))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def report_table1_markdown(table: pd.DataFrame, summary: pd.DataFrame, batch_dir: Path) -> str:
    """Table 1 of any matrix as ``perl-sumo report`` writes it: the grid, each test's reference
    and the runs left out."""
    lines = [f"# Table 1 layout: {batch_dir.name}", ""]
    if table.empty:
        lines.append("No ok run with the Table 1 metrics.")
    else:
        refs = table.drop_duplicates(list(TEST)).set_index(list(TEST))["reference"]
        seeds = sorted(
            {int(s) for s in summary.loc[summary["status"] == "ok", "seed"] if pd.notna(s)}
        )
        lines += [
            f"Mean ± std over the ok runs' seeds ({', '.join(map(str, seeds))}) where more than "
            "one. Gap = (E - E_ref) / E x 100 [%], per seed against the reference controller of "
            "the same seed, then averaged; the reference is M+Q where the test has it, otherwise "
            "the test's first controller. Units: m (position), m/s (velocity).",
            "",
            "References: "
            + "; ".join(f"{test_title(*t)}: {LABELS.get(r, r)}" for t, r in refs.items())
            + ".",
            "",
            *table1_grid(table),
        ]
    not_ok = summary[summary["status"] != "ok"]
    if len(not_ok):
        lines += ["", "Runs left out (not ok):"]
        lines += [
            f"- {r.run_id} ({test_title(r.scenario, r.error, r.params)}, {r.controller}, "
            f"seed {r.seed}): {md_value(r.status)}"
            for r in not_ok.itertuples()
        ]
    return "\n".join(lines) + "\n"


def paper_table1_markdown(table: pd.DataFrame, runs: pd.DataFrame, seeds: Sequence[int]) -> str:
    """Table 1 as ``perl-sumo paper`` writes it: the grid with the paper's values in
    parentheses, the paper's headline claims measured, and the runs that did not end ok."""
    lines = [
        "# Table 1: ours vs the paper",
        "",
        f"Seeds: {', '.join(map(str, seeds))} (mean ± std over seeds where more than one). "
        "Each cell: ours (paper). Gap = (E - E_M+Q) / E x 100, per seed against M+Q. "
        "M+Oracle knows the injected error and is a ceiling, not a controller; the paper has "
        "no such column. Units: m (position), m/s (velocity).",
        "",
        *table1_grid(table),
        "",
        *headline(table),
        "",
    ]
    for r in runs[runs["status"] != "ok"].itertuples():
        lines.append(f"- run {r.run_id}: {r.status}")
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
