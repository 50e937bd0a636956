"""Force law (seed Eq. 1): derivative, continuity, the alpha = 0 limit, the Koeze mapping."""

import numpy as np
import pytest
from hypothesis import given, strategies as st

import engine

ALPHAS = [0.0, 1e-3, 0.1, 0.3]


@pytest.mark.parametrize("alpha", ALPHAS)
def test_force_is_minus_energy_derivative_away_from_kinks(alpha):
    r = np.linspace(0.05, 1.3, 2001)
    h = 1e-6
    kinks = np.array([1 - alpha, 1.0])
    r = r[np.min(np.abs(r[:, None] - kinks[None]), 1) > 10 * h]
    fd = -(engine.pair_energy(r + h, alpha) - engine.pair_energy(r - h, alpha)) / (2 * h)
    np.testing.assert_allclose(engine.pair_force(r, alpha), fd, atol=1e-8)


@pytest.mark.parametrize("alpha", ALPHAS)
def test_force_and_energy_continuous_at_kinks(alpha):
    for rk in (1 - alpha, 1.0):
        eps = 1e-12
        for fn in (engine.pair_force, engine.pair_energy):
            assert abs(fn(rk - eps, alpha) - fn(rk + eps, alpha)) < 1e-10
    assert engine.pair_energy(1.0, alpha) == 0.0
    # the most attractive force is -alpha k ell_c at r = (1 - alpha) ell_c
    assert engine.pair_force(1 - alpha, alpha) == pytest.approx(-alpha)


def test_repulsive_limit_is_linear_spring():
    r = np.linspace(0.2, 1.5, 50)
    np.testing.assert_array_equal(engine.pair_force(r, 0.0), np.where(r < 1, 1 - r, 0.0))
    np.testing.assert_allclose(engine.pair_energy(r, 0.0), np.where(r < 1, 0.5 * (1 - r) ** 2, 0.0))


@pytest.mark.parametrize("alpha", ALPHAS[1:])
def test_stiffness_sign_regimes(alpha):
    s = engine.stiffness_sign(np.array([0.5 * (1 - alpha), 1 - 2 * alpha, 1 - alpha, 1 - alpha / 2,
                                        1.0, 1.2]), alpha)
    np.testing.assert_array_equal(s, [1, 1, -1, -1, 0, 0])
    r = np.linspace(0.1, 1.2, 500)
    h = 1e-7
    ok = np.min(np.abs(r[:, None] - np.array([1 - alpha, 1.0])[None]), 1) > 10 * h
    fprime = (engine.pair_force(r + h, alpha) - engine.pair_force(r - h, alpha)) / (2 * h)
    np.testing.assert_allclose(engine.stiffness_sign(r, alpha)[ok], -fprime[ok], atol=1e-6)


@given(st.floats(0.0, 0.49))
def test_koeze_round_trip(alpha):
    sigma, a = engine.to_koeze(alpha)
    lc, alpha2 = engine.from_koeze(sigma, a)
    assert lc == pytest.approx(1.0)
    assert alpha2 == pytest.approx(alpha, abs=1e-14)
    # Koeze's form: repulsive k(sigma - r) up to (1 + a) sigma = (1 - alpha) ell_c
    assert (1 + a) * sigma == pytest.approx(1 - alpha)


@pytest.mark.parametrize("alpha", [0.0, 0.001, 0.05, 0.2])
def test_koeze_force_law_is_the_seed_force_law(alpha):
    """Koeze and Tighe's form with to_koeze's (sigma, a): f = k (sigma - r) for r < (1 + a)
    sigma, f = -k ((1 + 2a) sigma - r) up to the cutoff (1 + 2a) sigma, 0 beyond; the same
    function of r as seed Eq. 1, in both regimes and past the cutoff."""
    sigma, a = engine.to_koeze(alpha)
    r = np.linspace(0.5, 1.2, 1401)
    koeze = np.where(r < (1 + a) * sigma, sigma - r,
                     np.where(r < (1 + 2 * a) * sigma, -((1 + 2 * a) * sigma - r), 0.0))
    np.testing.assert_allclose(engine.pair_force(r, alpha), koeze, rtol=0, atol=1e-15)


@pytest.mark.parametrize("bad", [-0.1, 0.5, 0.7, float("nan"), float("inf"), "0.1", True, [0.1]])
def test_bad_alpha_rejected(bad):
    with pytest.raises(ValueError, match="alpha"):
        engine.pair_force(0.5, bad)


@pytest.mark.parametrize("func", [engine.pair_force, engine.pair_energy, engine.stiffness_sign])
@pytest.mark.parametrize("bad", [[0.5, -1.0], [float("nan")], [0.9, float("inf")], "a"])
def test_impossible_distances_rejected(func, bad):
    """A distance is a finite number >= 0: NaN gave f = 0 and r < 0 a force, silently."""
    with pytest.raises(ValueError, match="r.*finite numbers >= 0"):
        func(bad, 0.1)
