"""Linear-response G and K against an analytic crystal, finite differences and the dynamic methods."""

import numpy as np
import pytest

import engine
from engine import dynamic_moduli
from engine.elasticity import shear_modulus_details
from engine.hessian import floppy_rattlers, hessian, hessian_blocks
from engine.observables import pairs_within_cutoff
from engine.simulation import Simulation

FCC_PHI_CLOSE = np.pi / (3 * np.sqrt(2))  # FCC at contact: r0 = d


def fcc(alpha, r0, cells=3):
    """FCC crystal (cubic axes along the box) with nearest-neighbour distance r0."""
    phi = FCC_PHI_CLOSE * ((1 - alpha) / r0) ** 3
    pk = engine.lattice_packing("fcc", cells, phi, alpha)
    return pk


def fcc_analytic(alpha, r0):
    """(C44, K, p) of a nearest-neighbour central-force FCC lattice with prestress.

    Each site has 12 neighbours at R = r0 n with n in (+-1, +-1, 0)/sqrt2 and permutations;
    second neighbours are at sqrt2 r0 > ell_c (no force). The pair Hessian block is
    B = k_n n n + t (I - n n) with k_n = U''(r0) = s(r0) and t = U'(r0)/r0 = -f(r0)/r0.
    Simple shear x -> x + gamma y changes R by dR = gamma R_y e_x, so per particle
    (1/2) d2U/dgamma2 = (1/2) sum_nn dR.B.dR / gamma^2 = (1/2) r0^2 sum_nn n_y^2 [k_n n_x^2 + t (1 - n_x^2)].
    Over the 12 neighbours sum n_x^2 n_y^2 = 4 (1/4) = 1 and sum n_y^2 = 8 (1/2) = 4, so the sum
    is k_n + 3 t. A Bravais lattice is centrosymmetric: the force per unit affine strain,
    Xi_i = sum_j B_ij dR_ij, cancels between R and -R, so there is no non-affine term, and with
    the volume per particle v = a^3/4 = r0^3/sqrt2 (a = sqrt2 r0):

        C44 = G_xy = (1/v) (1/2) r0^2 (k_n + 3 t) = (k_n + 3 t) / (sqrt2 r0).

    Likewise isotropic strain dR = eps R gives sum_nn dR.B.dR = 12 k_n r0^2 eps^2, and with
    p = (1/3v) (1/2) sum_nn f r0 = 2 sqrt2 f / r0^2 the engine's K = U''(eps)/(9V) + 2p/3 is
    K = (2 sqrt2 / 3) (k_n / r0 + 2 f / r0^2), which is also -V dp/dV of p(r0) (r0^3 ~ V).
    """
    f = float(engine.pair_force(r0, alpha))
    kn = float(engine.stiffness_sign(r0, alpha))
    t = -f / r0
    return ((kn + 3 * t) / (np.sqrt(2) * r0), 2 * np.sqrt(2) / 3 * (kn / r0 + 2 * f / r0**2),
            2 * np.sqrt(2) * f / r0**2)


@pytest.mark.parametrize("alpha, r0", [
    (0.0, 0.97),      # repulsive, compressed (t < 0)
    (0.0, 0.995),     # barely compressed
    (0.01, 0.985),    # nearest neighbours in the stabilising attractive regime (t > 0)
    (0.1, 0.85),      # same, wide regime
    (0.1, 0.8),       # exactly at the force zero r0 = 1 - 2 alpha
])
def test_fcc_shear_and_bulk_moduli_are_analytic(alpha, r0):
    pk = fcc(alpha, r0)
    assert engine.contacts(pk).n_rattlers == 0
    C44, K, p = fcc_analytic(alpha, r0)
    assert engine.pressure(pk) == pytest.approx(p, rel=1e-9, abs=1e-14)
    m = shear_modulus_details(pk)
    assert m.value == pytest.approx(C44, rel=1e-10)
    assert abs(m.value - m.affine) < 1e-12          # no non-affine correction
    assert m.residual < 1e-8
    # cubic symmetry: C44 in every plane
    assert engine.shear_modulus(pk, planes="all") == pytest.approx(C44, rel=1e-10)
    assert engine.bulk_modulus(pk) == pytest.approx(K, rel=1e-10)


