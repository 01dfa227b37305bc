"""The realistic-loop tables re-read from a batch folder: counts, mean ± std, gaps, gains."""

import json

from perl_sumo import run
from perl_sumo.analysis.loop_results import batch_table
from perl_sumo.scenario.schema import ERROR_PRESETS, Scenario


def test_batch_table_from_saved_runs(tmp_path):
    # Two seeds of one test: the record's metrics are set by hand; the step log is an ideal run
    # without error (spacing error 0: re-converged at once, 0 s, and gains 0 over the floor).
    steps = run(Scenario(name="t", duration_s=3.0), "mpc", ERROR_PRESETS["none"]).steps
    error = {"c0": 0.0, "c1": 1.0, "schedule": [[1.5, 0.0, 1.0, 0.0, 0.0]]}
    for seed, (status, cae, spacing) in enumerate(
        [("ok", 100.0, 17.0), ("collision", 300.0, 16.0)]
    ):
        folder = tmp_path / "runs" / f"t{seed}"
        folder.mkdir(parents=True)
        steps.to_parquet(folder / "steps.parquet", index=False)
        record = {
            "run_id": f"t{seed}",
            "scenario": "t",
            "controller": "mpc+q",
            "error": "step",
            "seed": seed,
            "status": status,
            "metrics": {"CAE_p": cae, "min_spacing_m": spacing, "local_fallback_steps": 4 * seed},
            "config": {"scenario": {"vehicle_length_m": 5.0}, "error": error},
        }
        (folder / "record.json").write_text(json.dumps(record))
    lines = batch_table(tmp_path).splitlines()
    assert len(lines) == 3 and "re-conv. [s] median (max)" in lines[0]
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    # ok 1, collision 1; CAE_p 200 ± 100; min gap 16 - 5 = 11 m; re-converged at once;
    # CAE_p after 1.5 s 0; gains 0 (no error at all); fallback steps (0 + 4) / 2 = 2
    assert cells == ["t / step", "M+Q", "1 / 1", "200 ± 100", "11.00", "0.0 (0.0)", "0"] + [
        "0.00"
    ] * 4 + ["2"]
