"""Case 1: the edge of jamming, p from 1e-8 to 1e-6 (repulsive spheres, alpha = 0).

Packings are made by decompressing a relaxed packing with ``engine.relax`` (hardcases.edge_of_jamming).
Invariants: p, Z, G finite; the non-rattler network is at least isostatic (a packing with p > 0
needs N_c >= 3 (N' - 1) + 1 contacts); the stressed Hessian without rattlers has exactly the three
translational zero modes and is otherwise positive (mechanically stable); G <= G_affine
(non-affine relaxation can only lower the modulus) and G >= 0 up to the finite-size shear
instability; G agrees with an independent linear-response computation; the solve's residual is
small. N = 64 by default; two N = 256 packings in the slow run.
"""

import numpy as np
import pytest

import engine
from engine.elasticity import shear_modulus_details
from engine.observables import net_forces

from hardcases import edge_of_jamming

TARGETS = (1e-6, 1e-7, 2e-8)


@pytest.fixture(scope="module", params=[(64, 3), pytest.param((256, 1), marks=pytest.mark.slow),
                                        pytest.param((256, 2), marks=pytest.mark.slow)],
                ids=["N64", "N256a", "N256b"])
def edge(request):
    N, seed = request.param
    return edge_of_jamming(N=N, seed=seed, p_targets=TARGETS)


@pytest.mark.parametrize("target", TARGETS)
def test_pressure_in_window_and_at_rest(edge, target):
    pk = edge[target]
    p = engine.pressure(pk)
    assert np.isfinite(p) and target <= p <= 10 * target
    assert 1e-8 <= p <= 1e-5
    F = net_forces(pk)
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
    """G finite with a clean solve; G >= 0 up to the finite-size shear instability.

    A packing stable at fixed box can still be unstable to a shear direction when p N^2 <~ 1
    (Dagois-Bohy et al., PRL 109, 095703 (2012)): the N = 256, seed 2 packing at p ~ 3e-6 has
    G_xy = -0.0040 (1.7% of its affine value), confirmed by the independent computation below.
    So G may be negative by a few per cent of G_affine; solver garbage would be O(G_affine).
    """
    m = shear_modulus_details(edge[target], equilibrium_tol=1e-6)
    assert np.isfinite(m.value) and np.isfinite(m.residual) and np.isfinite(m.affine)
    assert m.residual < 1e-8
    assert m.affine > 0.1  # the affine (Born) modulus stays O(1) at jamming
    assert -0.05 * m.affine <= m.value <= m.affine * (1 + 1e-9)
    # G vanishes at jamming: far below its value at p ~ 1e-2 (~0.05 for these packings)
    assert abs(m.value) < 1e-2


def independent_G(pk, h=1e-10):
    """Xi . M^+ Xi / V, the non-affine part of G, by a second route: the rattlers are deleted
    from the packing; Xi comes from central differences of the observables' net forces under the
    affine shear x -> x + h y (positions and Lees–Edwards strain); M^+ is the pseudo-inverse of
    the dense Hessian. h = 1e-10 is below the smallest overlap of the network (~1e-9 here), so no
    contact opens or closes within the difference; rattlers go because one can touch the network
    with an overlap of 1e-12."""
    rat = engine.contacts(pk).rattler
    q = engine.Packing(pk.positions[~rat], pk.L, pk.alpha, pk.strain)

    def sheared(g):
        x = q.positions.copy()
        x[:, 0] += g * x[:, 1]
        return q.with_(positions=x, strain=q.strain + g)
    dF = ((net_forces(sheared(h)) - net_forces(sheared(-h))) / (2 * h)).ravel()
    H = engine.hessian(q).toarray()
    u = np.linalg.lstsq(H, dF, rcond=1e-10)[0]
    return dF @ u / q.volume


@pytest.mark.parametrize("target", TARGETS)
def test_G_agrees_with_an_independent_linear_response(edge, target):
    """The sign and size of G: engine (sparse LU, rattlers removed, one particle pinned) against
    finite-difference Xi and a dense pseudo-inverse (independent_G). (The quasistatic route is no check here:
    its linear regime needs gamma0 << overlap * lambda_min / |Xi| ~ 1e-10 at these pressures.)"""
    pk = edge[target]
    m = shear_modulus_details(pk)
    G = m.affine - independent_G(pk)
    assert G == pytest.approx(m.value, abs=3e-6 * m.affine)
