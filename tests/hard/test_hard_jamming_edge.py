"""Case 1: the edge of jamming, p from 1e-8 to 1e-6 (repulsive spheres, alpha = 0).

Packings are made by decompressing a relaxed packing with ``engine.relax`` (hardcases.edge_of_jamming).
Invariants: p, Z, G finite; the non-rattler network is at least isostatic (a packing with p > 0
needs N_c >= 3 (N' - 1) + 1 contacts); the stressed Hessian without rattlers has exactly the three
translational zero modes and is otherwise positive (mechanically stable); 0 <= G <= G_affine
(non-affine relaxation can only lower the modulus); the Hessian solve's residual is small.
"""

import numpy as np
import pytest

import engine
from engine.elasticity import shear_modulus_details

from hardcases import edge_of_jamming

TARGETS = (1e-6, 1e-7, 2e-8)


@pytest.fixture(scope="module")
def edge():
    return edge_of_jamming(N=64, seed=3, p_targets=TARGETS)


@pytest.mark.parametrize("target", TARGETS)
def test_pressure_in_window_and_at_rest(edge, target):
    pk = edge[target]
    p = engine.pressure(pk)
    assert np.isfinite(p) and target <= p <= 10 * target
    assert 1e-8 <= p <= 1e-5
    F = engine.observables.net_forces(pk)
    # force balance well below the contact force scale (which is ~ p)
    assert np.sqrt(np.max(np.einsum("ij,ij->i", F, F))) < 1e-3 * p


@pytest.mark.parametrize("target", TARGETS)
def test_contact_network_is_at_least_isostatic(edge, target):
    c = engine.contacts(edge[target])
    n_nr = edge[target].N - c.n_rattlers
    assert np.isfinite(c.Z) and c.rigid
    assert c.pairs.shape[0] >= 3 * (n_nr - 1) + 1
    # and close to it: at p ~ 1e-7 the excess coordination is a handful of contacts at most
    assert c.Z - 6.0 < 0.5


@pytest.mark.parametrize("target", TARGETS)
def test_hessian_stable_with_three_zero_modes(edge, target):
    pk = edge[target]
    H = engine.hessian(pk, stressed=True, remove_rattlers=True).toarray()
    assert np.all(np.isfinite(H))
    np.testing.assert_allclose(H, H.T, atol=1e-14)
    w = np.linalg.eigvalsh(H)
    scale = w[-1]
    assert np.all(np.abs(w[:3]) < 1e-10 * scale)
    assert w[3] > 1e-8 * scale  # no floppy or unstable mode beyond the translations


@pytest.mark.parametrize("target", TARGETS)
def test_linear_response_G_finite_small_residual(edge, target):
    """G finite with a clean solve, and G >= 0 up to the finite-size shear instability.

    A packing stable at fixed box can still be unstable to one shear direction when N is small
    and p -> 0 (Dagois-Bohy et al., PRL 109, 095703 (2012)); seed 3 has such a state at p ~ 3e-6
    (G_xy = -4.3e-5, confirmed by the quasistatic route in the slow test below). So G_xy may be
    negative, but only by a tiny fraction of its affine value; solver garbage would be O(G_affine).
    """
    m = shear_modulus_details(edge[target], equilibrium_tol=1e-6)
    assert np.isfinite(m.value) and np.isfinite(m.residual) and np.isfinite(m.affine)
    assert m.residual < 1e-8
    assert m.affine > 0.1  # the affine (Born) modulus stays O(1) at jamming
    assert -1e-3 * m.affine <= m.value <= m.affine * (1 + 1e-9)
    # G vanishes at jamming: far below its value at p ~ 1e-2 (~0.05 for these packings)
    assert abs(m.value) < 5e-3


@pytest.mark.parametrize("target", TARGETS)
def test_plane_averaged_G_nonnegative(edge, target):
    """The mean over the xy, xz and yz shear planes is >= 0 (the isotropic part is stable)."""
    G = engine.shear_modulus(edge[target], planes="all")
    assert np.isfinite(G) and G >= 0.0


@pytest.mark.slow
@pytest.mark.parametrize("target", TARGETS)
def test_linear_response_matches_quasistatic_including_sign(edge, target):
    """Independent route: central difference of sigma_xy over +-gamma0 relaxed at fixed strain."""
    pk = edge[target]
    g0 = 1e-3 * engine.pressure(pk)  # far below the strain that changes a contact
    q = shear_modulus_details(pk, "quasistatic", gamma0=g0, force_tol=1e-7 * g0)
    m = shear_modulus_details(pk)
    assert q.residual < 0.05
    assert np.sign(q.value) == np.sign(m.value)
    assert abs(q.value - m.value) < 0.01 * abs(m.value)
