"""Stress against finite differences of the energy; contacts, rattlers and Psi."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import engine
from engine.observables import net_forces, percolates, remove_rattlers


@pytest.mark.parametrize("alpha", [0.0, 0.001, 0.1])
def test_virial_pressure_is_minus_dU_dV(jammed, alpha):
    pk = jammed(alpha=alpha) if alpha < 0.01 else engine.random_packing(200, 0.3, 3, alpha).rescaled(0.6)
    h = 1e-6
    up = pk.with_(positions=pk.positions * (1 + h), L=pk.L * (1 + h))
    dn = pk.with_(positions=pk.positions * (1 - h), L=pk.L * (1 - h))
    dUdV = (engine.potential_energy(up) - engine.potential_energy(dn)) / (up.volume - dn.volume)
    assert engine.pressure(pk) == pytest.approx(-dUdV, rel=1e-6)


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_shear_stress_is_dU_dgamma_over_V(jammed, alpha):
    pk = jammed(alpha=alpha)
    h = 1e-6

    def strained(g):
        x = pk.positions.copy()
        x[:, 0] += g * x[:, 1]
        return pk.with_(positions=x, strain=pk.strain + g)

    dU = (engine.potential_energy(strained(h)) - engine.potential_energy(strained(-h))) / (2 * h)
    sxy = engine.shear_stress(pk)
    # a relaxed isotropic packing has small sigma_xy: compare against the energy scale
    assert sxy == pytest.approx(dU / pk.volume, abs=1e-6 * abs(engine.pressure(pk)))


def test_stress_of_sheared_configuration_matches_energy_derivative():
    """Away from equilibrium too (random overlapping configuration, Lees–Edwards strain 0.3)."""
    pk = engine.random_packing(150, 0.3, 7).rescaled(0.6)
    x = pk.positions.copy()
    x[:, 0] += 0.3 * x[:, 1]
    pk = pk.with_(positions=x % pk.L, strain=0.3)
    h = 1e-6

    def strained(g):
        y = pk.positions.copy()
        y[:, 0] += g * y[:, 1]
        return pk.with_(positions=y, strain=pk.strain + g)

    dU = (engine.potential_energy(strained(h)) - engine.potential_energy(strained(-h))) / (2 * h)
    assert engine.shear_stress(pk) == pytest.approx(dU / pk.volume, rel=1e-6)


def test_net_forces_are_minus_energy_gradient():
    pk = engine.random_packing(60, 0.3, 2, alpha=0.05).rescaled(0.55)
    F = net_forces(pk)
    h = 1e-6
    rng = np.random.default_rng(0)
    for i in rng.choice(pk.N, 5, replace=False):
        for a in range(3):
            xp, xm = pk.positions.copy(), pk.positions.copy()
            xp[i, a] += h
            xm[i, a] -= h
            g = (engine.potential_energy(pk.with_(positions=xp))
                 - engine.potential_energy(pk.with_(positions=xm))) / (2 * h)
            assert F[i, a] == pytest.approx(-g, abs=1e-7)


def test_dilute_gas_is_all_rattlers():
    pk = engine.random_packing(200, 0.05, 1)
    c = engine.contacts(pk)
    assert c.Z == 0.0 and c.n_rattlers == 200 and c.rattler.all() and not c.rigid
    assert engine.pressure(pk) == 0.0


def test_rattler_removal_is_iterative():
    # a 5-clique (every member has 4 neighbours) plus a particle 5 touching 3 of them,
    # plus particle 6 touching only 5: 6 goes first, then 5 (left with 3).
    edges = [(a, b) for a in range(5) for b in range(a + 1, 5)] + [(0, 5), (1, 5), (2, 5), (5, 6)]
    i, j = np.array(edges).T
    rat = remove_rattlers(7, i, j)
    np.testing.assert_array_equal(rat, [0, 0, 0, 0, 0, 1, 1])
    edges += [(3, 5)]  # now 5 has 4 neighbours among non-rattlers once 6 is gone
    i, j = np.array(edges).T
    np.testing.assert_array_equal(remove_rattlers(7, i, j), [0, 0, 0, 0, 0, 0, 1])


def _contacts_brute_force(pk):
    """Z, rattlers and Psi by the seed's definitions, written out: every pair by the minimum
    image (no shear), interacting where f(r) != 0 (the seed's rule; f = 0 exactly, at
    r = 1 - 2 alpha, does not occur here), rattlers removed one round at a time while any
    particle has fewer than 4 interacting neighbours left, Z = 2 N_pair / N_non-rattler,
    Psi = fraction of those pairs with d <= r < ell_c."""
    x, L, a = pk.positions, pk.L, pk.alpha
    edges = []
    for i in range(pk.N):
        d = x[i] - x[i + 1:]
        d -= L * np.round(d / L)
        r = np.sqrt((d * d).sum(1))
        f = np.where(r < 1 - a, (1 - 2 * a) - r, np.where(r < 1, r - 1, 0.0))
        edges += [(i, i + 1 + k, r[k]) for k in np.flatnonzero(f != 0)]
    alive = set(range(pk.N))
    while True:
        deg = {p: 0 for p in alive}
        for i, j, _ in edges:
            if i in alive and j in alive:
                deg[i] += 1
                deg[j] += 1
        gone = {p for p, k in deg.items() if k < 4}
        if not gone:
            break
        alive -= gone
    kept = [r for i, j, r in edges if i in alive and j in alive]
    Z = 2 * len(kept) / len(alive) if alive else 0.0
    psi = float(np.mean(np.asarray(kept) >= 1 - a)) if kept else 0.0
    return Z, pk.N - len(alive), psi


@pytest.mark.parametrize("case", ["repulsive", "cohesive", "strongly cohesive", "unrelaxed",
                                  "unrelaxed with rattlers"])
def test_Z_rattlers_and_psi_match_the_definitions(jammed, case):
    """Against a brute-force count (``_contacts_brute_force``) on relaxed packings and on an
    unrelaxed one, whose many destabilising contacts (d <= r < ell_c) give Psi well above 0."""
    if case == "repulsive":
        pk = jammed(alpha=0.0)
    elif case == "cohesive":
        pk = jammed(alpha=0.001)
    elif case == "strongly cohesive":
        pk = engine.relax(engine.random_packing(200, 0.3, 1, 0.05).rescaled(0.55),
                          force_tol=1e-12)
    elif case == "unrelaxed":
        pk = engine.random_packing(200, 0.3, 4, alpha=0.1).rescaled(0.7)
    else:  # rattlers with destabilising contacts: Psi is over the non-rattler pairs only
        pk = engine.random_packing(200, 0.3, 1, alpha=0.1).rescaled(0.55)
    c = engine.contacts(pk)
    Z, n_rattlers, psi = _contacts_brute_force(pk)
    assert c.n_rattlers == n_rattlers
    assert c.Z == pytest.approx(Z, rel=1e-14)
    assert c.psi == pytest.approx(psi, rel=1e-14)
    assert len({tuple(p) for p in c.pairs.tolist()}) == c.pairs.shape[0] > 0
    if case.startswith("unrelaxed"):
        assert c.psi > 0.1
    if case == "unrelaxed with rattlers":  # the case tells the two fractions apart
        r = engine.observables.pairs_within_cutoff(pk).r
        assert c.n_rattlers > 0 and c.psi != np.mean(r[r < 1] >= pk.d)
    if case == "repulsive":
        assert 6.0 < c.Z < 9.0 and c.psi == 0.0  # jammed well above phi_J


def test_coincident_particles_raise():
    x = engine.random_packing(100, 0.2, 1).positions.copy()
    x[1] = x[0]
    pk = engine.Packing(x, engine.random_packing(100, 0.2, 1).L)
    with pytest.raises(ValueError, match="coincide"):
        engine.pressure(pk)


def test_scatter_pairs_is_add_at_bitwise():
    """``scatter_pairs`` sums +V on i and -V on j in np.add.at's order: bitwise the same, for
    vectors and 3x3 blocks, repeated indices included."""
    from engine.observables import scatter_pairs
    rng = np.random.default_rng(5)
    n, m = 50, 400
    i, j = rng.integers(0, n, m), rng.integers(0, n, m)
    for shape in ((m, 3), (m, 3, 3)):
        V = rng.normal(size=shape)
        ref = np.zeros((n,) + shape[1:])
        np.add.at(ref, i, V)
        np.add.at(ref, j, -V)
        assert np.array_equal(scatter_pairs(n, i, j, V), ref)
    assert scatter_pairs(n, i[:0], j[:0], np.zeros((0, 3))).shape == (n, 3)


def test_simulation_contacts_follow_the_positions(jammed):
    """Simulation.contacts is computed once per state, but a move of any particle, a rescale
    or a rebuild gives the contacts of the new state (against observables.contacts)."""
    from engine.observables import contacts
    from engine.simulation import Simulation
    sim = Simulation(jammed(alpha=0.001), eta=1.0, dt=0.05)
    c0 = sim.contacts()
    assert sim.contacts() is c0 and not c0.rattler.flags.writeable
    sim.x[7] += 0.3                     # in place, as the kernels move particles
    c1 = sim.contacts()
    assert c1 is not c0
    ref = contacts(sim.packing())
    assert c1.Z == ref.Z and np.array_equal(c1.rattler, ref.rattler)
    sim.rescale(sim.phi * 0.97)
    sim.rebuild()
    ref = contacts(sim.packing())
    assert sim.contacts().Z == ref.Z and sim.contacts().n_interacting == ref.n_interacting


def _wraps_by_replicas(pk, reach=2):
    """Brute force for ``percolates``: the (2 reach + 1)^3 images of the box around it as one
    open (non-periodic) set of points, Lees–Edwards shifts included; the network wraps when a
    particle of the central box is connected to one of its own images."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree
    L, N = pk.L, pk.N
    off = (pk.strain - np.floor(pk.strain + 0.5)) * L
    rng = range(-reach, reach + 1)
    cells = [(a, b, c) for a in rng for b in rng for c in rng]
    pts = np.concatenate([pk.positions + [a * L + b * off, b * L, c * L] for a, b, c in cells])
    ij = cKDTree(pts).query_pairs(1.0 - 1e-12, output_type="ndarray")
    g = coo_matrix((np.ones(len(ij)), (ij[:, 0], ij[:, 1])), shape=(len(pts),) * 2)
    _, label = connected_components(g, directed=False)
    label = label.reshape(len(cells), N)
    centre = cells.index((0, 0, 0))
    return bool(np.any(np.delete(label, centre, axis=0) == label[centre]))


