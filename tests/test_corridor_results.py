"""The compare tables re-read from records: hand-computed cells on a made-up batch."""

import json
import math

from perl_sumo.analysis import corridor_results as cr


def _record(controller, seed, status="ok", tt=100.0, loss=50.0, co2=1000.0, **metrics):
    return {
        "run_id": f"c__{controller}__{seed}",
        "scenario": "c",
        "controller": controller,
        "error": "none" if controller == "reference" else "affine",
        "seed": seed,
        "params": {},
        "status": status,
        "config": {"scenario": {"vehicle_length_m": 5.0}},
        "metrics": {"collisions": 0, "red_light_violations": 0, **metrics},
        "placement": {"t0_sumo_s": 60.0 + seed},
        "traffic": {
            "all": {
                "mean_travel_time_s": tt,
                "total_time_loss_s": loss,
                "throughput_veh_per_h": 1000.0,
                "co2_g": co2,
            }
        },
    }


def _batch(tmp_path, records):
    for rec in records:
        folder = tmp_path / "runs" / rec["run_id"]
        folder.mkdir(parents=True)
        (folder / "record.json").write_text(json.dumps(rec))
    return tmp_path


def test_cells_against_hand_computed_values(tmp_path):
    records = [
        _record("reference", 0, tt=100.0, co2=1000.0),
        _record("reference", 1, tt=200.0, co2=1000.0),
        _record(
            "mpc",
            0,
            tt=110.0,
            co2=900.0,
            min_spacing_m=12.0,
            CAE_s_constant=10.0,
            CAE_s_time_gap=30.0,
        ),
        _record(
            "mpc",
            1,
            tt=200.0,
            co2=1100.0,
            min_spacing_m=9.5,
            CAE_s_constant=20.0,
            CAE_s_time_gap=50.0,
        ),
        _record("mpc", 2, status="collision", min_spacing_m=4.0, collisions=2),
        _record("mpc", 3, status="aborted", red_light_violations=0),
    ]
    records[-1]["placement"] = {"t0_sumo_s": math.nan}
    text = cr.batch_tables(_batch(tmp_path, records))
    row = next(line for line in text.splitlines() if line.startswith("| affine | M |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "2 / 1 / 1"  # ok / collision / aborted
    assert cells[3] == "2"  # SUMO collisions summed
    assert cells[5] == "-1.00"  # the smallest gap: 4.0 m spacing minus the 5 m length
    assert cells[6] == "15 ± 7"  # CAE_s constant over the ok runs: mean 15, std (ddof 1) 7.07
    assert cells[7] == "40 ± 14"
    # travel time +10% and 0% against the same seed's reference: mean +5.0, std 7.1
    assert cells[8] == "+5.0 ± 7.1 (2)"
    assert cells[11] == "+0.0 ± 14.1 (2)"  # CO2 -10% and +10%
    formation = text.split("### Platoon formation")[1]
    assert "| c | 5 / 6 | 1 | 60.0 - 62.0 |" in formation  # the reference runs count too


def test_edge_table_is_each_edge_against_the_same_seed_reference(tmp_path):
    def edges(speed, flow):
        return [{"edge": "e1", "speed_mps": speed, "flow_veh_per_h": flow}]

    records = [_record("reference", s) for s in (0, 1)] + [_record("mpc", s) for s in (0, 1)]
    for rec, (speed, flow) in zip(
        records, [(20, 1000), (22, 1100), (19, 1010), (22.5, 1130)], strict=True
    ):
        rec["traffic"]["edges"] = edges(speed, flow)
    text = cr.batch_tables(_batch(tmp_path, records))
    # speed -1 and +0.5 m/s, flow +10 and +30 veh/h: means -0.25 and +20
    assert "| affine | M | 2 | -0.25 / +20 |" in text


def test_a_truncated_or_foreign_record_is_skipped_with_a_warning(tmp_path, caplog):
    records = [_record("reference", 0), _record("mpc", 0)]
    batch = _batch(tmp_path, records)
    whole = cr.batch_tables(batch)
    path = batch / "runs" / records[1]["run_id"] / "record.json"
    path.write_text(path.read_text()[:100])  # cut mid-record, as a full disk leaves it
    (batch / "runs" / "foreign").mkdir()
    (batch / "runs" / "foreign" / "record.json").write_text('{"status": "ok"}')
    text = cr.batch_tables(batch)
    assert "| affine | M |" in whole and "| affine | M |" not in text
    skipped = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(skipped) == 2 and all("skipping" in m for m in skipped)
    assert any("truncated" in m and records[1]["run_id"] in m for m in skipped)


def test_aborted_runs_are_counted_whatever_their_reason(tmp_path):
    # statuses carry their reason ("aborted: ..."): counted by kind; a run whose platoon never
    # formed has no start time and did not start control, one aborted later did
    never = _record("mpc", 1, status="aborted: platoon did not form (gap 40 m)")
    never["placement"] = {"t0_sumo_s": None}
    late = _record("mpc", 2, status="aborted: vehicle 'f2' left the simulation at t=30.00 s")
    records = [_record("reference", s) for s in (0, 1, 2)] + [_record("mpc", 0), never, late]
    text = cr.batch_tables(_batch(tmp_path, records))
    assert "| affine | M | 1 / 0 / 2 |" in text
    assert "| c | 5 / 6 | 1 | 60.0 - 62.0 |" in text