def test_fcc_modulus_tracks_prestress():
    """The tension term matters: C44 of the compressed crystal is below k_n/(sqrt2 r0)."""
    C44 = shear_modulus_details(fcc(0.0, 0.95)).value
    assert C44 == pytest.approx((1 - 3 * 0.05 / 0.95) / (np.sqrt(2) * 0.95), rel=1e-10)
    assert C44 < 1 / (np.sqrt(2) * 0.95) * 0.9


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_linear_response_matches_quasistatic_shear(jammed, alpha):
    """G = (1/V)[affine - Xi.M+.Xi] against sigma_xy(+g) - sigma_xy(-g) of re-relaxed states."""
    pk = jammed(alpha=alpha)
    lr = shear_modulus_details(pk)
    qs = dynamic_moduli.measure(pk, "quasistatic", gamma0=1e-6, force_tol=1e-12)
    assert lr.residual < 1e-8
    assert qs.value == pytest.approx(lr.value, rel=0.02)
    assert qs.residual < 1e-2                         # linear in the strain window
    assert qs.affine == pytest.approx(lr.affine, rel=1e-4)
    assert lr.value < 0.6 * lr.affine                 # the non-affine part is large here


def test_dynamic_methods_shear_the_plane_they_are_asked_for(jammed):
    """planes="xz" / "yz" / "all" with the quasistatic method (the packing's axes relabelled so
    that the plane is the Lees–Edwards xy) against the linear response in the same plane,
    which for a disordered packing of 200 differs from plane to plane."""
    pk = jammed(alpha=0.001)
    lr = {n: engine.shear_modulus(pk, planes=n) for n in ("xy", "xz", "yz")}
    assert min(abs(lr["xy"] - lr["xz"]), abs(lr["xz"] - lr["yz"])) > 0.02 * lr["xy"]
    for n in ("xz", "yz"):
        qs = engine.shear_modulus(pk, "quasistatic", planes=n, gamma0=1e-6, force_tol=1e-12)
        assert qs == pytest.approx(lr[n], rel=1e-5)
    qs_all = engine.shear_modulus(pk, "quasistatic", planes="all", gamma0=1e-6, force_tol=1e-12)
    assert qs_all == pytest.approx(np.mean(list(lr.values())), rel=1e-5)


def test_dynamic_methods_refuse_what_they_cannot_measure_before_running(jammed):
    pk = jammed(alpha=0.0)
    with pytest.raises(ValueError, match="omegaa: not an option.*options: gamma0, omega"):
        engine.shear_modulus(pk, "oscillatory", omegaa=1e-3)
    with pytest.raises(ValueError, match="planes = 'bogus'"):
        engine.shear_modulus(pk, "oscillatory", planes="bogus")
    with pytest.raises(ValueError, match="not in mechanical equilibrium"):
        engine.shear_modulus(pk.rescaled(pk.phi * 1.01), "quasistatic")
    with pytest.raises(ValueError, match="needs strain 0"):
        engine.shear_modulus(pk.with_(strain=0.01), "quasistatic", planes="xz",
                             equilibrium_tol=None)


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_linear_response_matches_quasistatic_near_jamming(jammed, alpha):
    """Closer to jamming (phi = 0.65, p ~ 7e-3) the non-affine relaxation dominates."""
    pk = jammed(N=256, phi=0.65, alpha=alpha)
    lr = shear_modulus_details(pk)
    qs = dynamic_moduli.measure(pk, "quasistatic", gamma0=1e-7, force_tol=1e-13, time_max=1e6)
    assert qs.value == pytest.approx(lr.value, rel=0.02)


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_bulk_modulus_matches_pressure_finite_difference(jammed, alpha):
    """K = -V dp/dV against relaxed packings rescaled by (1 +- eps) in volume."""
    pk = jammed(alpha=alpha)
    K = engine.bulk_modulus(pk)
    eps = 1e-6
    p, V = [], []
    for s in (-1, 1):
        phi = pk.phi / (1 + s * eps)
        q = engine.relax(pk.rescaled(phi), force_tol=1e-13, time_max=1e4)
        p.append(engine.pressure(q))
        V.append(q.volume)
    K_fd = -pk.volume * (p[1] - p[0]) / (V[1] - V[0])
    assert K == pytest.approx(K_fd, rel=0.02)
    assert K > 2 * shear_modulus_details(pk).value   # jammed: K >> G