@settings(max_examples=60, deadline=None)
@given(L=st.floats(3.2, 5.0), eta=st.floats(0.15, 0.6), strain=st.floats(-0.5, 0.5),
       seed=st.integers(0, 2**31))
def test_percolates_matches_the_images_of_the_box(L, eta, strain, seed):
    """``percolates`` (a weighted union-find over the pairs' image vectors) against the open
    set of the box's images around it: continuum percolation of spheres of reach ell_c at
    reduced densities eta = N pi / 6 L^3 around its threshold (~0.34), so both answers occur,
    in sheared and unsheared boxes."""
    rng = np.random.default_rng(seed)
    N = max(2, round(eta * 6 * L**3 / np.pi))
    pk = engine.Packing(rng.uniform(0, L, (N, 3)), L, alpha=0.01, strain=strain)
    assert percolates(pk) == _wraps_by_replicas(pk)


def test_percolates_on_chains_and_clusters(jammed):
    """A chain of bonded particles across the box wraps it; with one bond cut it does not; a
    vertical chain stops wrapping once the Lees–Edwards shift moves its top image away; a
    jammed packing wraps, and the same particles as one cluster in a large box do not."""
    n, a = 10, 0.995
    x = np.zeros((n, 3)) + 2.0
    x[:, 0] = 0.1 + a * np.arange(n)
    assert percolates(engine.Packing(x, n * a, alpha=0.01))
    assert not percolates(engine.Packing(x[:-1], n * a, alpha=0.01))
    y = x[:, [1, 0, 2]]
    assert percolates(engine.Packing(y, n * a, alpha=0.01, strain=0.0))
    assert not percolates(engine.Packing(y, n * a, alpha=0.01, strain=0.3))
    pk = jammed(N=128, phi=0.66, alpha=0.0)
    assert percolates(pk)
    assert not percolates(pk.with_(L=3 * pk.L))  # the same positions, now one cluster


