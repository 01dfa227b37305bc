"""The same numbers on another CPU: Table 1 cells computed again in a subprocess that runs
another OpenBLAS kernel (and NumPy without its optional SIMD paths) equal this process's.

The BLAS kernel a CPU selects decides the order in which a matrix product adds its terms; the
MPC's products round differently by ~1e-16 on another kernel, which stays ~1e-13 in the
metrics, and the MLP's arithmetic uses no BLAS at all (``control/residual/mlp.py``): with BLAS
products its five-seed means moved by up to 0.8% from one kernel to another. The cells below
are the ones that moved most (seed 4 of every M+N cell) and one cell of each other controller.
Where this process itself runs under ``OPENBLAS_CORETYPE``, it keeps it and the subprocess takes
another; the test is skipped only where no other kernel loads.
"""

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import threadpoolctl

import perl_sumo as ps

ROOT = Path(__file__).resolve().parents[1]
CELLS = [
    *[(s, e, "mpc+nn", 4) for s in ("paper-s1", "paper-s2") for e in ("affine", "quadratic")],
    ("paper-s2", "quadratic", "mpc+q", 4),
    ("paper-s2", "affine", "mpc", 0),
    ("paper-s1", "affine", "mpc+oracle", 2),
]
METRICS = ("CAE_p", "CAE_v", "MAE_p", "MAE_v", "min_spacing_m")
KERNELS = {  # OpenBLAS kernels every CPU of the family can run, generic first
    "x86_64": ("Prescott", "Nehalem", "Sandybridge", "Haswell"),
    "aarch64": ("ARMV8", "CORTEXA57", "NEOVERSEN1"),
    "arm64": ("ARMV8", "CORTEXA57", "NEOVERSEN1"),
}
NUMPY_SIMD_OFF = {"x86_64": "X86_V3 X86_V4", "aarch64": "ASIMDHP ASIMDDP ASIMDFHM"}
RTOL = 1e-9
"""Agreement asked of every metric across kernels (measured: at most 1e-12) [-]."""

CHILD = f"""
import json, sys, threadpoolctl
import perl_sumo as ps
cfg = ps.load_config({str(ROOT / "scenarios.yaml")!r})
out = {{"blas": [i.get("architecture") for i in threadpoolctl.threadpool_info()
                 if i["internal_api"] == "openblas"]}}
if sys.argv[1] == "run":
    out["metrics"] = [
        ps.run(cfg.scenario(s), c, cfg.error(e), seed=k, plant="pointmass").metrics
        for s, e, c, k in {CELLS!r}
    ]
print(json.dumps(out))
"""


def _blas_kernels() -> list:
    return [
        i.get("architecture")
        for i in threadpoolctl.threadpool_info()
        if i["internal_api"] == "openblas"
    ]


def _child(what: str, coretype: str) -> dict | None:
    env = dict(os.environ, OPENBLAS_CORETYPE=coretype)
    off = NUMPY_SIMD_OFF.get(platform.machine())
    if off:
        env["NPY_DISABLE_CPU_FEATURES"] = off
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, what], capture_output=True, text=True, env=env, timeout=600
    )
    if proc.returncode != 0:  # this kernel does not load here
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _other_kernel() -> tuple[str, list]:
    """An OpenBLAS kernel this CPU runs that is not the one this process runs."""
    here = _blas_kernels()
    if not here:
        pytest.skip("NumPy does not run OpenBLAS here: no other kernel to select")
    for coretype in KERNELS.get(platform.machine(), ()):
        probe = _child("probe", coretype)
        if probe is not None and probe["blas"] and probe["blas"] != here:
            return coretype, probe["blas"]
    pytest.skip(f"no OpenBLAS kernel other than {here} loads on this CPU")


def test_table1_cells_are_the_same_under_another_blas_kernel(cfg):
    coretype, kernels = _other_kernel()
    there = _child("run", coretype)
    assert there is not None and there["blas"] == kernels
    here = [
        ps.run(cfg.scenario(s), c, cfg.error(e), seed=k, plant="pointmass").metrics
        for s, e, c, k in CELLS
    ]
    for cell, mine, theirs in zip(CELLS, here, there["metrics"], strict=True):
        got = [theirs[m] for m in METRICS]
        np.testing.assert_allclose(
            got, [mine[m] for m in METRICS], rtol=RTOL, err_msg=f"{cell} under {kernels}"
        )