def test_oscillatory_storage_modulus_tends_to_linear_response(jammed):
    """The seed's storage modulus approaches the quasistatic G as Omega decreases, and the loss
    tangent (the residual) decreases ~ Omega.

    At low Omega G' - G vanishes faster than Omega (viscous and inertial corrections are
    ~ Omega^2); at Omega = 0.1 those corrections can have either sign and G' can cross G, so the
    check is on the two lowest frequencies."""
    pk = jammed(alpha=0.0)
    G = shear_modulus_details(pk).value
    errs, tans = [], []
    for omega in (0.1, 0.03, 0.01):
        m = dynamic_moduli.measure(pk, "oscillatory", gamma0=1e-4, omega=omega, cycles=4)
        errs.append(abs(m.value - G) / G)
        tans.append(m.residual)
        assert m.info["loss_modulus"] > 0
    assert errs[2] < errs[1] / 3 and errs[2] < 2e-3
    assert tans[0] > tans[1] > tans[2]
    assert errs[-1] < 0.02


def test_quasistatic_residual_flags_a_contact_change(jammed):
    """The alpha = 0.001 packing changes a contact inside the strain window +-1e-4 (the seed's
    gamma0), not inside +-1e-5: the stress-strain curvature (``residual``) is O(1) there, and
    the finite-strain G is not the linear modulus; in the linear window both agree."""
    pk = jammed(alpha=0.001)
    G = shear_modulus_details(pk).value
    wide = dynamic_moduli.measure(pk, "quasistatic", gamma0=1e-4, force_tol=1e-12)
    narrow = dynamic_moduli.measure(pk, "quasistatic", gamma0=1e-5, force_tol=1e-12)
    assert wide.residual > 0.1 and abs(wide.value / G - 1) > 0.1
    assert narrow.residual < 1e-3 and narrow.value == pytest.approx(G, rel=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("alpha, gamma0", [(0.0, 1e-4), (0.001, 1e-5)])
def test_oscillatory_seed_parameters_match_linear_response(jammed, alpha, gamma0):
    """Omega = 1e-4, four cycles (seed): 5e6 MD steps, ~80 s each. gamma0 is the seed's 1e-4
    where the packing responds linearly over +-gamma0; the alpha = 0.001 packing changes a
    contact inside +-1e-4 (``test_quasistatic_residual_flags_a_contact_change``; G' is then
    3.4 % below G, the finite strain's physics), so it is sheared by 1e-5. In the linear
    window G' is the linear-response G to within the loss tangent's O(Omega^2) correction."""
    pk = jammed(alpha=alpha)
    G = shear_modulus_details(pk).value
    assert dynamic_moduli.measure(pk, "quasistatic", gamma0=gamma0,
                                  force_tol=1e-12).residual < 1e-3   # the window is linear
    m = engine.elasticity.shear_modulus_details(pk, "oscillatory", gamma0=gamma0, omega=1e-4,
                                                cycles=4)
    assert m.method == "oscillatory"
    assert m.value == pytest.approx(G, rel=1e-4)
    assert m.residual < 1e-3


@pytest.mark.parametrize("method", ["oscillatory", "quasistatic"])
def test_dynamic_methods_leave_the_input_alone(jammed, method):
    pk = jammed(alpha=0.001)
    x, v, L, g = pk.positions.copy(), pk.velocities.copy(), pk.L, pk.strain
    G = engine.shear_modulus(pk, method, gamma0=1e-5, omega=0.1, cycles=1, force_tol=1e-11)
    assert np.isfinite(G) and G > 0
    assert np.array_equal(pk.positions, x) and np.array_equal(pk.velocities, v)
    assert (pk.L, pk.strain) == (L, g)


def test_dynamic_methods_validate_their_input(jammed):
    pk = jammed(alpha=0.0)
    with pytest.raises(ValueError, match="method"):
        dynamic_moduli.measure(pk, "creep")
    with pytest.raises(ValueError, match="gamma0"):
        dynamic_moduli.measure(pk, "quasistatic", gamma0=-1.0)
    with pytest.raises(ValueError, match="omega"):
        dynamic_moduli.measure(pk, "oscillatory", omega=0.0)
    with pytest.raises(ValueError, match="cycles"):
        dynamic_moduli.measure(pk, "oscillatory", cycles=0)


def test_linear_response_rejects_options_it_does_not_take(jammed):
    """An option of the dynamic methods (or a typo) given to the linear response was ignored
    silently; it is an error naming it, while solver still passes."""
    pk = jammed(alpha=0.0)
    with pytest.raises(ValueError, match="omega: not an option of the linear-response"):
        engine.shear_modulus(pk, omega=1e-3)
    assert engine.shear_modulus(pk, solver="direct") == pytest.approx(engine.shear_modulus(pk))


def test_relax_at_strain_respects_lees_edwards(jammed):
    """Relaxing a strained packing with the sheared kernel reaches true (LE) force balance."""
    pk = dynamic_moduli.sheared_copy(jammed(alpha=0.0), 0.01)
    q = dynamic_moduli.relax_at_strain(pk, 1e-11)
    F = engine.observables.net_forces(q)
    assert np.max(np.abs(F)) < 1e-10
    assert q.strain == pk.strain


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_cg_and_direct_solves_agree(jammed, alpha):
    """The two non-affine solvers (CG is the default above elasticity.DIRECT_MAX_DOF)."""
    pk = jammed(alpha=alpha)
    cg = shear_modulus_details(pk, solver="cg")
    lu = shear_modulus_details(pk, solver="direct")
    assert cg.value == pytest.approx(lu.value, rel=1e-9)
    assert cg.residual < 1e-8 and lu.residual < 1e-12
    assert cg.info["solver"] == "cg" and cg.info["cg_stopped"] == "converged"
    assert lu.info["solver"] == "direct" and "cg_iterations" not in lu.info
    assert engine.bulk_modulus(pk, solver="cg") == pytest.approx(engine.bulk_modulus(pk), rel=1e-9)
    with pytest.raises(ValueError, match="solver"):
        shear_modulus_details(pk, solver="magic")


def _shear_system(pk):
    """The stressed Hessian M (a PairHessian) and the affine force field Xi of simple xy shear
    (as elasticity)."""
    from engine.elasticity import _affine_forces, _strain_derivative
    from engine.hessian import hessian_blocks
    M, pairs, B, keep, (i, j) = hessian_blocks(pk, stressed=True, remove_rattlers=True)
    return M, _affine_forces(B, _strain_derivative(pairs.sep, "shear", "xy"), keep.size, i, j)[1]


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_cg_converges_on_a_jammed_packing(jammed, alpha):
    from engine import elasticity as el
    M, Xi = _shear_system(jammed(alpha=alpha))
    stats = {}
    u = el._solve_cg(M, Xi, stats)
    assert stats["stopped"] == "converged" and stats["iterations"] < el.CG_MAX_ITER
    assert el._residual(M, u, Xi, np.linalg.norm(Xi)) < 1e-9


def _spring_ring(n, k):
    """The PairHessian of a ring of n springs k_i (between i and i + 1 mod n), isotropic:
    B_i = k_i I, so every axis is the ring's Laplacian, and a random balanced load Xi."""
    from engine.hessian import PairHessian
    i, j = np.arange(n), (np.arange(n) + 1) % n
    H = PairHessian(n, np.minimum(i, j), np.maximum(i, j), k[:, None, None] * np.eye(3))
    Xi = np.random.default_rng(2).normal(size=3 * n)
    return H, (Xi.reshape(-1, 3) - Xi.reshape(-1, 3).mean(axis=0)).ravel()


def test_pair_hessian_applies_the_assembled_matrix(jammed):
    """The matrix-free product of the PairHessian equals the assembled CSR matrix's, on a
    cohesive jammed packing (rattlers removed) and a random vector."""
    M, _ = _shear_system(jammed(alpha=0.001))
    u = np.random.default_rng(3).normal(size=M.shape[0])
    ref = M.tocsr() @ u
    assert np.abs(M @ u - ref).max() < 1e-12 * np.abs(ref).max()


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_direct_solve_in_nested_dissection_order_matches_a_dense_solve(jammed, alpha):
    """The sparse LU in METIS order (``_particle_order``) against numpy's dense solve of the
    same pinned system, for the PairHessian and for the same matrix handed over assembled."""
    from engine import elasticity as el
    M, Xi = _shear_system(jammed(alpha=alpha))
    n = M.n
    p = el._particle_order(M.tocsr())
    assert np.array_equal(np.sort(p), np.arange(n))
    assert np.array_equal(p, el._particle_order(M.tocsr()))  # deterministic
    A = M.tocsr().toarray()
    ref = np.zeros_like(Xi)
    ref[3:] = np.linalg.solve(A[3:, 3:], Xi[3:])
    for H in (M, M.tocsr()):
        u = el._solve_direct(H, Xi)
        assert np.abs(u - ref).max() < 1e-9 * np.abs(ref).max()
        assert el._residual(M, u, Xi, np.linalg.norm(Xi)) < 1e-12


def test_cg_gives_up_early_when_off_course_and_the_direct_solve_takes_over(monkeypatch):
    """A ring of 3000 unequal springs (per axis): CG needs ~ n/2 = 1500 iterations, here past
    CG_MAX_ITER (set to 1000); it must stop at a residual check, well before, and ``_solve``
    still succeeds."""
    from engine import elasticity as el
    monkeypatch.setattr(el, "CG_MAX_ITER", 1000)
    H, Xi = _spring_ring(3000, np.random.default_rng(1).uniform(0.5, 1.5, 3000))
    stats = {}
    assert el._solve_cg(H, Xi, stats) is None
    assert stats["stopped"] == "off course"
    assert stats["iterations"] <= el.CG_MAX_ITER // 2
    u, res = el._solve(H, Xi, solver="cg")
    assert res < 1e-10


def test_cg_on_the_ring_matches_the_direct_solve():
    """Given the iterations (CG_MAX_ITER), CG converges on the same ring, to the direct
    solution's Xi^T u (the energy of the non-affine response) and the same residual class."""
    from engine import elasticity as el
    H, Xi = _spring_ring(300, np.random.default_rng(1).uniform(0.5, 1.5, 300))
    stats = {}
    u = el._solve_cg(H, Xi, stats)
    assert stats["stopped"] == "converged"
    ud = el._solve_direct(H, Xi)
    assert Xi @ u == pytest.approx(Xi @ ud, rel=1e-10)
    assert el._residual(H, u, Xi, np.linalg.norm(Xi)) < 1e-10


def test_cg_goes_on_through_negative_curvature_and_says_so():
    """A ring with a few springs of negative stiffness is indefinite. CG does not stop at the
    first direction of negative curvature (the Lanczos recursion still converges here); it
    reports that it met one, and its Xi^T u is the direct solution's (with partial pivoting:
    the symmetric-mode LU's diagonal pivots are inaccurate on this indefinite matrix, which
    ``_solve``'s residual check catches)."""
    from engine import elasticity as el
    k = np.ones(200)
    k[::50] = -0.2
    H, Xi = _spring_ring(200, k)
    stats = {}
    u = el._solve_cg(H, Xi, stats)
    assert stats["negative_curvature"] is True
    assert stats["stopped"] == "converged"
    assert Xi @ u == pytest.approx(Xi @ el._solve_direct(H, Xi, symmetric=False), rel=1e-9)
    stats = {}
    el._solve_cg(_spring_ring(200, np.ones(200))[0], Xi, stats)
    assert stats["negative_curvature"] is False


def _two_rings(n2, k2, scale):
    """Two disjoint spring rings in one PairHessian: 40 unit springs, which CG solves at once,
    and n2 springs k2 whose share of the balanced random load is ``scale`` times smaller."""
    from engine.hessian import PairHessian
    n1 = 40
    i = np.concatenate([np.arange(n1), n1 + np.arange(n2)])
    j = np.concatenate([(np.arange(n1) + 1) % n1, n1 + (np.arange(n2) + 1) % n2])
    k = np.concatenate([np.ones(n1), k2])
    H = PairHessian(n1 + n2, np.minimum(i, j), np.maximum(i, j), k[:, None, None] * np.eye(3))
    Xi = np.random.default_rng(2).normal(size=(n1 + n2, 3))
    Xi[n1:] *= scale
    Xi[:n1] -= Xi[:n1].mean(axis=0)
    Xi[n1:] -= Xi[n1:].mean(axis=0)
    return H, Xi.ravel()


def test_cg_on_an_indefinite_matrix_stops_once_its_residual_stalls():
    """After a direction of negative curvature, CG also judges its course by the recent decay
    (``cg.RECENT_CHECKS``): on two rings whose indefinite one (a spring in 9 at k = -0.4)
    carries 1e-4 of the load, the residual falls fast and then stalls, and CG stops within
    600 iterations, where the mean-rate rule alone does not stop it yet; an indefinite system
    on which CG keeps converging (a spring in 7 at -0.3) still converges."""
    from engine import elasticity as el
    k2 = np.random.default_rng(1).uniform(0.5, 1.5, 1000)
    k2[::9] = -0.4
    stats = {}
    assert el._solve_cg(*_two_rings(1000, k2, 1e-4), stats) is None
    assert stats["stopped"] == "off course" and stats["negative_curvature"]
    assert stats["iterations"] <= 600
    k2 = np.random.default_rng(1).uniform(0.5, 1.5, 400)
    k2[::7] = -0.3
    H, Xi = _two_rings(400, k2, 1e-3)
    stats = {}
    u = el._solve_cg(H, Xi, stats)
    assert stats["stopped"] == "converged" and stats["negative_curvature"]
    assert Xi @ u == pytest.approx(Xi @ el._solve_direct(H, Xi, symmetric=False), rel=1e-8)


def test_cg_never_labels_a_non_finite_solution_converged():
    """A NaN in the blocks makes CG stop as "non-finite" (the label reaches
    ``Modulus.info``), never "converged", and ``_solve_cg`` returns None."""
    from engine import elasticity as el
    k = np.full(30, 2.0)
    H, Xi = _spring_ring(30, k)
    stats = {}
    assert el._solve_cg(H, Xi, stats) is not None and stats["stopped"] == "converged"
    k[5] = np.nan
    H, Xi = _spring_ring(30, k)
    stats = {}
    assert el._solve_cg(H, Xi, stats) is None
    assert stats["stopped"] == "non-finite"


def test_pair_hessian_rejects_bad_input():
    """Bad blocks, indices or vectors are refused before the unchecked kernel sees them."""
    from engine.hessian import PairHessian
    H, _ = _spring_ring(10, np.ones(10))
    with pytest.raises(ValueError, match="u: must have shape"):
        H.matvec(np.zeros(29))
    with pytest.raises(ValueError, match="particle indices"):
        PairHessian(10, [0, 10], [1, 2], np.zeros((2, 3, 3)))
    B = np.zeros((1, 3, 3))
    B[0, 0, 1] = 1.0
    with pytest.raises(ValueError, match="symmetric"):
        PairHessian(10, [0], [1], B)


@pytest.mark.slow
def test_negative_G_near_a_shear_instability_is_the_quasistatic_modulus():
    """The linear-response G of a repulsive packing at rest can be negative: near a shear
    instability (a soft mode of M) the non-affine relaxation exceeds the affine modulus, as the
    stress-strain slope does before a plastic event. Runs like the demo sweep's alpha = 0 ones
    meet such states on compression at phi = 0.630-0.640; which runs and states, depends on
    the round-off, so the seeds are tried in turn until one has such a state. Each stored
    configuration is relaxed further, to max |F_i| < 1e-13: near the instability a soft mode
    (lambda ~ 1e-4) turns the run's residual force (force_tol 1e-9) into displacements that
    move G by ~1e-3, so the run's own G is compared loosely. On the relaxed configuration,
    shearing quasistatically by +-1e-7 gives the linear-response G, and M has no negative mode
    there. The residual forces (force_tol 1e-13) leave ~1e-13 in the stress, so the +-1e-7
    shear resolves G to QS_RESOLUTION ~ 1e-13 / 2e-7 absolute: the two routes are compared to
    1e-4 relative or that, and states with |G| below G_RESOLUTION are left out (a state at the
    jamming onset had G = -5e-8; one at phi = 0.638, G = -2.3e-3, agreed to 6e-7)."""
    G_RESOLUTION, QS_RESOLUTION = 1e-4, 1e-6
    phis = [round(0.630 + 0.001 * k, 3) for k in range(11)]
    checked = 0
    for seed in range(2, 14):
        spec = engine.RunSpec(N=256, alpha=0.0, seed=seed,
                              phi=dict(phi_initial=0.3, phi_max=0.64, phi_min=0.63, dphi=0.001),
                              relax=dict(mode="converged", time=100.0, time_max=2000.0,
                                         force_tol=1e-9),
                              measure=dict(G=dict(method="linear_response", every=1),
                                           snapshot=dict(phi=phis, branch="compression")))
        ds = engine.run(spec)
        for s in range(ds.sizes["snapshot"]):
            k = int(ds.snapshot_index[s])
            G = float(ds.G[k])
            if not (G < -G_RESOLUTION and bool(ds.converged[k])):
                continue
            pk = engine.relax(engine.Packing(ds.positions[s].values, float(ds.L[k]),
                                             alpha=0.0), force_tol=1e-13, time_max=1e6)
            G_lr = engine.shear_modulus(pk)
            assert G_lr == pytest.approx(G, rel=1e-2), (seed, float(ds.phi[k]))
            qs = dynamic_moduli.measure(pk, "quasistatic", gamma0=1e-7, force_tol=1e-13,
                                        time_max=1e6)
            assert G_lr < 0 and qs.value == pytest.approx(G_lr, rel=1e-4, abs=QS_RESOLUTION), \
                (seed, float(ds.phi[k]))
            w = np.linalg.eigvalsh(hessian(pk, stressed=True, remove_rattlers=True).toarray())
            assert w[0] > -1e-10             # a stable minimum: the negative G is not a saddle
            checked += 1
        if checked:
            break
    assert checked >= 1, "no converged state with G < -1e-4 for seeds 2-13 (the premise moved)"


def tensioned_strings(alpha=0.05, b=0.93, cells=4):
    """A simple-cubic frame of strings under tension: nodes at the sites of a cubic lattice of
    spacing 2b, each joined to its six neighbours by a string of two pairs of length b through
    a midpoint particle. b lies in the stabilising attractive regime (1 - 2 alpha, 1 - alpha),
    where f(b) < 0 (tension) and s = +1. Every midpoint has two neighbours, so the Z rule
    makes rattlers of them all, and then of the nodes."""
    g = np.arange(cells)
    nodes = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) * 2 * b
    x = np.concatenate([nodes, nodes + [b, 0, 0], nodes + [0, b, 0], nodes + [0, 0, b]]) + 0.1
    return engine.Packing(x, 2 * b * cells, alpha)


