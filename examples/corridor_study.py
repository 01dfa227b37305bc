"""A worked corridor study: PERL (mpc+q) against SUMO's IDM on the shipped corridor.

A script with ``# %%`` cells (run it whole, or cell by cell in VS Code / Jupyter / Spyder),
through the public Python API only: it runs the experiment ``corridor-study`` of
``scenarios.yaml`` (mpc+q and sumo:idm, 2 seeds, with the no-platoon reference run) on a
shortened corridor that records every vehicle in SUMO's FCD output, loads the batch with
``ps.load_batch``, prints the comparison and the corridor KPIs against the reference, draws the
speed and spacing profiles and writes the report (``ps.write_report``: tables and figures, the
time-space diagram in road position among them) into the output folder.

    python examples/corridor_study.py [OUT] [DURATION_S]     # default: results/corridor_study 60

The same from the command line::

    perl-sumo batch scenarios.yaml --experiment corridor-study \\
        --set duration_s=60 --set sumo.fcd=all --out results/corridor_study
    perl-sumo report results/corridor_study
"""

# %% Set-up: the shipped scenarios, the corridor shortened and every vehicle recorded
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; remove in a notebook to see the figures inline
import matplotlib.pyplot as plt
import pandas as pd

import perl_sumo as ps

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "results" / "corridor_study"
DURATION_S = float(sys.argv[2]) if len(sys.argv) > 2 else 60.0

cfg = ps.load_config(ROOT / "scenarios.yaml")
# as --set duration_s=60 --set sumo.fcd=all: checked exactly as the YAML file is
cfg = ps.override(cfg, "corridor", {"duration_s": DURATION_S, "sumo.fcd": "all"})

# %% Run the matrix, each run into OUT/runs/<run_id>/, resumable; in this process (a script
# with an `if __name__ == "__main__":` guard can use worker processes: jobs=N, the default executor)
ps.run_batch(cfg, "corridor-study", OUT, executor="inline")

# %% Load it: one row per run (identity, status, metrics, traffic KPIs)
runs = ps.load_batch(OUT)
ok = runs[runs["status"] == "ok"]
columns = ["CAE_p", "CAE_v", "min_spacing_m", "traffic:all:total_time_loss_s", "traffic:all:co2_g"]
table = ok.groupby("controller")[columns].agg(["mean", "std"])
pd.set_option("display.width", 160)
print(runs[["controller", "seed", "status"]].to_string(index=False))
print(table.round(2).to_string())

# %% The report: tables (the corridor KPIs against the no-platoon reference of the same seed
# among them) and figures, into OUT/report/
written = ps.write_report(OUT)
differences = pd.read_csv(OUT / "report" / "traffic.csv")
print(differences[["controller", "kpi", "seeds", "mean_difference", "std_difference"]])

# %% Speed and spacing profiles of the first seed, in SUMO time; vehicle i drawn in colour C<i>
# as in every figure of the report (the leader has no spacing: follower 1 keeps its colour)
figures = OUT / "figures"
figures.mkdir(parents=True, exist_ok=True)
first = ok[ok["controller"] != "reference"].sort_values("seed").groupby("controller").first()
logs = {c: pd.read_parquet(Path(row["run_dir"]) / "steps.parquet") for c, row in first.iterrows()}
fig, axes = plt.subplots(2, len(logs), figsize=(6 * len(logs), 6), sharex=True, squeeze=False)
for j, (controller, steps) in enumerate(logs.items()):
    for vehicle, car in steps.groupby("vehicle"):
        name = "leader" if vehicle == 0 else f"follower {vehicle}"
        vid = str(car["vehicle_id"].iloc[0])
        style = {"color": f"C{vehicle}", "label": name if vid == name else f"{vid} ({name})"}
        axes[0, j].plot(car["sumo_time_s"], car["v_mps"], **style)
        if vehicle > 0:
            axes[1, j].plot(car["sumo_time_s"], car["spacing_m"], **style)
    axes[0, j].set(title=f"{controller}: speed", ylabel="speed [m/s]")
    axes[1, j].set(title=f"{controller}: spacing", xlabel="SUMO time [s]", ylabel="spacing [m]")
    for ax in axes[:, j]:
        ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(figures / "speed_spacing.png", dpi=120)
plt.close(fig)
print(f"figures in {figures} and {OUT / 'report' / 'figures'}")
