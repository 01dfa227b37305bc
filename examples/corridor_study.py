"""A worked corridor study: PERL (mpc+q) against SUMO's IDM on the shipped corridor.

A script with ``# %%`` cells (run it whole, or cell by cell in VS Code / Jupyter / Spyder):
it runs a small comparison through the Python API (2 seeds, a short duration, the
no-platoon reference run), loads the batch with ``ps.load_batch``, prints the comparison
table and the corridor KPIs against the reference, and draws the speed and spacing profiles
and a time-space diagram in road position (the background traffic in grey: the study records
every vehicle in SUMO's FCD output, ``fcd: all``; the on-ramp, lane drop and off-ramp marked)
into a folder.

    python examples/corridor_study.py [OUT] [DURATION_S]     # default: results/corridor_study 60
"""

# %% Set-up: the shipped scenarios, the corridor shortened, the study's matrix
import dataclasses
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; remove in a notebook to see the figures inline
import matplotlib.pyplot as plt
import pandas as pd

import perl_sumo as ps
from perl_sumo.analysis.report_figures import road_time_space_of_runs
from perl_sumo.experiments.batch import expand
from perl_sumo.experiments.execute import execute
from perl_sumo.scenario.schema import Experiment

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "results" / "corridor_study"
DURATION_S = float(sys.argv[2]) if len(sys.argv) > 2 else 60.0
CONTROLLERS = ("mpc+q", "sumo:idm")
SEEDS = (0, 1)

cfg = ps.load_config(ROOT / "scenarios.yaml")
corridor = cfg.scenario("corridor")
corridor = dataclasses.replace(
    corridor,
    duration_s=DURATION_S,
    sumo=dataclasses.replace(corridor.sumo, fcd="all"),  # every vehicle in fcd.xml
)
study = Experiment(
    scenarios=("corridor",),
    controllers=CONTROLLERS,
    errors=("affine",),
    seeds=SEEDS,
    reference_run=True,  # the same seeds with the platoon driven by SUMO's default model
)
cfg = dataclasses.replace(
    cfg, scenarios={**cfg.scenarios, "corridor": corridor}, experiments={"study": study}
)

# %% Run the matrix in this process, each run into OUT/runs/<run_id>/ as `perl-sumo batch` does
# (for many runs in parallel and resumable: put the experiment in a YAML file and use
# `perl-sumo batch FILE --experiment NAME --jobs N --out DIR`; ps.load_batch reads either)
for spec in expand(cfg, "study"):
    record = execute(spec, OUT / "runs")
    print(f"{spec.controller} seed {spec.seed}: {record['status']}")

# %% Load it: one row per run (identity, status, metrics, traffic KPIs)
runs = ps.load_batch(OUT)
ok = runs[runs["status"] == "ok"]
columns = ["CAE_p", "CAE_v", "min_spacing_m", "traffic:all:total_time_loss_s", "traffic:all:co2_g"]
table = ok.groupby("controller")[columns].agg(["mean", "std"])
pd.set_option("display.width", 160)
print(runs[["controller", "seed", "status"]].to_string(index=False))
print(table.round(2).to_string())

# %% The corridor against the no-platoon reference (same seed), mean over seeds
from perl_sumo.analysis.traffic import reference_differences  # noqa: E402

records = [json.loads((Path(d) / "record.json").read_text()) for d in runs["run_dir"]]
differences = reference_differences(records)
print(differences[["controller", "kpi", "seeds", "mean_difference", "std_difference"]])

# %% Figures: speed and spacing profiles, and the time-space diagram in road position
figures = OUT / "figures"
figures.mkdir(parents=True, exist_ok=True)
first = ok[ok["controller"] != "reference"].sort_values("seed").groupby("controller").first()
logs = {c: pd.read_parquet(Path(row["run_dir"]) / "steps.parquet") for c, row in first.iterrows()}
records_by_dir = dict(zip(runs["run_dir"], records, strict=True))

fig, axes = plt.subplots(2, len(logs), figsize=(6 * len(logs), 6), sharex=True, squeeze=False)
for j, (controller, steps) in enumerate(logs.items()):
    for vid, car in steps.groupby("vehicle_id", sort=False):
        axes[0, j].plot(car["sumo_time_s"], car["v_mps"], label=vid)
        if car["spacing_m"].notna().any():
            axes[1, j].plot(car["sumo_time_s"], car["spacing_m"], label=vid)
    axes[0, j].set(title=f"{controller}: speed", ylabel="speed [m/s]")
    axes[1, j].set(title=f"{controller}: spacing", xlabel="SUMO time [s]", ylabel="spacing [m]")
    axes[0, j].legend(fontsize=7)
fig.tight_layout()
fig.savefig(figures / "speed_spacing.png", dpi=120)
plt.close(fig)

# the time-space diagram in road position along the leader's route, with the background
# traffic of the FCD output and the road's marks (the same figure as `perl-sumo report`'s
# figures/<test>__road_time_space.png); the runs' sumocfg is relative to ROOT
saved = {}
for controller, steps in logs.items():
    run_dir = first.loc[controller, "run_dir"]
    saved[controller] = (Path(run_dir), records_by_dir[run_dir], steps)
road_time_space_of_runs(saved, "corridor, first seed", figures / "time_space.png", [ROOT])
print(f"figures in {figures}")