def test_strings_under_tension_have_the_modulus_of_their_tension():
    """Simple shear x -> x + gamma y tilts the strings along y: the nodes move affinely (every
    node is a centre of symmetry) and a midpoint stays on its string's line, so each y string
    of length 2b lengthens by 2b gamma^2 / 2 against its tension T = -f(b). One y string per
    cell of volume (2b)^3: G = T 2b / (2b)^3 = -f(b) / (4 b^2), and p = f(b) / (4 b^2)
    (six pairs of length b per cell). The Z rule finds no network here, but the midpoints'
    blocks are positive definite (tension across each pair), so none is floppy."""
    alpha, b = 0.05, 0.93
    pk = tensioned_strings(alpha, b)
    f = float(engine.pair_force(b, alpha))
    assert f < 0 and engine.stiffness_sign(b, alpha) == 1
    assert engine.contacts(pk).n_rattlers == pk.N          # every particle a Z-rule rattler
    assert engine.pressure(pk) == pytest.approx(f / (4 * b * b), rel=1e-12)
    assert engine.shear_modulus(pk) == pytest.approx(-f / (4 * b * b), rel=1e-10)


def test_particles_under_tension_with_fewer_than_four_neighbours_carry_shear_stress():
    """A relaxed cohesive packing (alpha = 0.05) with Z-rule rattlers, some held by pairs in
    tension: linear response (which keeps them) against quasistatic shear (strain, relax, the
    stress difference), which sees every particle. Leaving all the Z-rule rattlers out of M,
    the rule before, fails this comparison."""
    pk = engine.relax(engine.random_packing(200, 0.3, 1, 0.05).rescaled(0.55), force_tol=1e-12)
    c = engine.contacts(pk)
    assert c.rigid and c.n_rattlers > 10
    lr = engine.shear_modulus(pk)
    qs = shear_modulus_details(pk, "quasistatic", gamma0=1e-5, force_tol=1e-9, eta=1.0)
    assert lr == pytest.approx(qs.value, rel=1e-3)
    _, _, _, keep, _ = hessian_blocks(pk, remove_rattlers="floppy")
    assert c.n_rattlers > pk.N - keep.size > 0  # some rattlers floppy, some kept


