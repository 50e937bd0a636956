"""Tests of workflow.analysis.emt against the Supplement's equations, written out independently."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workflow.analysis.emt import (
    EC_FACTOR_G123,
    G0,
    G_asymptotic,
    G_emt,
    collapse_quality,
    e_critical,
    emt_stable,
    excess_rigidity,
    fit_marginal,
    p_c,
    solve_emt,
)


def residuals(s):
    """Eqs. (g1)-(g3) as printed, each made dimensionless; (g2) also in its printed form."""
    k, z, e, psi = s.k, s.Z / s.Z0, s.e, s.psi
    kp, kt, g = s.k_par, s.k_perp, s.g
    r1 = g * (kp - 2 * e * kt) * s.Z0 / 6 - 1
    r2 = ((kt - k * z) + e * g * kt * (kt - k)) / k
    r3 = ((1 - (kp + k) * g) * (kp - k * z - kp * (kp - k) * g)
          - 2 * z * k * (kp * g - 1) * psi) / k
    out = [r1, r2, r3]
    if e != 0:
        out.append(g / (-(kt - k * z) / (e * kt * (kt - k))) - 1)  # (g2) as printed
    return np.array(out)


CASES = [(6.1, 12, 0.0), (6.1, 12, 0.1), (6.5, 8, 0.0), (6.02, 10, 0.3), (7.5, 12, 0.05),
         (6.01, 12, 0.2)]


@pytest.mark.parametrize("Z,Z0,psi", CASES)
@pytest.mark.parametrize("frac", [0.0, 0.3, 0.9, 0.999999, -1.0, -3.0])
@pytest.mark.parametrize("k", [1.0, 2.5])
def test_solution_satisfies_g1_g3(Z, Z0, psi, frac, k):
    e_c = solve_emt(Z, Z0, 0.0, psi).e_c
    s = solve_emt(Z, Z0, frac * e_c, psi, k)
    assert s.exists
    assert np.max(np.abs(residuals(s))) < 1e-10
    # Eq. (G:MR) with beta = 1, and positivity of the effective medium
    assert s.G == pytest.approx((s.k_par - 2 * s.e * s.k_perp) / k, rel=1e-12)
    assert s.k_par > 0 and s.k_perp > 0 and s.g > 0 and s.G > 0


@pytest.mark.parametrize("Z,Z0", [(6.3, 12), (8.0, 12), (7.0, 9), (11.0, 20)])
def test_unstressed_repulsive_solution_is_exact(Z, Z0):
    """At e = 0, Psi = 0: k_par = k (Z-6)/(Z0-6), k_perp = k Z/Z0, so G = dZ/(Z0-6) for beta = 1."""
    s = solve_emt(Z, Z0, 0.0, 0.0, k=3.0)
    assert s.k_par == pytest.approx(3.0 * (Z - 6) / (Z0 - 6), rel=1e-13)
    assert s.k_perp == pytest.approx(3.0 * Z / Z0, rel=1e-13)
    assert s.G == pytest.approx(G_asymptotic(Z - 6, Z0, 0.0), rel=1e-13)


@pytest.mark.parametrize("psi", [0.0, 0.1, 0.25])
@pytest.mark.parametrize("frac", [0.0, 0.5, 0.9, -2.0])
def test_solver_approaches_asymptotic_G(psi, frac):
    Z0 = 12
    errors = []
    for dZ in (0.1, 0.03, 0.01):
        e = frac * e_critical(dZ, Z0, psi, factor=EC_FACTOR_G123)
        s = solve_emt(6 + dZ, Z0, e, psi)
        errors.append(abs(s.G / G_asymptotic(dZ, Z0, e, psi, factor=EC_FACTOR_G123) - 1))
    if psi == 0 and frac == 0:  # exact for every dZ (see the test above)
        assert max(errors) < 1e-12
        return
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-2
    # first order in dZ: the error drops about as fast as dZ does
    assert errors[2] < 0.2 * errors[0]


@pytest.mark.parametrize("psi", [0.0, 0.2])
def test_numerical_critical_prestress(psi):
    """e_c of Eqs. (g1)-(g3) -> Z0 dZ^2 / [288 (Z0-6)(1-2Psi)]: half the printed value."""
    Z0 = 12
    ratios = [solve_emt(6 + dZ, Z0, 0.0, psi).e_c / e_critical(dZ, Z0, psi, factor=EC_FACTOR_G123)
              for dZ in (0.1, 0.03, 0.01)]
    assert abs(ratios[-1] - 1) < 3e-3
    assert abs(ratios[-1] - 1) < abs(ratios[0] - 1)
    assert e_critical(0.01, Z0, psi) == pytest.approx(2 * e_critical(0.01, Z0, psi, factor=288))


@pytest.mark.parametrize("Z,Z0,psi", CASES)
def test_no_solution_above_critical_prestress(Z, Z0, psi):
    e_c = solve_emt(Z, Z0, 0.0, psi).e_c
    below = solve_emt(Z, Z0, (1 - 1e-6) * e_c, psi)
    above = solve_emt(Z, Z0, (1 + 1e-6) * e_c, psi)
    assert below.exists and not above.exists
    assert above.e_c == e_c
    assert above.k_par is None and above.G is None  # no numbers, not NaN
    # at the saddle-node the square root vanishes: G is about half its e = 0 value
    if Z - 6 <= 0.1:
        half = below.G / solve_emt(Z, Z0, 0.0, psi).G
        assert half == pytest.approx(0.5, abs=0.05)
    # far above: also beyond the printed e_c
    assert not solve_emt(Z, Z0, 1.1 * e_critical(Z - 6, Z0, psi), psi).exists


def test_printed_critical_prestress_is_twice_that_of_the_equations():
    dZ, Z0 = 0.01, 12
    assert not solve_emt(6 + dZ, Z0, 0.75 * e_critical(dZ, Z0), 0.0).exists


def test_no_rigid_solution_below_isostaticity_or_for_large_psi():
    assert not solve_emt(5.9, 12, 0.0).exists
    assert not solve_emt(6.0, 12, 0.0).exists
    assert not solve_emt(6.3, 8, 0.0, psi=0.5).exists
    assert not solve_emt(6.1, 12, -10.0).exists  # beyond the end of the tension branch


@pytest.mark.parametrize("bad", [dict(Z0=6.0), dict(Z=12.0, Z0=20), dict(Z=8.0, Z0=8.0),
                                 dict(psi=-0.1), dict(psi=1.5), dict(k=0.0), dict(e=np.nan)])
def test_invalid_input_raises(bad):
    args = dict(Z=6.5, Z0=12, e=0.0, psi=0.0, k=1.0) | bad
    with pytest.raises(ValueError):
        solve_emt(**args)


def test_psi_zero_limit_is_continuous():
    for Z, frac in [(6.05, 0.5), (7.0, 0.0), (6.5, -1.0)]:
        e = frac * solve_emt(Z, 12, 0.0).e_c
        a, b = solve_emt(Z, 12, e, 0.0), solve_emt(Z, 12, e, 1e-9)
        for name in ("k_par", "k_perp", "g", "G", "e_c"):
            assert getattr(b, name) == pytest.approx(getattr(a, name), rel=1e-6)
    assert G_asymptotic(0.1, 12, 1e-5, psi=1e-12) == pytest.approx(G_asymptotic(0.1, 12, 1e-5))


def _end_of_tension_branch(Z, Z0, psi):
    """The most negative e with a solution, by bisection on ``exists``."""
    lo, hi = -1e3 * solve_emt(Z, Z0, 0.0, psi).e_c, 0.0
    for _ in range(60):
        m = 0.5 * (lo + hi)
        lo, hi = (lo, m) if solve_emt(Z, Z0, m, psi).exists else (m, hi)
    return hi


@pytest.mark.parametrize("Z,Z0", [(7.0, 9.0), (6.5, 12.0)])
def test_end_of_the_tension_branch_is_continuous_in_psi(Z, Z0):
    """At Psi = 0 the two roots of Eq. (g3) touch where the tension branch ends; for Psi > 0
    they do not, and the branch ends at a saddle-node of e(k_par). The Psi = 0 end is the
    limit of the Psi > 0 ones, and the bisection, which probes the touching point itself,
    never meets an error there."""
    ends = [_end_of_tension_branch(Z, Z0, psi) for psi in (0.0, 1e-8, 1e-6)]
    assert ends[0] < 0.0
    assert ends[1] == pytest.approx(ends[0], rel=1e-3)
    assert abs(ends[2] - ends[0]) > abs(ends[1] - ends[0])  # approached as Psi -> 0
    # the branch's k_par there is where the factors of Eq. (g3) cross, k_par = z / (2 - z)
    z = Z / Z0
    assert solve_emt(Z, Z0, ends[0], 0.0).k_par == pytest.approx(z / (2 - z), rel=1e-6)


@settings(max_examples=50, deadline=None)
@given(dZ=st.floats(0.01, 1.0), Z0=st.floats(7.0, 20.0), frac=st.floats(-3.0, 1.0),
       Pi0=st.floats(1e-3, 1.0))
def test_asymptotic_result_is_eq_G_with_E0(dZ, Z0, frac, Pi0):
    """Supplement: with Psi = 0, E0 = E/[2(Z0-6)] and e/e_c = p/p_c the result is Eq. (eq:G)."""
    e = frac * e_critical(dZ, Z0)
    pc = p_c(6 + dZ, Pi0)
    expected = G_emt(6 + dZ, frac * pc, Pi0, 1 / (2 * (Z0 - 6)))
    assert not np.ma.is_masked(expected)
    # both forms take sqrt(u), u = 1 - e/e_c, from u rounded to ~eps (absolute): near e = e_c
    # the square root amplifies that to eps / sqrt(u) relative (the conditioning, not a bug)
    eps = np.finfo(float).eps
    rel = 1e-12 + 4 * eps / np.sqrt(max(1.0 - frac, eps))
    assert G_asymptotic(dZ, Z0, e) == pytest.approx(float(expected), rel=rel)


def test_G_asymptotic_rejects_no_solution():
    with pytest.raises(ValueError):
        G_asymptotic(0.1, 12, 1.01 * e_critical(0.1, 12))
    with pytest.raises(ValueError):
        G_asymptotic(0.0, 12, 0.0)
    with pytest.raises(ValueError):
        e_critical(0.1, 12, psi=0.5)


def test_main_text_forms():
    Pi0, E0 = 0.0067, 0.0435
    Z = np.array([6.5, 6.5, 6.5, 7.0, 5.5, np.nan])
    p = np.array([0.0, Pi0 * 0.25, 2 * Pi0 * 0.25, -0.01, 0.0, 0.0])
    G = G_emt(Z, p, Pi0, E0)
    assert list(G.mask) == [False, False, True, False, True, True]
    assert np.all(np.isfinite(G.data))
    assert G[0] == pytest.approx(2 * G0(6.5, E0))  # p = 0: twice the bare modulus
    assert G[1] == pytest.approx(G0(6.5, E0))  # marginal stability p = p_c: G = G_0
    assert G[3] > 2 * G0(7.0, E0)  # tension stiffens
    assert list(emt_stable(Z, p, Pi0)) == list(~G.mask)
    assert p_c(7.0, Pi0) == pytest.approx(Pi0) and G0(7.0, E0) == pytest.approx(E0)


@settings(max_examples=50, deadline=None)
@given(dZ=st.floats(0.05, 2.0), x=st.floats(0.0, 1.0))
def test_excess_rigidity_of_emt_lies_on_sqrt(dZ, x):
    Pi0, E0 = 0.0067, 0.0435
    p = (1 - x) * p_c(6 + dZ, Pi0)
    G = G_emt(6 + dZ, p, Pi0, E0)
    xs, ys = excess_rigidity(G.data, 6 + dZ, p, Pi0, E0)
    assert xs == pytest.approx(x, abs=1e-12)
    # compare y^2 with x: sqrt turns a round-off of 1e-16 in x into ~1e-8 in y near x = 0
    assert ys**2 == pytest.approx(x, abs=1e-12)
    assert ys >= 0


def test_excess_rigidity_undefined_below_isostaticity():
    x, y = excess_rigidity([0.1, np.nan, 0.1], [5.0, 7.0, 7.0], [0.0, 0.0, 0.0], 1.0, 1.0)
    assert np.isnan(x[0]) and np.isnan(y[0]) and np.isnan(y[1]) and x[1] == 1.0
    assert y[2] == pytest.approx(-0.9)


def test_collapse_quality():
    x = np.array([0.0, 0.25, 0.5, 1.0, 1.5, -0.2, 0.3])
    y = np.sqrt(np.clip(x, 0, None)) + 0.1
    y[-1] = np.nan
    y[4] += 0.3  # a state under tension (x > 1, p < 0) off the line by 0.4
    rms, n = collapse_quality(x, y)
    assert n == 4 and rms == pytest.approx(0.1)
    # every EMT-stable point (x >= 0), p < 0 included
    rms, n = collapse_quality(x, y, x_max=np.inf)
    assert n == 5 and rms == pytest.approx(np.sqrt((4 * 0.1**2 + 0.4**2) / 5))
    assert collapse_quality(x[:4], np.sqrt(x[:4])) == (0.0, 4)
    with pytest.raises(ValueError, match="0 <= x <= 1"):
        collapse_quality([2.0, -1.0], [1.0, 1.0])
    with pytest.raises(ValueError):
        collapse_quality([-2.0, -1.0], [1.0, 1.0], x_max=np.inf)


def test_fit_marginal_recovers_known_prefactors():
    rng = np.random.default_rng(7)
    Pi0, E0 = 0.0067, 0.0435
    Z = 6 + rng.uniform(0.02, 1.5, 400)
    dZ = Z - 6
    p = Pi0 * dZ**2 * (1 + 0.03 * rng.standard_normal(Z.size))
    G = E0 * dZ * (1 + 0.03 * rng.standard_normal(Z.size))
    G[::3] = np.nan  # G not measured at every state
    fPi0, fE0, info = fit_marginal(Z, p, G)
    inside = dZ < 1.0
    assert info["n_p"] == inside.sum()
    assert info["n_G"] == (inside & np.isfinite(G)).sum()
    assert abs(fPi0 - Pi0) < 4 * info["Pi0_se"] and abs(fPi0 / Pi0 - 1) < 0.01
    assert abs(fE0 - E0) < 4 * info["E0_se"] and abs(fE0 / E0 - 1) < 0.01
    assert 0 < info["Pi0_se"] < 0.01 * Pi0 and 0 < info["E0_se"] < 0.01 * E0


def test_fit_marginal_exact_data_and_window():
    Z = np.array([5.5, 6.2, 6.5, 6.9, 7.5, 8.0])
    p = 0.01 * (Z - 6) ** 2
    p[-1] = 99.0  # outside dZ_max: must be ignored
    fPi0, fE0, info = fit_marginal(Z, p, 0.05 * (Z - 6))
    assert fPi0 == pytest.approx(0.01, rel=1e-12) and fE0 == pytest.approx(0.05, rel=1e-12)
    assert info["n_p"] == 3 and info["Pi0_se"] == pytest.approx(0, abs=1e-15)


def test_fit_marginal_rejects_too_few_points():
    with pytest.raises(ValueError, match="usable points for p"):
        fit_marginal([5.0, 6.5, 7.5], [0.0, 0.01, 0.02], [0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match="usable points for G"):
        fit_marginal([6.2, 6.5, 6.7], [0.001, 0.002, 0.003], [np.nan, 0.1, np.nan])


def test_fit_marginal_is_least_squares_through_the_origin_with_its_standard_error():
    """Against scipy.optimize.curve_fit of data = c * basis (its covariance from the residual
    variance with n - 1 degrees of freedom): additive noise on p and G, so the least-squares
    slope differs from other estimators (e.g. the mean of data / basis, dominated by the
    states closest to isostaticity)."""
    from scipy.optimize import curve_fit
    rng = np.random.default_rng(3)
    Z = 6 + rng.uniform(0.02, 0.98, 60)
    dZ = Z - 6
    p = 0.0067 * dZ**2 + 2e-4 * rng.standard_normal(Z.size)
    G = 0.0435 * dZ + 2e-3 * rng.standard_normal(Z.size)
    Pi0, E0, info = fit_marginal(Z, p, G)
    for got, se, basis, data in ((Pi0, info["Pi0_se"], dZ**2, p), (E0, info["E0_se"], dZ, G)):
        c, cov = curve_fit(lambda b, k: k * b, basis, data, p0=[1.0])
        assert got == pytest.approx(c[0], rel=1e-9)
        assert se == pytest.approx(np.sqrt(cov[0, 0]), rel=1e-6)
        assert abs(np.mean(data / basis) / c[0] - 1) > 0.01  # the estimators differ here
