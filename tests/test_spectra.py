"""vDOS of M and M_un, the area S, and g(r)."""

import numpy as np
import pytest

import engine
from engine import spectra, structure
from engine.box import min_image_array

FCC_PHI_CLOSE = np.pi / (3 * np.sqrt(2))


def fcc(alpha, r0, cells=3):
    return engine.lattice_packing("fcc", cells, FCC_PHI_CLOSE * ((1 - alpha) / r0) ** 3, alpha)


def labelled(ds):
    for name in list(ds.data_vars) + list(ds.coords):
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs, name


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_vdos_is_normalised_and_counts_modes(jammed, alpha):
    pk = jammed(alpha=alpha)
    ds = engine.vdos(pk)
    labelled(ds)
    n = 3 * (pk.N - engine.contacts(pk).n_rattlers)
    width = ds.omega_upper - ds.omega_lower
    for m in ("M", "Mun"):
        assert float((ds[f"D_{m}"] * width).sum()) == pytest.approx(1.0, abs=1e-12)
        assert int(ds[f"n_zero_{m}"]) == 3
        assert int(ds[f"n_negative_{m}"]) == 0
        assert int(ds[f"n_outside_{m}"]) == 0
        assert int(ds[f"n_modes_{m}"]) == n - 3
    e = ds.omega_edges.values
    assert np.allclose(np.diff(np.log(e)), np.log(e[1] / e[0]))
    assert np.allclose(ds.omega, np.sqrt(e[:-1] * e[1:]))
    assert ds.sizes["omega"] == 60


def test_vdos_histogram_matches_the_eigenvalues(jammed):
    pk = jammed(alpha=0.0)
    lam = np.linalg.eigvalsh(engine.hessian(pk, remove_rattlers=True).toarray())
    w = np.sqrt(lam[3:])
    ds = engine.vdos(pk, bins=20, omega_min=w.min() * 0.99, omega_max=w.max() * 1.01)
    counts = ds.D_M * (ds.omega_upper - ds.omega_lower) * int(ds.n_modes_M)
    assert np.allclose(counts, np.histogram(w, ds.omega_edges.values)[0])


def test_S_vanishes_for_identical_spectra():
    lam = np.concatenate([[0.0, 1e-17, -1e-16], np.random.default_rng(0).uniform(1e-4, 10, 300)])
    ds = spectra.from_eigenvalues(lam, lam)
    assert float(ds.S) == 0.0 and float(ds.S_modes) == 0.0
    assert int(ds.n_zero_M) == 3


def test_S_vanishes_when_every_pair_force_is_zero():
    """FCC at r0 = 1 - 2 alpha: twelve stiff contacts per particle, each carrying f = 0, so the
    stress term of M vanishes and M = M_un (to round-off in r0)."""
    pk = fcc(0.1, 0.8)
    # the crystal's degenerate frequencies include omega = 1 exactly, an edge of the default
    # bins (10^(k/12 - 4)): 47 bins keep every edge away from them
    ds = engine.vdos(pk, bins=47, remove_rattlers=False)
    assert np.allclose(ds.D_M, ds.D_Mun)
    assert abs(float(ds.S)) < 1e-12 and abs(float(ds.S_modes)) < 1e-10
    assert int(ds.n_zero_M) == 3 and int(ds.n_negative_M) == 0


def test_S_sign_follows_the_prestress(jammed):
    """Compression (f > 0) makes the stress term negative semi-definite, so every eigenvalue of M
    is below that of M_un (Weyl) and S > 0 (the seed's excess of soft modes); tension (an FCC
    crystal in the stabilising attractive regime) gives S < 0."""
    pk = jammed(alpha=0.0)
    lam = spectra.eigenvalues(pk, True)
    lam_un = spectra.eigenvalues(pk, False)
    assert np.all(lam[3:] <= lam_un[3:] + 1e-12)
    ds = spectra.from_eigenvalues(lam, lam_un, bins=400)
    assert float(ds.S) > 0 and float(ds.S_modes) > 0
    assert float(ds.S) == pytest.approx(float(ds.S_modes), rel=0.05)
    tense = engine.vdos(fcc(0.1, 0.85))
    assert float(tense.S) < 0 and float(tense.S_modes) < 0


def test_unstable_modes_are_counted():
    """FCC in the locally destabilising regime (s = -1): negative eigenvalues."""
    ds = engine.vdos(fcc(0.1, 0.95), remove_rattlers=False)
    assert int(ds.n_negative_M) > 0
    assert int(ds.n_modes_M) + int(ds.n_zero_M) + int(ds.n_negative_M) == 3 * 108


def test_vdos_validates():
    pk = fcc(0.0, 0.97)
    with pytest.raises(ValueError, match="omega_min"):
        engine.vdos(pk, omega_min=1.0, omega_max=0.5)
    with pytest.raises(ValueError, match="bins"):
        engine.vdos(pk, bins=0)