def test_without_tension_the_floppy_rule_is_the_z_rule():
    """At alpha = 0 no pair is in tension, so the linear response leaves out exactly the Z
    rule's rattlers, also on a state short of its minimum (a fixed relaxation's leftover
    forces give a 3-contact rattler a positive-definite block); at alpha = 0.05 it keeps some
    of them, each with a pair in tension."""
    pk = engine.random_packing(200, 0.3, 2, 0.0).rescaled(0.66)
    sim = Simulation(pk, eta=1.0, dt=0.05)
    sim.advance(400)                                        # damped, not yet at rest
    pk = sim.packing()
    c = engine.contacts(pk)
    assert c.n_rattlers > 0
    np.testing.assert_array_equal(floppy_rattlers(pk, pairs_within_cutoff(pk)), c.rattler)
    pk = engine.relax(engine.random_packing(200, 0.3, 2, 0.05).rescaled(0.55), force_tol=1e-12)
    pairs = pairs_within_cutoff(pk)
    kept = engine.contacts(pk).rattler & ~floppy_rattlers(pk, pairs)
    assert kept.any()
    held = pairs.i[engine.pair_force(pairs.r, 0.05) < 0], pairs.j[engine.pair_force(pairs.r, 0.05) < 0]
    assert np.isin(np.flatnonzero(kept), np.concatenate(held)).all()
    with pytest.raises(ValueError, match="remove_rattlers"):
        hessian_blocks(pk, remove_rattlers="all")


