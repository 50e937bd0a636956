"""Case 7 (configurations): FCC and simple-cubic starts through a short protocol; a dilute gas in
which every particle is a rattler.

Perfect crystals are checked against closed forms. For a Bravais lattice every particle is an
inversion centre, so there is no non-affine relaxation and G is the affine (Born) modulus:
with nearest-neighbour bonds of length r, force f and stiffness sign s, simple shear in xy gives
    G = (N / 2V) sum_bonds r^2 n_y^2 [s n_x^2 - (f / r)(1 - n_x^2)],
    p = (N / 2V) sum_bonds f r / 3.
FCC (12 bonds (+-1, +-1, 0)/sqrt 2 ...): G = (N/V)(s r^2 - 3 f r)/2, p = 2 (N/V) f r.
SC (6 bonds along the axes): G = -(N/V) f r = -p  -- compressed SC is shear-unstable.
"""

import numpy as np
import pytest

import engine
from engine.simulation import Simulation


def lattice_run(kind, cells, phi_max, phi_min, perturb=0.0, seed=0):
    pk = engine.lattice_packing(kind, cells, 0.30)
    if perturb:
        rng = np.random.default_rng(seed)
        pk = pk.with_(positions=(pk.positions + perturb * rng.standard_normal(pk.positions.shape))
                      % pk.L)
    spec = engine.RunSpec(N=pk.N, phi=dict(phi_initial=0.30, phi_max=phi_max, phi_min=phi_min,
                                           dphi=0.02),
                          relax=dict(mode="converged", time=50.0, time_max=500.0, force_tol=1e-9),
                          measure=dict(G=dict(method="linear_response")))
    return spec, engine.run(spec, initial=pk)


def crystal_constants(kind, phi, N):
    """(r_nn, p, G) of the perfect crystal at phi (alpha = 0, d = 1)."""
    basis = {"fcc": 4, "sc": 1}[kind]
    L = (N * np.pi / (6 * phi)) ** (1 / 3)
    a = L / round((N / basis) ** (1 / 3))
    if kind == "fcc":
        r = a / np.sqrt(2)
        bonds = np.array([[x, y, 0] for x in (1, -1) for y in (1, -1)]
                         + [[x, 0, z] for x in (1, -1) for z in (1, -1)]
                         + [[0, y, z] for y in (1, -1) for z in (1, -1)]) / np.sqrt(2)
    else:
        r = a
        bonds = np.vstack([np.eye(3), -np.eye(3)])
    f = engine.pair_force(r, 0.0)
    s = engine.stiffness_sign(r, 0.0)
    rho = N / L**3
    nx, ny = bonds[:, 0], bonds[:, 1]
    G = 0.5 * rho * np.sum(r * r * ny**2 * (s * nx**2 - (f / r) * (1 - nx**2))) if r < 1 else 0.0
    p = 0.5 * rho * len(bonds) * f * r / 3 if r < 1 else 0.0
    return r, p, G


@pytest.fixture(scope="module")
def fcc():
    return lattice_run("fcc", 3, 0.80, 0.70)


@pytest.fixture(scope="module")
def sc():
    return lattice_run("sc", 5, 0.60, 0.45)


@pytest.mark.parametrize("which", ["fcc", "sc"])
def test_perfect_crystal_matches_closed_forms(fcc, sc, which):
    spec, ds = {"fcc": fcc, "sc": sc}[which]
    assert ds.sizes["state"] == ds.attrs["n_planned_states"]
    for i in range(ds.sizes["state"]):
        s = ds.isel(state=i)
        r, p, G = crystal_constants(which, float(s.phi), spec.N)
        assert float(s.p) == pytest.approx(p, rel=1e-9, abs=1e-15)
        assert float(s.G) == pytest.approx(G, rel=1e-8, abs=1e-13)
        if r < 1:
            assert float(s.Z) == {"fcc": 12.0, "sc": 6.0}[which] and int(s.n_rattlers) == 0
        else:
            assert float(s.Z) == 0.0 and int(s.n_rattlers) == spec.N
        assert int(s.converged) == 1 and int(s.relax_steps) == 0  # nothing moves: no integration
    if which == "sc":
        jammed = ds.Z.values > 0
        np.testing.assert_allclose(ds.G.values[jammed], -ds.p.values[jammed], rtol=1e-9)
        assert np.all(ds.G.values[jammed] < 0)


