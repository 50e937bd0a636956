"""Cases 3 and 7 (pair level): pairs exactly at the kinks r = 1 - 2 alpha, 1 - alpha, 1; a single
pair; two particles at the same position.

The force law's intervals are half open, [0, 1 - alpha), [1 - alpha, 1), [1, inf): at a kink the
stiffness sign is that of the branch to the right (the right derivative), and a pair interacts
exactly when r < ell_c (DESIGN.md). Distances are exact in floating point: particles are placed at
0 and r along an axis (sqrt(r*r) == r in IEEE arithmetic) or on a dyadic lattice.
"""

import numpy as np
import pytest

import engine
from engine.observables import net_forces
from engine.simulation import Simulation

from hardcases import pair_packing, simple_cubic

ALPHAS = [0.0, 1e-3, 0.1, 0.25, 0.3]


def kinks(alpha):
    return [1.0 - 2.0 * alpha, 1.0 - alpha, 1.0]


def energy_scale(alpha):
    return max(alpha * alpha, 1e-300)


@pytest.mark.parametrize("alpha", ALPHAS)
def test_energy_and_force_continuous_at_kinks(alpha):
    for r0 in kinks(alpha):
        lo, hi = np.nextafter(r0, 0.0), np.nextafter(r0, 2.0)
        U = engine.pair_energy(np.array([lo, r0, hi]), alpha)
        f = engine.pair_force(np.array([lo, r0, hi]), alpha)
        assert np.all(np.isfinite(U)) and np.all(np.isfinite(f))
        assert np.ptp(U) < 1e-15
        assert np.ptp(f) < 1e-15
        # continuity over a finite step too: |U(r0 +- h) - U(r0)| = O(h)
        h = 1e-7
        Uh = engine.pair_energy(np.array([r0 - h, r0 + h]), alpha)
        assert np.all(np.abs(Uh - engine.pair_energy(r0, alpha)) < 2 * h)
    assert engine.pair_energy(1.0, alpha) == 0.0 and engine.pair_force(1.0, alpha) == 0.0


@pytest.mark.parametrize("alpha", ALPHAS)
def test_energy_is_antiderivative_of_force(alpha):
    """f = -dU/dr on every branch (central differences away from the kinks)."""
    r = np.linspace(0.05, 1.2, 2001)
    r = r[np.min(np.abs(r[:, None] - np.array(kinks(alpha))[None]), axis=1) > 1e-3]
    h = 1e-6
    dU = (engine.pair_energy(r + h, alpha) - engine.pair_energy(r - h, alpha)) / (2 * h)
    np.testing.assert_allclose(-dU, engine.pair_force(r, alpha), atol=1e-8)


@pytest.mark.parametrize("alpha", [a for a in ALPHAS if a > 0] + [0.0])
def test_stiffness_sign_is_the_right_derivative_at_kinks(alpha):
    for r0 in kinks(alpha):
        h = 1e-7
        right = -(engine.pair_force(r0 + h, alpha) - engine.pair_force(r0, alpha)) / h
        s = engine.stiffness_sign(r0, alpha)
        assert s == pytest.approx(right, abs=1e-6), (r0, s, right)
        # and just below the kink, the branch to the left
        left = -(engine.pair_force(r0, alpha) - engine.pair_force(r0 - h, alpha)) / h
        assert engine.stiffness_sign(np.nextafter(r0, 0.0), alpha) == pytest.approx(left, abs=1e-6)
    assert engine.stiffness_sign(1.0 - alpha, alpha) == (-1.0 if alpha > 0 else 0.0)
    assert engine.stiffness_sign(1.0, alpha) == 0.0


@pytest.mark.parametrize("alpha", [0.0, 1e-3, 0.1, 0.25])
@pytest.mark.parametrize("which", [1, 2])
def test_pair_at_kink_hessian_matches_right_derivative(alpha, which):
    """Two particles exactly at 1 - alpha or ell_c: the Hessian's longitudinal entry is the right
    derivative of the force (pull particle 1 outward by h), its transverse entry -f/r."""
    r0 = kinks(alpha)[which]
    pk = pair_packing(r0, alpha)
    H = engine.hessian(pk).toarray()
    f0 = engine.pair_force(r0, alpha)
    s = engine.stiffness_sign(r0, alpha)
    assert H[3, 3] == pytest.approx(s, abs=1e-14)           # xx of particle 1
    assert H[4, 4] == pytest.approx(-f0 / r0, abs=1e-14)   # yy: tension term
    h = 1e-7
    x = pk.positions.copy()
    x[1, 0] += h
    dF = (net_forces(pk.with_(positions=x))[1, 0] - net_forces(pk)[1, 0]) / h
    assert -dF == pytest.approx(H[3, 3], abs=1e-6)
    # translation invariance: rows sum to zero
    np.testing.assert_allclose(H.reshape(2, 3, 2, 3).sum(axis=2), 0.0, atol=1e-14)


