"""The compare tables re-read from records: hand-computed cells on a made-up batch."""

import json
import math

from perl_sumo.analysis import corridor_results as cr


def _record(controller, seed, status="ok", tt=100.0, loss=50.0, co2=1000.0, flow=1000.0, **metrics):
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
            },
            "window": {
                "time_loss_s": loss,
                "time_spent_s": 10 * tt,
                "mean_speed_mps": 20.0,
                "co2_g": co2,
                "flow_x_veh_per_h": flow,
            },
            "background_collisions": 0,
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
        _record("reference", 0, loss=100.0, co2=1000.0),
        _record("reference", 1, loss=200.0, co2=1000.0),
        _record("reference", 2, loss=300.0, co2=1000.0),
        _record(
            "mpc",
            0,
            loss=110.0,
            co2=900.0,
            flow=1010.0,
            min_spacing_m=12.0,
            CAE_s_constant=10.0,
            CAE_s_time_gap=30.0,
            near_misses=2,
            limited_steps=5,
        ),
        _record(
            "mpc",
            1,
            loss=190.0,
            co2=1100.0,
            flow=1030.0,
            min_spacing_m=9.5,
            CAE_s_constant=20.0,
            CAE_s_time_gap=50.0,
            limited_steps=7,
        ),
        _record("mpc", 2, status="collision", min_spacing_m=4.0, collisions=2),
        _record("mpc", 3, status="aborted", red_light_violations=0),
        _record("sumo:idm", 0, loss=150.0, CAE_s_constant=30.0),
        _record("sumo:idm", 1, loss=252.0, CAE_s_constant=30.0),
        _record("sumo:idm", 2, loss=999.0, CAE_s_constant=100.0),  # M collided in seed 2
    ]
    records[3]["traffic"]["background_collisions"] = 1
    records[6]["placement"] = {"t0_sumo_s": math.nan}
    text = cr.batch_tables(_batch(tmp_path, records))

    def cells(label):
        row = next(line for line in text.splitlines() if line.startswith(f"| affine | {label} |"))
        return [c.strip() for c in row.strip("|").split("|")]

    m = cells("M")
    assert m[2] == "2 / 1 / 1"  # ok / collision / aborted
    assert m[3] == "2"  # SUMO collisions summed
    assert m[4] == "1"  # background collisions
    assert m[5] == "2 (1)"  # near-miss episodes (runs with one)
    assert m[6] == "12"  # steps at a limit
    assert m[8] == "-1.00"  # the smallest gap: 4.0 m spacing minus the 5 m length
    # CAE_s over the seeds where every controller ran ok (0 and 1): mean 15, std 7.07, 95% CI
    # half-width t(0.975, 1) x 7.07 / sqrt(2) = 12.706 x 5 = 63.5
    assert m[9] == "15 ± 64 (2)"
    assert m[10] == "40 ± 127 (2)"
    # window time loss against the same seed's reference: +10 and -10 -> 0 ± 127, CI holds 0
    assert m[11] == "+0 ± 127 (2)" + cr.UNRESOLVED
    assert m[14] == "+0 ± 1271 (2)" + cr.UNRESOLVED  # CO2 -100 and +100
    assert m[15] == "+20 ± 127 (2)" + cr.UNRESOLVED  # section flow +10 and +30 veh/h
    idm = cells("sumo:idm")
    assert idm[9] == "30 ± 0 (2)"  # its seed 2 is left out: M did not run to the end there
    assert idm[11] == "+51 ± 13 (2)"  # +50 and +52: the CI (38 to 64) excludes 0
    assert "x flow [veh/h] vs reference" in text.splitlines()[2]
    formation = text.split("### Platoon formation")[1]
    assert "| c | 9 / 10 | 1 | 60.0 - 62.0 |" in formation  # the reference runs count too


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


def test_a_controller_that_never_finished_is_left_out_of_the_pairing(tmp_path):
    records = [_record("reference", s, loss=100.0) for s in (0, 1)]
    records += [_record("mpc", 0, loss=110.0), _record("mpc", 1, loss=130.0)]
    records += [_record("sumo:acc", s, status="collision") for s in (0, 1)]
    text = cr.batch_tables(_batch(tmp_path, records))
    row = next(line for line in text.splitlines() if line.startswith("| affine | M |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # ACC collided in both seeds: M's +10 and +30 s still pair, over both seeds
    assert cells[11].startswith("+20 ± ") and cells[11].endswith("(2)" + cr.UNRESOLVED)
    acc = next(line for line in text.splitlines() if line.startswith("| affine | sumo:acc |"))
    assert "| 0 / 2 / 0 |" in acc
