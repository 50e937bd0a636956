"""Case 5: Lees–Edwards strain of many box lengths and its wrap-around.

Only the fractional part of the strain matters for the geometry: forces and stress at strain
gamma and gamma + n (n integer) are identical, and equal to an explicit sum over the unwrapped
images (x_j + (nx L + ny gamma L, ny L, nz L), total gamma, hardcases.image_sum_forces), which
does not use engine.box. The MD kernel under shear must see the same forces as the observables.
"""

import numpy as np
import pytest

import engine
from engine.dynamic_moduli import relax_at_strain
from engine.neighbours import brute_force_pairs, pairs_of
from engine.observables import net_forces
from engine.simulation import Simulation

from hardcases import image_sum_forces

STRAINS = [0.0, 0.123, 0.5, -0.37, 0.77]
SHIFTS = [1, 3, -2, 17, 1000]


@pytest.fixture(scope="module")
def dense():
    """A small relaxed packing at phi = 0.7 (N = 64) -- strained copies are out of equilibrium."""
    pk = engine.random_packing(64, 0.3, 11, 0.0).rescaled(0.70)
    return engine.relax(pk, force_tol=1e-10, time_max=2e3)


@pytest.mark.parametrize("gamma", STRAINS)
def test_forces_equal_explicit_unwrapped_images(dense, gamma):
    pk = dense.with_(strain=gamma)
    F_ref, T_ref, npairs = image_sum_forces(pk)
    np.testing.assert_allclose(net_forces(pk), F_ref, atol=1e-12)
    np.testing.assert_allclose(engine.stress_tensor(pk), T_ref, atol=1e-13)
    assert engine.contacts(pk).n_interacting == npairs


@pytest.mark.parametrize("gamma", [0.123, -0.37])
@pytest.mark.parametrize("n", SHIFTS)
def test_strain_plus_integer_box_lengths_is_the_same_geometry(dense, gamma, n):
    a = dense.with_(strain=gamma)
    b = dense.with_(strain=gamma + n)
    tol = 1e-13 * max(1, abs(n))  # gamma + n carries an absolute round-off ~ 1e-16 |n|
    np.testing.assert_allclose(net_forces(b), net_forces(a), atol=tol)
    np.testing.assert_allclose(engine.stress_tensor(b), engine.stress_tensor(a), atol=tol)
    assert engine.contacts(b).n_interacting == engine.contacts(a).n_interacting
    assert engine.potential_energy(b) == pytest.approx(engine.potential_energy(a), abs=tol)
    if abs(n) < 100:  # the explicit image sum with the total strain, n box lengths of x shift
        F_ref, T_ref, _ = image_sum_forces(b)
        np.testing.assert_allclose(net_forces(b), F_ref, atol=1e-11)


@pytest.mark.parametrize("gamma", [0.123, 0.5, 3.77])
def test_sheared_kernel_forces_match_observables(dense, gamma):
    """One MD step at rest with the Lees–Edwards kernel: the forces it used are the observables'."""
    pk = dense.with_(strain=gamma)
    sim = Simulation(pk, eta=1.0)
    sim.advance(1, gdot=0.0, sheared=True)
    np.testing.assert_allclose(sim.F, net_forces(pk), atol=1e-12)


def test_shear_through_many_box_lengths(dense):
    """Steady shear to a total strain of ~3.2: the list stays complete against brute force, every
    particle stays in the box, and the run at strain offset by +5 box lengths is the same run."""
    gdot = 0.05
    nsteps = 1280  # strain 3.2
    a = Simulation(dense, eta=1.0)
    b = Simulation(dense.with_(strain=5.0), eta=1.0)
    for chunk in range(8):
        a.advance(nsteps // 8, gdot=gdot)
        b.advance(nsteps // 8, gdot=gdot)
        pa = a.packing()
        assert np.all((pa.positions >= 0) & (pa.positions < pa.L))
        listed = pairs_of(a.start, a.nbr)
        assert brute_force_pairs(pa.positions, pa.L, pa.strain, 1.0) <= listed
    assert a.gamma == pytest.approx(gdot * nsteps * a.dt, rel=1e-12)
    assert b.gamma - a.gamma == pytest.approx(5.0, abs=1e-9)
    np.testing.assert_allclose(b.x, a.x, atol=1e-8)
    np.testing.assert_allclose(b.v, a.v, atol=1e-8)
    pa = a.packing()
    # the sheared state relaxed at fixed strain is in equilibrium by the observables' measure
    r = relax_at_strain(pa, 1e-10, time_max=5e3)
    F = net_forces(r)
    assert np.sqrt(np.max(np.einsum("ij,ij->i", F, F))) < 1e-9
    assert r.strain == pytest.approx(pa.strain)


def test_stress_under_steady_shear_periodic_in_strain_offset(dense):
    """sigma_xy of the relaxed state at strain gamma equals that at gamma + 1 (same geometry)."""
    pk = dense.with_(strain=0.01)
    r1 = relax_at_strain(pk, 1e-11, time_max=5e3)
    r2 = relax_at_strain(pk.with_(strain=1.01), 1e-11, time_max=5e3)
    assert engine.shear_stress(r2) == pytest.approx(engine.shear_stress(r1), abs=1e-12)
    assert engine.pressure(r2) == pytest.approx(engine.pressure(r1), abs=1e-12)


@pytest.mark.parametrize("gamma", [0.123, 0.5])
def test_relax_of_a_strained_packing_uses_lees_edwards(dense, gamma):
    pk = dense.with_(strain=gamma)
    sim = Simulation(pk, eta=1.0)
    sim.advance(1)  # gdot = 0: must still see the strained images
    np.testing.assert_allclose(sim.F, net_forces(pk), atol=1e-12)


def test_fixed_time_relax_of_strained_packing_reaches_equilibrium(dense):
    """Damped dynamics at fixed strain 0.3 for 2000 tau must end in the Lees–Edwards equilibrium
    (the sheared kernel gets there: see relax_at_strain above). The energy-drift monitor also
    fires here, because it measures U with Lees–Edwards images while the kernel moves the
    particles with plain periodic ones."""
    import warnings
    pk = dense.with_(strain=0.3)
    sim = Simulation(pk, eta=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim.relax(2000.0, mode="fixed")
    F = net_forces(sim.packing())
    assert np.sqrt(np.max(np.einsum("ij,ij->i", F, F))) < 1e-6