def test_compressed_sc_is_a_saddle(sc):
    """G < 0 is real: the Hessian of compressed SC has negative modes (a force-balanced saddle,
    which the at-rest criterion accepts because nothing moves)."""
    pk = engine.lattice_packing("sc", 5, 0.58)
    w = np.linalg.eigvalsh(engine.hessian(pk).toarray())
    assert w.min() < -1e-3
    pk = engine.lattice_packing("fcc", 3, 0.78)
    w = np.linalg.eigvalsh(engine.hessian(pk).toarray())
    assert w.min() > -1e-12  # compressed FCC is stable


def test_perturbed_fcc_returns_to_the_crystal():
    spec, ds = lattice_run("fcc", 3, 0.80, 0.70, perturb=0.01)
    for i in range(ds.sizes["state"]):
        s = ds.isel(state=i)
        r, p, G = crystal_constants("fcc", float(s.phi), spec.N)
        if r < 1:
            assert float(s.p) == pytest.approx(p, rel=1e-6)
            assert float(s.G) == pytest.approx(G, rel=1e-5)
            assert float(s.Z) == 12.0
    for name in ("p", "Z", "energy", "max_force", "kinetic_energy"):
        assert np.all(np.isfinite(ds[name].values))


def test_perturbed_sc_leaves_the_saddle():
    """A 1% perturbation of the unstable SC crystal never returns to it."""
    spec, ds = lattice_run("sc", 5, 0.60, 0.50, perturb=0.01)
    for name in ("p", "Z", "energy", "max_force", "kinetic_energy"):
        assert np.all(np.isfinite(ds[name].values))
    comp = ds.branch.values == "compression"
    top = int(np.argmax(np.where(comp, ds.phi.values, -1)))
    _, p_lattice, _ = crystal_constants("sc", float(ds.phi[top]), spec.N)
    assert float(ds.p[top]) < 0.5 * p_lattice
    assert float(ds.Z[top]) != 6.0 or int(ds.n_rattlers[top]) > 0


# --- a dilute gas: every particle a rattler -----------------------------------------------------

@pytest.mark.parametrize("alpha", [0.0, 0.1])
def test_dilute_gas_at_rest_is_all_rattlers(alpha):
    pk = engine.random_packing(100, 0.05, 3, alpha)
    c = engine.contacts(pk)
    assert c.Z == 0.0 and c.n_rattlers == pk.N and np.all(c.rattler) and not c.rigid
    assert c.psi == 0.0 and c.pairs.shape == (0, 2)
    if alpha == 0:
        assert engine.pressure(pk) == 0.0 and engine.shear_stress(pk) == 0.0
        assert engine.potential_energy(pk) == 0.0
    else:  # pairs placed in [d, ell_c) attract: isolated bonds, tension, still no network
        assert engine.pressure(pk) <= 0.0 and engine.potential_energy(pk) <= 0.0
    assert engine.shear_modulus(pk, equilibrium_tol=None) == 0.0  # no network: a fluid
    H = engine.hessian(pk, remove_rattlers=True)
    assert H.shape == (0, 0)


def test_moving_gas_free_flight_is_exact_and_relax_not_cut_short():
    """A gas too dilute for any collision within the time: free flight x += t v exactly, the
    converged relaxation runs its full time (unconverged), kinetic energy conserved exactly."""
    pk = engine.random_packing(100, 0.01, 4, 0.0)
    rng = np.random.default_rng(1)
    v = 1e-4 * rng.standard_normal(pk.positions.shape)
    sim = Simulation(pk.with_(velocities=v), eta=1.0)
    r = sim.relax(20.0, mode="converged", force_tol=1e-9)
    assert r.time == pytest.approx(20.0)
    assert not r.converged
    assert r.skipped > 0  # the exact shortcut was used
    out = sim.packing()
    np.testing.assert_allclose(out.velocities, v, rtol=0, atol=0)
    expect = (pk.positions + 20.0 * v) % pk.L
    d = (out.positions - expect + 0.5 * pk.L) % pk.L - 0.5 * pk.L
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    c = engine.contacts(out)
    assert c.n_rattlers == pk.N and c.Z == 0.0


def test_dilute_gas_protocol_all_rattlers_zero_modulus():
    spec = engine.RunSpec(N=100, phi=dict(phi_initial=0.02, phi_max=0.12, phi_min=0.04, dphi=0.02),
                          relax=dict(mode="converged", time=20.0, force_tol=1e-9),
                          measure=dict(G=dict(method="linear_response")))
    ds = engine.run(spec)
    assert np.all(ds.Z.values == 0) and np.all(ds.n_rattlers.values == spec.N)
    assert np.all(ds.G.values == 0.0) and np.all(ds.psi.values == 0.0)
    assert np.all(ds.p.values >= 0)                  # kinetic pressure of a gas
    for name in ("p", "energy", "max_force", "kinetic_energy"):
        assert np.all(np.isfinite(ds[name].values))
