"""The Hessian M (seed Eq. M) and M_un (Eq. Mun) against finite differences and exact properties."""

import numpy as np
import pytest

import engine
from engine.dynamic_moduli import sheared_copy
from engine.observables import net_forces, pairs_within_cutoff


def kink_free_configuration(N, L, alpha, strain, margin=1e-3, r_min=0.05, seed=0):
    """Uniform random points (overlaps allowed) whose pairs are all >= margin from the kinks of
    the force law (r = 1 - alpha and r = 1) and not closer than r_min, so that a central
    difference of the forces with a small step never crosses a kink."""
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        x = rng.random((N, 3)) * L
        pk = engine.Packing(x, L, alpha, strain)
        r = pairs_within_cutoff(pk, cutoff=1.0 + 2 * margin).r
        kinks = np.array([1.0 - alpha, 1.0])
        if np.min(np.abs(r[:, None] - kinks[None])) > margin and r.min() > r_min:
            return pk
    raise RuntimeError("no kink-free configuration found")


def fd_jacobian(pk, h=1e-6):
    """-dF/dx by central differences of ``net_forces`` (3N x 3N)."""
    n = 3 * pk.N
    J = np.empty((n, n))
    for k in range(n):
        xp, xm = pk.positions.copy(), pk.positions.copy()
        xp.flat[k] += h
        xm.flat[k] -= h
        Fp = net_forces(pk.with_(positions=xp)).ravel()
        Fm = net_forces(pk.with_(positions=xm)).ravel()
        J[:, k] = -(Fp - Fm) / (2 * h)
    return J


@pytest.mark.parametrize("alpha, strain", [(0.0, 0.0), (0.1, 0.0), (0.1, 0.37), (0.001, -0.2)])
def test_hessian_is_minus_the_force_jacobian(alpha, strain):
    """All three regimes of the force law (alpha = 0.1 gives wide attractive ranges), with and
    without a Lees–Edwards strain; the configuration is far from equilibrium, so the stress term
    matters."""
    pk = kink_free_configuration(40, 4.0, alpha, strain, seed=int(100 * alpha) + 7)
    r = pairs_within_cutoff(pk).r
    assert r.size > 30
    if alpha > 0.01:
        assert np.any(r < 1 - 2 * alpha) and np.any((r > 1 - 2 * alpha) & (r < 1 - alpha))
        assert np.any((r > 1 - alpha) & (r < 1))
    M = engine.hessian(pk).toarray()
    J = fd_jacobian(pk)
    assert np.max(np.abs(M - J)) < 1e-6
    assert np.max(np.abs(M)) > 0.5


@pytest.mark.parametrize("alpha", [0.0, 0.1])
def test_unstressed_hessian_is_the_stiffness_term(alpha):
    """<u|M_un|u> = sum s_ij (n_ij . (u_i - u_j))^2 and <u|M - M_un|u> the tension term."""
    pk = kink_free_configuration(40, 4.0, alpha, 0.1, seed=3)
    p = pairs_within_cutoff(pk)
    n = p.sep / p.r[:, None]
    u = np.random.default_rng(1).normal(size=(pk.N, 3))
    du = u[p.i] - u[p.j]
    un = np.einsum("ka,ka->k", n, du)
    s = engine.stiffness_sign(p.r, alpha)
    f = engine.pair_force(p.r, alpha)
    expected_un = np.sum(s * un**2)
    expected_stress = -np.sum(f / p.r * (np.einsum("ka,ka->k", du, du) - un**2))
    Mun = engine.hessian(pk, stressed=False)
    M = engine.hessian(pk)
    assert u.ravel() @ (Mun @ u.ravel()) == pytest.approx(expected_un, rel=1e-12)
    assert u.ravel() @ ((M - Mun) @ u.ravel()) == pytest.approx(expected_stress, rel=1e-12)


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_hessian_symmetric_with_translation_zero_modes(jammed, alpha):
    pk = jammed(alpha=alpha)
    for stressed in (True, False):
        M = engine.hessian(pk, stressed=stressed)
        assert M.shape == (3 * pk.N, 3 * pk.N)
        assert abs(M - M.T).max() <= 1e-14 * abs(M).max()  # diagonal sums in another order
        for a in range(3):
            t = np.zeros((pk.N, 3))
            t[:, a] = 1.0
            assert np.max(np.abs(M @ t.ravel())) < 1e-12


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_relaxed_packing_is_stable(jammed, alpha):
    """A relaxed jammed packing: M (rattlers removed) has no negative eigenvalue beyond round-off
    and exactly the three translations as zero modes."""
    pk = jammed(alpha=alpha)
    lam = np.linalg.eigvalsh(engine.hessian(pk, remove_rattlers=True).toarray())
    tol = 1e-10 * lam.max()
    assert lam.min() > -tol
    assert np.sum(lam < tol) == 3
    assert lam[3] > 1e3 * tol


def test_rattler_removal_drops_rows_and_pairs(jammed):
    """Delete all but two contact partners of particle 0 (and one of particle 1): the iterative
    rule makes rattlers; the reduced Hessian has 3 (N - n_rattlers) rows and equals the Hessian of
    the packing without the rattler particles."""
    pk0 = jammed(alpha=0.0)
    p = pairs_within_cutoff(pk0)
    partners = np.concatenate([p.j[p.i == 0], p.i[p.j == 0]])
    drop = set(partners[2:].tolist())
    keep_idx = np.array([k for k in range(pk0.N) if k not in drop])
    pk = pk0.with_(positions=pk0.positions[keep_idx], velocities=None)
    c = engine.contacts(pk)
    assert c.n_rattlers >= 1 and c.rattler[0]
    M = engine.hessian(pk, remove_rattlers=True)
    assert M.shape == (3 * (pk.N - c.n_rattlers),) * 2
    sub = pk.with_(positions=pk.positions[~c.rattler], velocities=None)
    assert abs(M - engine.hessian(sub)).max() < 1e-13
    assert engine.hessian(pk).shape == (3 * pk.N,) * 2


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_affine_shear_curvature_is_second_derivative_of_energy(jammed, alpha):
    """(1/V) d2U/dgamma2 at fixed (affinely sheared) positions against a second difference."""
    pk = jammed(alpha=alpha)
    h = 1e-5
    U = [engine.potential_energy(sheared_copy(pk, s * h)) for s in (-1, 0, 1)]
    d2U = (U[0] - 2 * U[1] + U[2]) / h**2
    m = engine.elasticity.shear_modulus_details(pk)
    assert m.affine == pytest.approx(d2U / pk.volume, rel=1e-5)