@pytest.mark.parametrize("r", [0.85, 0.95])
@pytest.mark.parametrize("gdot, edot", [(0.0, 0.0), (3e-3, 0.0), (0.0, -2e-3), (3e-3, -2e-3)])
def test_stress_tensor_with_damping_of_one_pair_is_analytic(r, gdot, edot):
    """Seed Eq. S5 and the stress formula written out for a single pair at alpha = 0.1
    (d = 0.9): F_01 = [f(r) - eta v_n Theta(d - r)] n with the lab-frame normal velocity
    v_n = (v_0 - v_1 + gdot y_01 e_x + edot r_01) . n, T = (1/V)[sum_i v_i v_i + r_01 F_01].
    r = 0.85 is damped; r = 0.95 (locally destabilising, beyond d) carries no damping."""
    alpha, eta, L = 0.1, 0.7, 5.0
    n = np.array([0.5, 0.6, 0.2]) / np.linalg.norm([0.5, 0.6, 0.2])
    r01 = r * n
    x = np.array([[2.5, 2.5, 2.5], [2.5, 2.5, 2.5]]) - np.array([np.zeros(3), r01])
    v = np.array([[1e-2, -2e-2, 3e-2], [-4e-2, 1e-2, 2e-2]])
    pk = engine.Packing(x, L, alpha, velocities=v)
    f = (1 - 2 * alpha) - r if r < 1 - alpha else r - 1.0
    vn = (v[0] - v[1] + gdot * r01[1] * np.array([1.0, 0, 0]) + edot * r01) @ n
    F = (f - eta * vn * (r < 1 - alpha)) * n
    T = (v.T @ v + np.outer(r01, F)) / L**3
    got = engine.stress_tensor(pk, kinetic=True, eta=eta, gdot=gdot, edot=edot)
    np.testing.assert_allclose(got, T, rtol=1e-12, atol=1e-18)


def test_solid_is_a_wrapping_network_or_one_cluster_of_all():
    """``Contacts.solid``: a compressed fcc crystal (nearest neighbours at 0.85 < d = 0.9)
    wraps the box; the same crystal in a box three times as long is one cluster of every
    particle (solid without wrapping; its corner particles, with 3 neighbours, are rattlers
    bonded to it); one more particle, free in the empty part of that box, makes it a rigid
    cluster beside a gas particle, not a solid."""
    alpha, r0 = 0.1, 0.85
    a = r0 * np.sqrt(2)
    pk = engine.lattice_packing("fcc", 3, 4 * np.pi * (1 - alpha) ** 3 / (6 * a**3), alpha)
    c = engine.contacts(pk)
    assert c.rigid and c.wraps and c.solid
    x = pk.positions + pk.L + 0.1  # (off the lattice's periodic images)
    c = engine.contacts(engine.Packing(x, 3 * pk.L, alpha))
    assert c.rigid and c.n_rattlers > 0 and not c.wraps and c.solid
    lone = np.vstack([x, [0.5 * pk.L] * 3])
    c = engine.contacts(engine.Packing(lone, 3 * pk.L, alpha))
    assert c.rigid and not c.wraps and not c.solid