# --- g(r) --------------------------------------------------------------------------------------

def ideal_gas(N, L, strain=0.0, seed=0):
    x = np.random.default_rng(seed).random((N, 3)) * L
    return engine.Packing(x, L, 0.0, strain)


@pytest.mark.parametrize("strain", [0.0, 0.3])
def test_gr_of_ideal_gas_is_one(strain):
    pk = ideal_gas(4000, 10.0, strain)
    ds = engine.pair_distribution(pk, bins=30, r_max=3.0)
    labelled(ds)
    expected = 0.5 * pk.N * (pk.N - 1) * (
        4 * np.pi / 3 * (ds.r_upper**3 - ds.r_lower**3) / pk.volume)
    z = (ds.gr_counts - expected) / np.sqrt(expected)
    assert float(np.abs(z).max()) < 5.0
    far = ds.gr.where(ds.r > 1.0, drop=True)
    assert float(far.mean()) == pytest.approx(1.0, abs=0.01)


def test_gr_counts_agree_with_brute_force_under_lees_edwards():
    pk = ideal_gas(600, 10.0, strain=0.41, seed=2)
    i, j = np.triu_indices(pk.N, 1)
    r = np.linalg.norm(min_image_array(pk.positions[i] - pk.positions[j], pk.L, pk.strain), axis=1)
    ref = np.histogram(r[r < 3.0], bins=np.linspace(0, 3.0, 51))[0]
    for method in ("cells", "all"):
        ds = structure.pair_distribution(pk, bins=50, r_max=3.0, method=method)
        assert np.array_equal(ds.gr_counts.values, ref)


def test_gr_of_fcc_has_twelve_neighbours_and_regime_attributes():
    alpha, r0 = 0.01, 0.985
    pk = fcc(alpha, r0, cells=4)
    ds = engine.pair_distribution(pk, bins=100, r_max=1.5)
    k = int(np.searchsorted(ds.r_upper.values, r0))
    # pairs i < j: 12/2 nearest neighbours at r0 and 6/2 second neighbours at sqrt2 r0 < 1.5
    assert int(ds.gr_counts[k]) == 6 * pk.N and int(ds.gr_counts.sum()) == 9 * pk.N
    assert int(ds.gr_counts.where(ds.r < 1.2).sum()) == 6 * pk.N
    assert ds.attrs["r_repulsive"] == pytest.approx(1 - 2 * alpha)
    assert ds.attrs["r_stabilising"] == pytest.approx(1 - alpha)
    assert ds.attrs["r_cutoff"] == 1.0


def test_gr_refuses_r_max_beyond_half_the_box():
    pk = ideal_gas(100, 5.0)
    with pytest.raises(ValueError, match="L/2"):
        engine.pair_distribution(pk, r_max=2.5)
    ds = engine.pair_distribution(pk, r_max=2.49, bins=10)
    assert ds.sizes["r"] == 10
    # the default r_max: 3, or just below L/2 in a smaller box; with the same counts as given
    ds = engine.pair_distribution(pk, bins=10)
    assert 2.5 - 1e-12 < ds.r_upper[-1] < 2.5
    assert np.array_equal(
        ds.gr_counts, engine.pair_distribution(pk, bins=10, r_max=2.5 - 1e-12).gr_counts)
    big = ideal_gas(100, 6.5)
    assert engine.pair_distribution(big, bins=10).r_upper[-1] == structure.R_MAX_DEFAULT == 3.0


def test_vdos_refuses_a_packing_out_of_equilibrium():
    """The Hessian's spectrum describes vibrations about a minimum: an unrelaxed packing is
    refused as the moduli refuse it (it once gave an empty or a negative spectrum silently)."""
    pk = engine.random_packing(64, 0.3, 1, 0.001).rescaled(0.7)
    with pytest.raises(ValueError, match="not in mechanical equilibrium"):
        engine.vdos(pk)
    engine.vdos(pk, equilibrium_tol=None)  # the check can be waived: no error


def test_S_of_two_single_frequency_spectra_is_analytic():
    """M with every mode at omega_1, M_un with every mode at omega_2: on log bins of ratio q
    each D is 1/(width of its bin) in one bin, so S = ln q / (q - 1) (1/a_1 - 1/a_2) with a_c
    the lower edge of the bin holding omega_c, and S_modes = 1/omega_1 - 1/omega_2."""
    w1, w2, n = 0.3, 2.0, 60
    lam_M = np.concatenate([[0.0, 0.0, 0.0], np.full(n, w1**2)])
    lam_Mun = np.concatenate([[0.0, 0.0, 0.0], np.full(n, w2**2)])
    ds = spectra.from_eigenvalues(lam_M, lam_Mun, bins=10, omega_min=0.1, omega_max=10.0)
    q = 10.0 ** (2 / 10)
    a1 = 0.1 * q ** np.floor(np.log(w1 / 0.1) / np.log(q))
    a2 = 0.1 * q ** np.floor(np.log(w2 / 0.1) / np.log(q))
    assert float(ds.S) == pytest.approx(np.log(q) / (q - 1) * (1 / a1 - 1 / a2), rel=1e-12)
    assert float(ds.S_modes) == pytest.approx(1 / w1 - 1 / w2, rel=1e-12)
    assert int(ds.n_modes_M) == n and int(ds.n_zero_M) == 3