@pytest.mark.parametrize("alpha", [0.0, 1e-3, 0.1, 0.25])
@pytest.mark.parametrize("which", [1, 2])
def test_pair_at_kink_counted_once_consistently(alpha, which):
    """contacts, the Hessian and the MD kernel agree whether the pair interacts (r < ell_c)."""
    r0 = kinks(alpha)[which]
    pk = pair_packing(r0, alpha)
    expected = 1 if r0 < 1.0 else 0
    assert engine.contacts(pk).n_interacting == expected
    assert (engine.hessian(pk).nnz > 0) == (engine.stiffness_sign(r0, alpha) != 0)
    sim = Simulation(pk)
    r = sim.relax(1.0, mode="fixed")
    assert np.isfinite(r.max_force)
    assert engine.potential_energy(pk) == engine.pair_energy(r0, alpha)


@pytest.mark.parametrize("alpha", [1e-3, 0.1, 0.25])
def test_pair_at_force_zero_crossing_is_a_contact(alpha):
    """r = 1 - 2 alpha is inside ell_c with stiffness +1: the Hessian and the MD kernel treat it as
    an interacting pair, so contacts must too (DESIGN.md: a pair interacts when r < ell_c)."""
    pk = pair_packing(1.0 - 2.0 * alpha, alpha)
    assert engine.hessian(pk).nnz > 0
    assert engine.contacts(pk).n_interacting == 1


@pytest.mark.parametrize("alpha, spacing", [(0.25, 0.75), (0.25, 1.0), (0.125, 0.875),
                                            (0.125, 1.0)])
def test_lattice_with_every_bond_at_a_kink(alpha, spacing):
    """Simple cubic with every nearest-neighbour bond exactly at 1 - alpha or at ell_c: each bond
    is counted once (3 per particle when r < 1, none at r = 1), p is the analytic virial, and the
    Hessian's diagonal is 2 s + 4 (-f/r) per axis (the right-branch sign s = -1 at 1 - alpha)."""
    n = 5
    pk = simple_cubic(spacing, n, alpha)
    N = pk.N
    f = engine.pair_force(spacing, alpha)
    s = engine.stiffness_sign(spacing, alpha)
    c = engine.contacts(pk)
    assert c.n_interacting == (3 * N if spacing < 1.0 else 0)
    assert engine.pressure(pk) == pytest.approx(3 * N * f * spacing / (3 * pk.volume), abs=1e-15)
    assert engine.potential_energy(pk) == pytest.approx(3 * N * engine.pair_energy(spacing, alpha),
                                                        abs=1e-12)
    H = engine.hessian(pk)
    np.testing.assert_allclose(H.diagonal(), 2 * s + 4 * (-f / spacing), atol=1e-13)
    # the MD kernel sees the same forces: all cancel by symmetry
    sim = Simulation(pk, eta=0.0)
    sim.advance(1)
    np.testing.assert_allclose(sim.F, 0.0, atol=1e-14)
    np.testing.assert_allclose(net_forces(pk), 0.0, atol=1e-14)


# --- a single pair ----------------------------------------------------------------------------

PAIR_R = [0.3, 0.85, 0.899999, 0.9, 0.95, 0.99, 0.999999, 1.0, 1.05]


@pytest.mark.parametrize("r", PAIR_R)
def test_single_pair_physics(r):
    """N = 2 in a box of side 5: forces, virial pressure, shear stress, energy, Hessian spectrum."""
    alpha = 0.1
    n = np.array([0.48, 0.6, 0.64])  # unit vector
    pk = pair_packing(r, alpha, direction=n)
    rr = np.linalg.norm(pk.positions[1] - pk.positions[0])
    f = engine.pair_force(rr, alpha)
    F = net_forces(pk)
    # force on particle 1 (at +r n) is +f n (positive f = repulsive)
    np.testing.assert_allclose(F[1], f * n, atol=1e-15)
    np.testing.assert_allclose(F[0], -f * n, atol=1e-15)
    V = pk.volume
    assert engine.pressure(pk) == pytest.approx(f * rr / (3 * V), abs=1e-16)
    # sigma_xy = -(1/V) x_ij F_ij,y with r_ij = x_0 - x_1 = -r n, F_01 = -f n
    assert engine.shear_stress(pk) == pytest.approx(-(rr * n[0] * f * n[1]) / V, abs=1e-16)
    assert engine.potential_energy(pk) == pytest.approx(engine.pair_energy(rr, alpha), abs=1e-16)
    w = np.sort(np.linalg.eigvalsh(engine.hessian(pk).toarray()))
    s = engine.stiffness_sign(rr, alpha)
    expect = np.sort([0, 0, 0, 2 * s, -2 * f / rr, -2 * f / rr]) if rr < 1 else np.zeros(6)
    np.testing.assert_allclose(w, expect, atol=1e-12)
    c = engine.contacts(pk)
    assert c.n_interacting == (1 if rr < 1 and f != 0 else 0)
    assert c.Z == 0.0 and c.n_rattlers == 2 and not c.rigid  # fewer than 4 neighbours each