def test_vdos_keeps_the_strings_with_the_floppy_rule():
    """The string frame's M is positive definite but for the three translations: the floppy
    rule keeps all its 3N - 3 vibrational modes, the Z rule none. M_un, without the tension
    term, is a network of central springs: by Maxwell-Calladine its zero modes number
    3N - (pairs) + (states of self-stress), one self-stress per straight periodic line of
    strings (3 cells^2 of them)."""
    cells = 4
    pk = tensioned_strings(cells=cells)
    floppy = engine.vdos(pk, remove_rattlers="floppy")
    assert int(floppy.n_modes_M) == 3 * pk.N - 3 and int(floppy.n_negative_M) == 0
    pairs = 6 * cells**3
    assert int(floppy.n_zero_Mun) == 3 * pk.N - pairs + 3 * cells**2
    assert int(engine.vdos(pk).n_modes_M) == 0


def test_a_gas_has_zero_modulus_by_every_method():
    """No pair interacts: linear response and quasistatic gave 0, the oscillatory method raised
    (zero storage modulus, the loss tangent undefined). Now 0 too, with an infinite loss
    tangent as its residual."""
    gas = engine.random_packing(64, 0.05, 1)
    assert engine.shear_modulus(gas) == 0.0
    assert engine.shear_modulus(gas, "quasistatic", equilibrium_tol=None) == 0.0
    m = shear_modulus_details(gas, "oscillatory", omega=0.1, cycles=1, equilibrium_tol=None)
    assert m.value == 0.0 and m.residual == float("inf")