def test_modes_outside_the_range_stay_in_the_normalisation():
    """n modes of M: n_in at omega_1 inside [omega_min, omega_max], the rest at 20 > omega_max;
    M_un: all n at omega_2. D counts per mode of the whole spectrum (module docstring), so
    int D_M d omega = n_in / n, S_modes = (n_in / n) / omega_1 - 1 / omega_2, and S (one bin each,
    of lower edge a_c, ratio q) = ln q / (q - 1) [(n_in / n) / a_1 - 1 / a_2]."""
    w1, w2, n, n_in = 0.3, 2.0, 60, 45
    lam_M = np.concatenate([[0.0] * 3, np.full(n_in, w1**2), np.full(n - n_in, 20.0**2)])
    lam_Mun = np.concatenate([[0.0] * 3, np.full(n, w2**2)])
    ds = spectra.from_eigenvalues(lam_M, lam_Mun, bins=10, omega_min=0.1, omega_max=10.0)
    assert int(ds.n_modes_M) == n and int(ds.n_outside_M) == n - n_in
    width = ds.omega_upper - ds.omega_lower
    assert float((ds.D_M * width).sum()) == pytest.approx(n_in / n, rel=1e-12)
    assert float((ds.D_Mun * width).sum()) == pytest.approx(1.0, rel=1e-12)
    assert float(ds.S_modes) == pytest.approx(n_in / n / w1 - 1 / w2, rel=1e-12)
    q = 10.0 ** (2 / 10)
    a1 = 0.1 * q ** np.floor(np.log(w1 / 0.1) / np.log(q))
    a2 = 0.1 * q ** np.floor(np.log(w2 / 0.1) / np.log(q))
    assert float(ds.S) == pytest.approx(np.log(q) / (q - 1) * (n_in / n / a1 - 1 / a2), rel=1e-12)


@pytest.mark.parametrize("scale", [1e-9, 1.0, 1e6])
def test_mode_classification_is_relative_to_the_spectrum(scale):
    """Zero modes are |lambda| <= zero_tol max|lambda| (module docstring): the counts of a
    spectrum do not change when every eigenvalue is scaled (a stiffness k != 1, or a soft
    packing with max lambda << 1)."""
    lam = np.concatenate([[1e-15, -2e-15, 3e-16, -0.5],
                          np.random.default_rng(1).uniform(1e-3, 4.0, 200)])
    w, nz, nneg = spectra.classify(scale * lam)
    assert (w.size, nz, nneg) == (200, 3, 1)
    np.testing.assert_allclose(w, np.sqrt(scale * lam[4:]), rtol=1e-12)


def test_gr_of_a_few_ideal_gas_points_is_one():
    """g normalises by the N (N - 1) / 2 pairs of the box: for N = 5 uniform points, averaged
    over 2000 boxes, the pair count within r_max is 1 per expected ideal-gas pair to within
    its Poisson error (~1.5 %); N^2 / 2 pairs would give 0.8."""
    rng = np.random.default_rng(11)
    N, L, r_max, boxes = 5, 8.0, 3.0, 2000
    g = np.zeros(3)
    for _ in range(boxes):
        pk = engine.Packing(rng.random((N, 3)) * L, L)
        g += engine.pair_distribution(pk, bins=3, r_max=r_max).gr.values / boxes
    shell = np.diff(np.linspace(0, r_max, 4) ** 3)
    g_mean = float(np.sum(g * shell) / shell.sum())  # g over the whole sphere r < r_max
    assert g_mean == pytest.approx(1.0, abs=0.06)


def test_gr_coordinate_is_the_bin_centre_at_the_fcc_peak():
    """FCC with nearest neighbours at r0 a quarter of a bin above a bin's lower edge: the
    r coordinate of the bin holding every nearest-neighbour pair lies within half a bin of r0."""
    h = 0.015
    r0 = 65 * h + 0.25 * h          # bins of width 0.015 on [0, 1.5)
    alpha = 0.01
    pk = engine.lattice_packing("fcc", 4, FCC_PHI_CLOSE * ((1 - alpha) / r0) ** 3, alpha)
    ds = engine.pair_distribution(pk, bins=100, r_max=1.5)
    k = int(np.argmax(ds.gr_counts.values))
    assert int(ds.gr_counts[k]) == 6 * pk.N
    assert abs(float(ds.r[k]) - r0) <= h / 2
