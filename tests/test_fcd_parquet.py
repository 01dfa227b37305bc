"""SUMO's native Parquet FCD (``sumo.fcd_format: parquet``): written by SUMO itself, listed in
the record, and read by every reader of FCD in the project as the XML output of the same run."""

import dataclasses
from pathlib import Path

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from perl_sumo.analysis import report_figures
from perl_sumo.analysis.fcd import fcd_on_road, run_fcd
from perl_sumo.analysis.road import run_road
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.batch import expand
from perl_sumo.experiments.execute import execute
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.schema import Experiment

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]


def _corridor_run(out: Path, fcd_format: str) -> tuple[Path, dict]:
    """A 6 s run of the shipped corridor with every vehicle in the FCD, in ``fcd_format``."""
    cfg = load_config(ROOT / "scenarios.yaml")
    corridor = cfg.scenario("corridor")
    sumo = dataclasses.replace(corridor.sumo, fcd="all", fcd_format=fcd_format)
    corridor = dataclasses.replace(corridor, duration_s=6.0, sumo=sumo)
    study = Experiment(scenarios=("corridor",), controllers=("mpc",), errors=("none",), seeds=(0,))
    cfg = dataclasses.replace(
        cfg, scenarios={**cfg.scenarios, "corridor": corridor}, experiments={"p": study}
    )
    (spec,) = expand(cfg, "p")
    record = execute(spec, out / "runs")
    assert record["status"] == "ok"
    return out / "runs" / record["run_id"], record


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    out = tmp_path_factory.mktemp("fcd")
    return _corridor_run(out / "xml", "xml"), _corridor_run(out / "parquet", "parquet")


def test_sumo_writes_parquet_fcd_that_reads_as_the_xml_one(both, monkeypatch):
    monkeypatch.chdir(ROOT)  # the record's sumocfg is relative to the project's folder
    (xml_dir, xml_rec), (pq_dir, pq_rec) = both
    assert xml_rec["outputs"]["fcd"] == "fcd.xml" and pq_rec["outputs"]["fcd"] == "fcd.parquet"
    assert pq.read_schema(pq_dir / "fcd.parquet").field("vehicle_pos").type == "float"  # SUMO's
    steps = pd.read_parquet(pq_dir / "steps.parquet")
    road = run_road(pq_rec, steps, [ROOT])
    t = steps["sumo_time_s"]
    lo, hi = float(t.min()), float(t.max())
    a = fcd_on_road(run_fcd(xml_dir, xml_rec), road, lo, hi, exclude=["f1"])
    b = fcd_on_road(run_fcd(pq_dir, pq_rec), road, lo, hi, exclude=["f1"])
    assert (a.vehicles, a.off_route_records, a.off_route_vehicles) == (
        b.vehicles,
        b.off_route_records,
        b.off_route_vehicles,
    )
    assert a.vehicles > 20 and a.off_route_records > 0  # background traffic, on-ramp records
    assert "f1" not in set(b.frame["vehicle_id"].astype(str))
    key = ["sumo_time_s", "vehicle_id"]
    x = a.frame.assign(vehicle_id=a.frame["vehicle_id"].astype(str)).sort_values(key)
    y = b.frame.assign(vehicle_id=b.frame["vehicle_id"].astype(str)).sort_values(key)
    assert len(x) == len(y) > 1000
    assert (x[key].to_numpy() == y[key].to_numpy()).all()
    assert (x["lane"].astype(str).to_numpy() == y["lane"].astype(str).to_numpy()).all()
    # the XML output writes 0.01 m and 0.01 m/s; Parquet's float32 is finer
    assert np.abs(x["road_pos_m"].to_numpy() - y["road_pos_m"].to_numpy()).max() <= 0.0051
    assert np.abs(x["speed_mps"].to_numpy() - y["speed_mps"].to_numpy()).max() <= 0.0051
    # the report's time-space figure reads it: the same background traffic
    _, background, _ = report_figures.runs_on_road(
        {"x": (xml_dir, xml_rec, steps), "p": (pq_dir, pq_rec, steps)}, [ROOT]
    )
    assert len(background["p"]) == len(background["x"]) > 1000


def test_a_parquet_fcd_window_without_vehicles_and_a_bad_file(both, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    _, (pq_dir, pq_rec) = both
    steps = pd.read_parquet(pq_dir / "steps.parquet")
    road = run_road(pq_rec, steps, [ROOT])
    empty = fcd_on_road(pq_dir / "fcd.parquet", road, 1e6, 2e6)
    assert empty.vehicles == 0 and empty.frame.empty
    bad = tmp_path / "fcd.parquet"
    bad.write_text("not parquet")
    with pytest.raises(ConfigError, match=r"^fcd: .*fcd\.parquet is not SUMO's Parquet FCD"):
        fcd_on_road(bad, road)