@pytest.mark.parametrize("r_c, r_t, held", [(0.55, 0.85, False), (0.79, 0.89, True)])
def test_floppy_rule_keeps_a_pulled_particle_only_if_its_block_is_positive_definite(r_c, r_t,
                                                                                    held):
    """Particle 0 with three pairs (alpha = 0.1): compressed by two along +-x at r_c, pulled by
    one along y at r_t (stabilising attractive, f < 0). Its diagonal block of M (from the
    assembled Hessian) is diag(2 - f_t/r_t, 1 - 2 f_c/r_c, -2 f_c/r_c - f_t/r_t): at
    r_c = 0.55 the z entry is negative (not positive definite, though its largest eigenvalue is
    > 0), so 0 is a rattler, and then so is 3, left with no pair; at r_c = 0.79 the block is
    positive definite and 0 stays, held with 3 by their pair in tension. 1 and 2 (one pair
    each, in compression) are rattlers either way."""
    alpha, c = 0.1, np.array([5.0, 5.0, 5.0])
    x = np.array([c, c + [r_c, 0, 0], c - [r_c, 0, 0], c + [0, r_t, 0]])
    pk = engine.Packing(x, 10.0, alpha)
    lam = np.linalg.eigvalsh(hessian(pk).toarray()[:3, :3])
    assert lam[-1] > 0 and (lam[0] > 0) == held
    rat = floppy_rattlers(pk, pairs_within_cutoff(pk))
    np.testing.assert_array_equal(rat, [not held, True, True, not held])


