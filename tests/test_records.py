"""The records package: one writer and one reader of record.json with one behaviour for a bad
record, the schema the writer and the readers share, and the one summary builder."""

import dataclasses
import json
import math
from pathlib import Path

import pytest

from perl_sumo.experiments.execute import RunSpec, failed_record, run_into
from perl_sumo.records import schema, summary
from perl_sumo.records.files import (
    RecordError,
    read_record,
    read_records,
    run_folders,
    write_record,
)
from perl_sumo.scenario.schema import Scenario

ROOT = Path(__file__).resolve().parents[1]


def _record(**changes):
    rec = schema.blank(
        run_id="s__affine__mpc__seed0__abc",
        experiment="e",
        scenario="s",
        controller="mpc",
        error="affine",
        seed=0,
        plant="pointmass",
        config_file="/x/scenarios.yaml",
        params={"vehicle": {"tau_s": 0.5}},
        config={},
        versions={"perl-sumo": "0"},
    )
    rec.update(status="ok", metrics={"CAE_p": 1.5, "collisions": 0})
    return rec | changes


def _folder(tmp_path, name, text):
    folder = tmp_path / "runs" / name
    folder.mkdir(parents=True)
    if text is not None:
        (folder / schema.RECORD).write_text(text)
    return folder


WHOLE = json.dumps(_record(), indent=1)
BAD = {
    "missing": (None, "missing"),
    "empty": ("", "an empty file"),
    "blank": ("\n  \n", "an empty file"),
    "truncated": (WHOLE[: len(WHOLE) // 2], "truncated or not JSON"),
    "not-json": ("garbage", "truncated or not JSON"),
    "nested-beyond-the-parser": ("[" * 100_000, "truncated or not JSON"),
    "a-list": ("[1, 2]", "not a JSON object"),
    "an-empty-object": ("{}", "an empty record"),
    "foreign": ('{"status": "ok"}', "'scenario'"),
    "bad-seed": (json.dumps(_record(seed=-1)), "'seed'"),
    "metrics-not-an-object": (json.dumps(_record(metrics=[1])), "'metrics'"),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_a_bad_record_raises_one_line_saying_why(tmp_path, case):
    text, why = BAD[case]
    folder = _folder(tmp_path, case, text)
    with pytest.raises(RecordError, match=why) as err:
        read_record(folder)
    assert "\n" not in str(err.value)


def test_not_text_is_a_record_error(tmp_path):
    folder = _folder(tmp_path, "bytes", None)
    (folder / schema.RECORD).write_bytes(b"\x00\xff garbage")
    with pytest.raises(RecordError):
        read_record(folder)


def test_read_records_leaves_bad_ones_out_and_names_each_once(tmp_path):
    good = [_folder(tmp_path, f"good{i}", json.dumps(_record(seed=i))) for i in range(2)]
    bad = [_folder(tmp_path, case, text) for case, (text, _) in BAD.items()]
    found, problems = read_records([good[0], *bad, good[1]])
    assert list(found) == good and [r["seed"] for r in found.values()] == [0, 1]
    assert [p.folder for p in problems] == bad
    assert all(str(p).startswith(f"{p.folder.name}: record.json skipped (") for p in problems)


def test_a_record_without_run_id_takes_its_folder_name(tmp_path):
    rec = _record()
    del rec["run_id"]
    assert read_record(_folder(tmp_path, "named", json.dumps(rec)))["run_id"] == "named"


def test_run_folders_are_the_published_ones_by_name(tmp_path):
    for name in ("b", "a", ".a.partial"):
        _folder(tmp_path, name, None)
    (tmp_path / "runs" / "notes.txt").write_text("")
    assert [p.name for p in run_folders(tmp_path)] == ["a", "b"]
    assert run_folders(tmp_path / "nowhere") == []


def test_the_writer_refuses_a_key_outside_the_schema_and_an_unreadable_record(tmp_path):
    with pytest.raises(ValueError, match="not in the schema"):
        write_record(tmp_path, _record(extra_key=1))
    with pytest.raises(ValueError, match="'seed'"):
        write_record(tmp_path, _record(seed="zero"))
    assert not (tmp_path / schema.RECORD).exists()
    written = write_record(tmp_path, _record(wall_time_s=math.nan))
    assert math.isnan(read_record(written.parent)["wall_time_s"])


def test_blank_needs_the_identity_and_knows_every_key():
    with pytest.raises(TypeError, match="'plant'"):
        schema.blank(**{k: "x" for k in schema.IDENTITY if k != "plant"})
    with pytest.raises(TypeError, match="not keys of a record"):
        schema.blank(colour="red")
    assert list(_record()) == [f.key for f in schema.FIELDS if f.always]


def test_the_default_vehicle_length_is_the_scenarios():
    assert schema.VEHICLE_LENGTH_M == Scenario.__dataclass_fields__["vehicle_length_m"].default


def _spec(cfg):
    scenario = dataclasses.replace(cfg.scenario("paper-s1"), duration_s=1.0)
    return RunSpec(
        "e",
        scenario,
        "mpc",
        "affine",
        cfg.error("affine"),
        0,
        "pointmass",
        (),
        str(ROOT / "scenarios.yaml"),
    )


def test_what_execute_writes_is_the_schema_in_its_order(cfg, tmp_path):
    spec = _spec(cfg)
    written = run_into(spec, tmp_path / "run")
    on_disk = read_record(tmp_path / "run")
    assert written["status"] == "ok" and list(on_disk) == list(written)
    order = [k for k in schema.KEYS if k in on_disk]
    assert list(on_disk) == order
    failed = failed_record(tmp_path / "runs", spec, RuntimeError("gone"))
    assert list(read_record(tmp_path / "runs" / spec.run_id)) == list(failed)
    assert failed["status"] == "failed: worker died: gone"


def test_the_batch_layout_of_records():
    records = [
        _record(status="failed: X", metrics={}, wall_time_s=1.0),
        _record(seed=1, metrics={"CAE_p": 2.0, "flag": True, "note": "text", "none": None}),
    ]
    table = summary.batch_frame(records)
    identity_params_status = [*schema.IDENTITY, "param:vehicle.tau_s", "status"]
    timed = ["wall_time_s", "realtime_factor", "startup_s", "peak_rss_mb"]
    # columns in order of first appearance: the failed run (no metrics) comes first
    assert list(table.columns) == [*identity_params_status, *timed, "CAE_p", "flag", "none"]
    row = table.iloc[1]
    assert row["CAE_p"] == 2.0 and row["flag"] == 1 and math.isnan(row["none"])
    assert math.isnan(table.iloc[0]["CAE_p"]) and table.iloc[0]["wall_time_s"] == 1.0
    assert list(summary.batch_frame([]).columns) == [*schema.IDENTITY, "status"]


def test_caller_columns_and_metrics_replace_the_records():
    rec = _record(message="first line\nsecond", traffic={"all": {"co2_g": 5}, "edges": []})
    row = summary.Row(rec, {"CAE_p": 9.0}, {"label": "tau=0.5", "run_dir": "/r"})
    cells = summary.cells(row, summary.RUNS)
    assert cells["CAE_p"] == 9.0 and cells["label"] == "tau=0.5" and cells["run_dir"] == "/r"
    assert cells["traffic:all:co2_g"] == 5 and not any("edges" in c for c in cells)
    assert cells["message"] == "first line\nsecond"
    report = summary.frame(
        [summary.Row(rec, extra={"params": "", "step_log": "ok"})], summary.REPORT
    )
    assert list(report.columns) == [*summary.head(summary.REPORT), "CAE_p", "collisions"]
    assert list(summary.frame([], summary.REPORT).columns) == summary.head(summary.REPORT)
