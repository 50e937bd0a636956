"""Case 9: results independent of particle ordering (Packing.relabelled(perm)).

Statics of one configuration (p, sigma_xy, Z, rattlers, Psi, U, G, K, the Hessian spectrum, the
neighbour list) must agree to 1e-10 relative under any relabelling; a relaxation from the same
perturbed configuration must reach the same state. The MD path is not compared step by step:
summation order changes round-off, which a chaotic gas amplifies (DESIGN.md asks only for
physics-level agreement there).
"""

import numpy as np
import pytest

import engine
from engine.neighbours import build, pairs_of

from hardcases import edge_of_jamming, rel

TOL = 1e-10


@pytest.fixture(scope="module")
def packings():
    out = {}
    for alpha in (0.0, 1e-3, 0.1):
        pk = engine.random_packing(128, 0.3, 21, alpha).rescaled(0.68)
        out[alpha] = engine.relax(pk, force_tol=1e-12, time_max=1e4)
    out["edge"] = edge_of_jamming(N=64, seed=3, p_targets=(1e-6, 1e-7, 2e-8))[1e-7]
    return out


def statics(pk):
    c = engine.contacts(pk)
    return dict(p=engine.pressure(pk), sxy=engine.shear_stress(pk), Z=c.Z, nr=c.n_rattlers,
                psi=c.psi, U=engine.potential_energy(pk), G=engine.shear_modulus(pk),
                Gall=engine.shear_modulus(pk, planes="all"), K=engine.bulk_modulus(pk))


PERMS = ["reverse", "random", "swap01", "roll"]


def perm_of(kind, N, seed=0):
    if kind == "reverse":
        return np.arange(N)[::-1].copy()
    if kind == "random":
        return np.random.default_rng(seed).permutation(N)
    if kind == "swap01":
        p = np.arange(N)
        p[[0, 1]] = p[[1, 0]]
        return p
    return np.roll(np.arange(N), 7)


@pytest.mark.parametrize("which", [0.0, 1e-3, 0.1, "edge"])
@pytest.mark.parametrize("kind", PERMS)
def test_statics_invariant_under_relabelling(packings, which, kind):
    pk = packings[which]
    perm = perm_of(kind, pk.N)
    a, b = statics(pk), statics(pk.relabelled(perm))
    for k in a:
        assert rel(a[k], b[k]) < TOL, (k, a[k], b[k])
    assert a["nr"] == b["nr"] and a["Z"] == b["Z"]


@pytest.mark.parametrize("which", [0.0, 0.1, "edge"])
def test_contact_network_and_rattlers_map_through_the_permutation(packings, which):
    pk = packings[which]
    perm = perm_of("random", pk.N, seed=5)
    q = pk.relabelled(perm)
    ca, cb = engine.contacts(pk), engine.contacts(q)
    np.testing.assert_array_equal(cb.rattler, ca.rattler[perm])
    to_old = perm  # new index k is old particle perm[k]
    mapped = {tuple(sorted((int(to_old[i]), int(to_old[j])))) for i, j in cb.pairs}
    assert mapped == {tuple(sorted(map(int, p))) for p in ca.pairs}
    sa, na = build(pk.positions, pk.L, pk.strain, 1.2)
    sb, nb = build(q.positions, q.L, q.strain, 1.2)
    la = pairs_of(sa, na)
    lb = {tuple(sorted((int(to_old[i]), int(to_old[j])))) for i, j in pairs_of(sb, nb)}
    assert lb == la


@pytest.mark.parametrize("which", [0.0, 0.1, "edge"])
def test_hessian_spectrum_invariant(packings, which):
    pk = packings[which]
    q = pk.relabelled(perm_of("random", pk.N, seed=9))
    wa = np.linalg.eigvalsh(engine.hessian(pk).toarray())
    wb = np.linalg.eigvalsh(engine.hessian(q).toarray())
    np.testing.assert_allclose(wb, wa, atol=1e-12 * wa.max())


@pytest.mark.parametrize("alpha", [0.0, 0.1])
def test_relaxation_from_same_perturbed_state_reaches_same_minimum(packings, alpha):
    pk = packings[alpha]
    rng = np.random.default_rng(3)
    start = pk.with_(positions=(pk.positions + 1e-3 * rng.standard_normal(pk.positions.shape))
                     % pk.L)
    perm = perm_of("random", pk.N, seed=11)
    a = engine.relax(start, force_tol=1e-13, time_max=1e4)
    b = engine.relax(start.relabelled(perm), force_tol=1e-13, time_max=1e4)
    sa, sb = statics(a), statics(b)
    for k in ("p", "Z", "G", "U", "nr"):
        assert rel(sa[k], sb[k]) < TOL, (k, sa[k], sb[k])
    d = b.positions - a.positions[perm]
    d -= np.round(d / a.L) * a.L
    assert np.abs(d).max() < 1e-9