@pytest.mark.parametrize("gdot", [0.0, 2e-3])
def test_oscillatory_stress_sample_is_the_stress_tensor(gdot):
    """The oscillatory method's sigma_xy sample (its own Numba sum) against
    observables.stress_tensor with the kinetic and damping parts at the same shear rate: an
    unrelaxed cohesive configuration (all three force regimes) moving under Lees–Edwards strain.
    The shear flow's damping is what the loss modulus measures."""
    from engine import neighbours
    pk = engine.random_packing(150, 0.3, 3, alpha=0.1).rescaled(0.6)
    rng = np.random.default_rng(2)
    pk = pk.with_(velocities=1e-2 * rng.standard_normal(pk.positions.shape), strain=0.23)
    start, nbr = neighbours.build(pk.positions, pk.L, pk.strain, 1.0)
    got = dynamic_moduli._sigma_xy(pk.positions, pk.velocities, start, nbr, pk.L, pk.strain,
                                   pk.alpha, 0.7, gdot)
    want = -engine.stress_tensor(pk, kinetic=True, eta=0.7, gdot=gdot)[0, 1]
    assert got == pytest.approx(want, rel=1e-10)
    if gdot:  # the flow term is resolved
        assert abs(want + engine.stress_tensor(pk, kinetic=True, eta=0.7)[0, 1]) > 1e-6 * abs(want)
