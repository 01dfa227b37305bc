"""Actuation error presets against hand-computed values; seeded noise."""

import numpy as np
import pytest

from perl_sumo.scenario.schema import ERROR_PRESETS, ErrorModel
from perl_sumo.sim.actuation import ActuationError


def _det(name, u):
    return ActuationError(ERROR_PRESETS[name], np.random.default_rng(0)).deterministic(np.array(u))


def test_presets_by_hand():
    np.testing.assert_allclose(_det("affine", [0.0, 10.0, 15.0]), [0.1, 11.1, 16.6])
    np.testing.assert_allclose(_det("quadratic", [0.0, 10.0, 20.0]), [0.1, 11.1, 24.1])
    np.testing.assert_allclose(_det("none", [3.0, 15.0]), [3.0, 15.0])
    assert ERROR_PRESETS["affine"].noise_std_mps == ERROR_PRESETS["quadratic"].noise_std_mps == 0.3
    assert ERROR_PRESETS["none"].noise_std_mps == 0.0


def test_noise_is_reproducible_and_has_the_configured_std():
    a = ActuationError(ERROR_PRESETS["affine"], np.random.default_rng(7))
    b = ActuationError(ERROR_PRESETS["affine"], np.random.default_rng(7))
    u = np.full(20000, 10.0)
    xa, xb = a.apply(u), b.apply(u)
    np.testing.assert_array_equal(xa, xb)
    assert np.std(xa - 11.1) == pytest.approx(0.3, rel=0.03)
    assert np.mean(xa - 11.1) == pytest.approx(0.0, abs=0.01)
    c = ActuationError(ERROR_PRESETS["affine"], np.random.default_rng(8))
    assert not np.array_equal(xa, c.apply(u))


@pytest.mark.parametrize("name", ["affine", "quadratic", "none"])
def test_inverse_undoes_the_polynomial(name):
    err = ActuationError(ERROR_PRESETS[name], np.random.default_rng(0))
    target = np.linspace(0.5, 40.0, 50)
    np.testing.assert_allclose(err.deterministic(err.inverse(target)), target, atol=1e-10)


def test_impossible_error_is_refused():
    with pytest.raises(ValueError, match="noise_std_mps"):
        ErrorModel(noise_std_mps=-0.1)


@pytest.mark.parametrize("name", ["affine", "quadratic", "none"])
def test_commands_are_actuated_as_the_polynomial_plus_the_seeds_noise(name):
    """c0 + c1 u + c2 u^2 + x with x drawn from the run's generator, for any number of vehicles;
    a non-finite command stays non-finite."""
    model, data = ERROR_PRESETS[name], np.random.default_rng(3)
    err, noise = ActuationError(model, np.random.default_rng(1)), np.random.default_rng(1)
    for size in (0, 1, 4, 16, 17, 64):
        with np.errstate(invalid="ignore", over="ignore"):  # inf * 0: NaN, as intended here
            u = data.normal(15.0, 10.0, size) * 10.0 ** data.integers(-3, 4, size)
            if size >= 4:
                u[:4] = [np.nan, np.inf, -0.0, -np.inf]
            expected = model.c0 + model.c1 * u + model.c2 * u * u
            if model.noise_std_mps > 0:
                expected = expected + noise.normal(0.0, model.noise_std_mps, size=u.shape)
            got = err.apply(u)
        assert got.shape == u.shape and got.dtype == float
        np.testing.assert_allclose(got, expected, rtol=1e-15, equal_nan=True)
