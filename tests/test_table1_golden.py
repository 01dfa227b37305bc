"""Golden Table 1: the numbers this project publishes, pinned so that a change of results fails.

Seed 0 of every cell to 7 significant digits (``perl-sumo paper --seeds 0``, point-mass plant),
and the five-seed means of CAE_p to the digit the README and results/README.md print. A change
that moves them must say so and why (commit and closing note) and update these values.

These digits hold on every CPU: every controller's numbers agree to about 1e-12 across BLAS
kernels and NumPy's SIMD paths (``tests/test_cross_cpu.py`` runs some of them under another
kernel), so no pin here depends on the machine that made it.
"""

import numpy as np
import pytest

import perl_sumo as ps

SEED0 = {  # (scenario, error, controller): (CAE_p m, CAE_v m/s, MAE_p m, MAE_v m/s)
    ("paper-s1", "affine", "mpc"): (703.527, 80.53076, 1.38231, 0.9258414),
    ("paper-s1", "affine", "mpc+nn"): (165.033, 107.3456, 1.144001, 0.9262464),
    ("paper-s1", "affine", "mpc+q"): (93.00203, 84.2233, 1.050972, 0.829875),
    ("paper-s1", "affine", "mpc+oracle"): (19.65167, 40.81039, 0.1324619, 0.2688898),
    ("paper-s1", "quadratic", "mpc"): (893.4109, 93.07524, 1.710594, 1.188285),
    ("paper-s1", "quadratic", "mpc+nn"): (201.903, 133.9771, 1.461012, 1.188706),
    ("paper-s1", "quadratic", "mpc+q"): (122.9029, 104.9754, 1.372828, 1.095986),
    ("paper-s1", "quadratic", "mpc+oracle"): (19.65167, 40.81039, 0.1324619, 0.2688898),
    ("paper-s2", "affine", "mpc"): (514.0947, 109.9965, 1.277886, 0.925919),
    ("paper-s2", "affine", "mpc+nn"): (259.6463, 131.8628, 1.510637, 0.926324),
    ("paper-s2", "affine", "mpc+q"): (87.83022, 86.36203, 1.047587, 0.8299526),
    ("paper-s2", "affine", "mpc+oracle"): (19.72325, 40.81606, 0.1337401, 0.2687092),
    ("paper-s2", "quadratic", "mpc"): (612.1841, 199.1956, 2.266639, 1.188377),
    ("paper-s2", "quadratic", "mpc+nn"): (321.4938, 141.8975, 1.525355, 1.188797),
    ("paper-s2", "quadratic", "mpc+q"): (119.1439, 111.2711, 1.376831, 1.096078),
    ("paper-s2", "quadratic", "mpc+oracle"): (19.72325, 40.81606, 0.1337401, 0.2687092),
}

MEAN_CAE_P = {  # five seeds (0-4), as printed with one decimal [m]
    ("paper-s1", "affine", "mpc"): 703.8,
    ("paper-s1", "affine", "mpc+nn"): 163.6,
    ("paper-s1", "affine", "mpc+q"): 86.9,
    ("paper-s1", "quadratic", "mpc"): 893.7,
    ("paper-s1", "quadratic", "mpc+nn"): 192.7,
    ("paper-s1", "quadratic", "mpc+q"): 111.4,
    ("paper-s2", "affine", "mpc"): 514.3,
    ("paper-s2", "affine", "mpc+nn"): 249.9,
    ("paper-s2", "affine", "mpc+q"): 83.3,
    ("paper-s2", "affine", "mpc+oracle"): 22.3,
    ("paper-s2", "quadratic", "mpc"): 635.9,
    ("paper-s2", "quadratic", "mpc+nn"): 317.8,
    ("paper-s2", "quadratic", "mpc+q"): 105.8,
}


def _metrics(cfg, scenario, error, controller, seed):
    result = ps.run(cfg.scenario(scenario), controller, cfg.error(error), seed=seed)
    assert result.status == "ok"
    return result.metrics


@pytest.mark.parametrize("cell", sorted(SEED0), ids="/".join)
def test_seed0_cell(cfg, cell):
    m = _metrics(cfg, *cell, seed=0)
    got = [m["CAE_p"], m["CAE_v"], m["MAE_p"], m["MAE_v"]]
    np.testing.assert_allclose(got, SEED0[cell], rtol=1e-6)


@pytest.mark.parametrize("cell", sorted(MEAN_CAE_P), ids="/".join)
def test_five_seed_mean_cae_p_to_the_printed_digit(cfg, cell):
    mean = np.mean([_metrics(cfg, *cell, seed=s)["CAE_p"] for s in range(5)])
    assert round(mean, 1) == MEAN_CAE_P[cell]