def test_single_pair_runspec_refused_with_size_message():
    """A two-particle run cannot fit the minimum box of the cell list: the message names N and
    the smallest allowed N, ceil((3 r_list)^3 6 phi / (pi d^3)) at phi = 0.68 for the default
    skin (r_list = 1 + skin)."""
    skin = engine.RunSpec(N=1000).engine.skin
    n_min = int(np.ceil((3 * (1 + skin)) ** 3 * 6 * 0.68 / np.pi))
    with pytest.raises(ValueError, match=rf"N = 2: too small.*N must be >= {n_min}"):
        engine.RunSpec(N=2)
    engine.RunSpec(N=n_min)
    with pytest.raises(ValueError, match=f"N must be >= {n_min}"):
        engine.RunSpec(N=n_min - 1)


@pytest.mark.parametrize("eta", [0.25, 0.5, 1.0])
def test_head_on_collision_restitution(eta):
    """Two particles (alpha = 0) collide head on: linear spring-dashpot with reduced mass 1/2,
    r'' = -2 (delta + eta r'), so zeta = eta / sqrt(2) and e = exp(-pi zeta / sqrt(1 - zeta^2))."""
    v0 = 0.02
    dt = 0.002
    x = np.array([[1.0, 2.0, 2.0], [2.1, 2.0, 2.0]])
    v = np.array([[v0, 0, 0], [-v0, 0, 0]])
    sim = Simulation(engine.Packing(x, 5.0, 0.0, velocities=v), eta=eta, dt=dt)
    sim.advance(int(round(30.0 / dt)))
    zeta = eta / np.sqrt(2)
    e = np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))
    vrel = sim.v[1, 0] - sim.v[0, 0]
    assert vrel > 0  # separating
    assert vrel / (2 * v0) == pytest.approx(e, rel=5e-3)
    np.testing.assert_allclose(sim.v.sum(0), 0.0, atol=1e-16)  # momentum
    np.testing.assert_allclose(sim.v[:, 1:], 0.0, atol=1e-16)  # stays head on


def test_cohesive_pair_settles_in_the_well():
    """Two cohesive particles released inside ell_c fall to the bottom of the well, r = 1 - 2 alpha,
    where U = -alpha^2, and come to rest (damped)."""
    alpha = 0.1
    pk = pair_packing(0.97, alpha, L=5.0)
    sim = Simulation(pk, eta=1.0)
    r = sim.relax(200.0, mode="converged", force_tol=1e-12, time_max=2000.0)
    out = sim.packing()
    d = np.linalg.norm(out.positions[1] - out.positions[0])
    assert r.converged
    assert d == pytest.approx(1 - 2 * alpha, abs=1e-10)
    assert engine.potential_energy(out) == pytest.approx(-alpha**2, abs=1e-12)


# --- two particles at the same position --------------------------------------------------------

def coincident(alpha=0.0):
    x = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [2.5, 1.0, 1.0], [1.0, 3.0, 2.0]])
    return engine.Packing(x, 5.0, alpha)


@pytest.mark.parametrize("alpha", [0.0, 0.1])
@pytest.mark.parametrize("what", ["pressure", "shear_stress", "net_forces", "stress_tensor",
                                  "hessian", "shear_modulus", "potential_energy"])
def test_coincident_particles_clear_error(alpha, what):
    pk = coincident(alpha)
    fn = getattr(engine.observables, what, None) or getattr(engine, what)
    if what == "potential_energy":
        # U(0) is finite and well defined (no direction needed): a number, not NaN
        assert np.isfinite(fn(pk))
        return
    with pytest.raises(ValueError, match="coincide"):
        fn(pk)


@pytest.mark.parametrize("alpha", [0.0, 0.1])
@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_coincident_particles_simulation_raises_not_nan(alpha, eta):
    with pytest.raises(ValueError, match="coincide"):  # refused before any integration
        Simulation(coincident(alpha), eta=eta).advance(100)


def coincident_in_dense_packing():
    pk = engine.random_packing(100, 0.3, 2, 0.0).rescaled(0.70)
    x = pk.positions.copy()
    x[1] = x[0]
    return pk.with_(positions=x)


@pytest.mark.parametrize("make", ["isolated", "dense"])
def test_engine_relax_of_coincident_particles_raises_engine_error(make):
    pk = coincident() if make == "isolated" else coincident_in_dense_packing()
    with pytest.raises((ValueError, engine.EngineError)) as err:
        engine.relax(pk)
    # not the Packing constructor's complaint about NaN positions, which FIRE produced
    assert "must be finite" not in str(err.value)


def test_coincident_particles_error_names_the_pair():
    with pytest.raises(ValueError, match="coincide"):
        Simulation(coincident()).advance(10)
