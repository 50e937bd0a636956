"""FIRE reaches the same nearby minimum as the seed's damped dynamics, much sooner."""

import numpy as np
import pytest

import engine
from engine.observables import net_forces
from engine.simulation import Simulation


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_fire_and_damped_dynamics_reach_the_same_minimum(jammed, alpha):
    pk = jammed(alpha=alpha).rescaled(0.70 + 1e-4)  # a small affine step, as in the protocol
    fire = Simulation(pk, eta=1.0, dt=0.05)
    steps_fire, ok, _ = fire.minimize(1e-11, 1e4)
    assert ok
    damped = Simulation(pk, eta=1.0, dt=0.05)
    damped.advance(400000, ftol=1e-11, ketol=1e-22, check_every=20)
    a, b = fire.packing(), damped.packing()
    assert np.abs(net_forces(a)).max() < 1e-11
    d = engine.box.min_image_array(a.positions - b.positions, a.L, 0.0)
    assert np.abs(d).max() < 1e-6
    assert engine.potential_energy(a) == pytest.approx(engine.potential_energy(b), rel=1e-9)
    assert engine.pressure(a) == pytest.approx(engine.pressure(b), rel=1e-6)


def test_relax_lowers_energy_to_equilibrium():
    pk = engine.random_packing(150, 0.3, 4).rescaled(0.68)
    r = engine.relax(pk, force_tol=1e-10)
    assert engine.potential_energy(r) < engine.potential_energy(pk)
    assert np.sqrt((net_forces(r) ** 2).sum(1)).max() < 1e-10
    assert np.all(r.velocities == 0)


def test_relax_reports_failure():
    pk = engine.random_packing(150, 0.3, 4).rescaled(0.68)
    with pytest.raises(engine.EngineError, match="not converged"):
        engine.relax(pk, force_tol=1e-14, time_max=1.0)


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_fire_first_reaches_the_damped_first_state_in_fewer_steps(jammed, alpha):
    """Converged mode on a rigid packing: FIRE at once (the default) and the seed's damped
    dynamics first (then FIRE) end in the same minimum; FIRE at once takes fewer steps."""
    out = {}
    for fire_first in (True, False):
        sim = Simulation(jammed(alpha=alpha), eta=1.0, dt=0.05)
        assert sim.at_rest  # handed over relaxed
        sim.rescale(0.70 + 1e-4)  # a small protocol step from the minimum
        r = sim.relax(100.0, mode="converged", force_tol=1e-11, fire_first=fire_first)
        assert r.converged and r.max_force < 1e-11
        out[fire_first] = (r, sim.packing())
    (ra, a), (rb, b) = out[True], out[False]
    d = engine.box.min_image_array(a.positions - b.positions, a.L, 0.0)
    assert np.abs(d).max() < 1e-6
    assert engine.pressure(a) == pytest.approx(engine.pressure(b), rel=1e-6)
    assert ra.steps < rb.steps


class _SeenUnjammed(Simulation):
    """Reports every packing as unjammed after FIRE: forces the restore of FIRE-first."""

    def solid(self):
        return False


def test_fire_first_is_undone_exactly_when_the_packing_unjams(jammed):
    """FIRE-first whose result is not rigid (the step unjammed the packing) restores the state
    bit for bit and relaxes as without it (fire_first=False): a packing that unjams becomes
    whatever the damped dynamics make of it, never a state frozen by FIRE."""
    res = {}
    for fire_first in (True, False):
        sim = _SeenUnjammed(jammed(alpha=0.001), eta=1.0, dt=0.05)
        sim.rescale(0.70 + 1e-3)
        r = sim.relax(20.0, mode="converged", force_tol=1e-11, fire_first=fire_first)
        res[fire_first] = (r, sim.x.copy(), sim.v.copy(), sim.fire_first_restored)
    (ra, xa, va, na), (rb, xb, vb, nb) = res[True], res[False]
    assert (na, nb) == (1, 0) and ra.steps == 400  # restored, then 20 tau of damped dynamics
    assert ra == rb
    assert np.array_equal(xa, xb) and np.array_equal(va, vb)


def test_fire_first_out_of_time_ends_unconverged_where_fire_stopped(jammed):
    """A rigid packing whose FIRE-first runs out of time_max keeps FIRE's state, unconverged
    (not restored and relaxed a second time), after about time_max of FIRE time."""
    sim = Simulation(jammed(alpha=0.001), eta=1.0, dt=0.05)
    sim.rescale(0.70 + 1e-3)
    u0 = engine.potential_energy(sim.packing())
    r = sim.relax(2.0, mode="converged", force_tol=1e-12, time_max=2.0, fire_first=True)
    assert sim.fire_first_restored == 0 and not r.converged
    assert 2.0 <= r.time < 2.5 and r.skipped == 0
    assert engine.potential_energy(sim.packing()) < u0 and np.all(sim.v == 0)


def test_fire_first_only_from_a_minimum_and_for_small_steps(jammed):
    """A random placement or a large step is relaxed by the damped dynamics (FIRE at once would
    be a quench): the relaxation is then bitwise the one without fire_first."""
    cases = {"random placement": lambda: Simulation(engine.random_packing(120, 0.3, 2, 0.3), dt=0.01),
             "large step": lambda: Simulation(jammed(alpha=0.001))}
    for name, make in cases.items():
        runs = []
        for fire_first in (True, False):
            sim = make()
            if name == "large step":
                sim.rescale(0.72)  # |d ln L| = 9e-3
            assert sim.solid(), name
            r = sim.relax(50.0, mode="converged", force_tol=1e-9, fire_first=fire_first)
            runs.append((r, sim.x.copy()))
        assert runs[0][0] == runs[1][0], name
        assert np.array_equal(runs[0][1], runs[1][1]), name


def test_fire_first_relaxes_a_bonded_cohesive_gas_like_the_dynamics():
    """Clusters of a dilute cohesive gas at rest, expanded by a small step: FIRE at once (its
    bonds unchanged) and the damped dynamics end in the same state."""
    sim0 = Simulation(engine.random_packing(300, 0.1, 3, 0.01))
    sim0.relax(100.0, mode="converged", force_tol=1e-12)
    assert sim0.at_rest and not sim0.contacts().rigid and sim0.contacts().n_interacting > 0
    rest = sim0.packing()
    out = {}
    for fire_first in (True, False):
        sim = Simulation(rest)
        sim.rescale(0.0999)  # expanding: no pair can form, and the bonds hold
        r = sim.relax(100.0, mode="converged", force_tol=1e-12, fire_first=fire_first)
        assert r.converged
        out[fire_first] = (r, sim.packing(), sim.fire_first_restored)
    (ra, a, na), (rb, b, _) = out[True], out[False]
    assert na == 0 and ra.steps < rb.steps  # FIRE-first was used, and was cheaper
    d = engine.box.min_image_array(a.positions - b.positions, a.L, 0.0)
    assert np.abs(d).max() < 1e-5
    assert engine.potential_energy(a) == pytest.approx(engine.potential_energy(b), rel=1e-6)


def test_fire_first_steps_of_either_sign_and_none(jammed):
    """Compression, a relaxation without a step, decompression (the predictor's ratio -1 and a
    step of zero): every relaxation converges at rest with FIRE-first."""
    sim = Simulation(jammed(alpha=0.001), eta=1.0, dt=0.05)
    taken = []
    fire_first = sim._fire_first
    sim._fire_first = lambda *a: taken.append(fire_first(*a)) or taken[-1]
    for phi in (0.7001, 0.7002, None, None, 0.7001, 0.7):
        if phi is not None:
            sim.rescale(phi)
        r = sim.relax(100.0, mode="converged", force_tol=1e-10, fire_first=True)
        assert r.converged and sim.at_rest
    assert len(taken) == 6 and all(t is not None for t in taken)  # FIRE-first every time


@pytest.mark.parametrize("padded", [False, True])
def test_fire_sees_a_nan_at_once_wherever_it_sits(jammed, pad4, padded):
    """A NaN in one particle's position stops FIRE at its first step, whichever particle it is
    (the max-force reduction once let a later, finite particle overwrite the NaN, so that FIRE
    noticed only after the NaN had spread to a particle further down the array); the same for
    the padded variant."""
    from engine.minimize import FIRE_NONFINITE, fire_steps, padded_fire_steps
    pk = jammed(alpha=0.001)
    for i in (0, pk.N // 2, pk.N - 1):
        sim = Simulation(pk, eta=0.0, dt=0.05)
        sim.rebuild()
        sim.x[i, 0] = np.nan
        state = np.array([0.05, 0.4, 0.1, 0.0, 0.0])
        arrays = (sim.x, sim.v, sim.F, sim.disp)
        run = padded_fire_steps() if padded else fire_steps
        n, status = run(*(pad4(*arrays) if padded else arrays), sim.start, sim.nbr,
                        sim.mid, sim.L, 0.0, sim.alpha, state, 1e-10, sim.skin, 10, 100.0)
        assert (n, status) == (0, FIRE_NONFINITE), i


def _perturbed(pk, seed):
    """pk with every position moved by a random 2e-3 and at rest: off its minimum, for FIRE."""
    dx = np.random.default_rng(seed).normal(0, 2e-3, pk.positions.shape)
    return pk.with_(positions=pk.positions + dx, velocities=np.zeros_like(pk.positions))


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_fire_on_its_sublist_moves_exactly_as_on_the_verlet_list(jammed, pad4, alpha):
    """``Simulation.minimize`` runs FIRE (its padded variant) on the pairs within
    1 + INNER_SKIN only: while no Verlet-list rebuild intervenes, its path is bit for bit
    that of the same FIRE on the whole list."""
    from engine.minimize import padded_fire_steps
    from engine.simulation import FIRE_DT_MAX, FIRE_DT_MAX_STEPS, Simulation
    pk = jammed(alpha=alpha)
    pk = _perturbed(pk, 5)
    a, b = Simulation(pk), Simulation(pk)
    steps, conv, _ = a.minimize(1e-9, 500.0)
    dt_max = min(FIRE_DT_MAX_STEPS * b.dt, FIRE_DT_MAX)
    state = np.array([min(b.dt, dt_max), dt_max, 0.1, 0.0, 0.0])
    x, v, F, disp = pad4(b.x, b.v, b.F, b.disp)
    n, status = padded_fire_steps()(x, v, F, disp, b.start, b.nbr, b.mid, b.L, b.gamma,
                                    b.alpha, state, 1e-9, b.skin, steps + 10, 500.0)
    assert a.n_builds == b.n_builds == 1 and conv and n == steps
    assert np.array_equal(a.x, x[:, :3])


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_padded_fire_agrees_with_the_three_component_fire(jammed, pad4, alpha):
    """The padded FIRE (``minimize.padded_fire_steps``: (N, 4) arrays, its forces with the
    fast-math flags and the SLP vectoriser) takes the path of ``fire_steps`` to round-off:
    after 200 steps from a perturbed packing the positions agree to 1e-10 and the FIRE state
    (time step, mixing, FIRE time) to 1e-9 relative, the padding stays exactly zero, and
    max |F_i| has fallen."""
    from engine.minimize import elastic_forces, fire_steps, padded_fire_steps
    pk = _perturbed(jammed(alpha=alpha), 8)
    sim = Simulation(pk)
    x3, v3, F3, d3 = sim.x.copy(), sim.v.copy(), np.zeros_like(sim.x), np.zeros_like(sim.x)
    x4, v4, F4, d4 = pad4(x3, v3, F3, d3)
    s3, s4 = np.array([0.05, 0.4, 0.1, 0.0, 0.0]), np.array([0.05, 0.4, 0.1, 0.0, 0.0])
    args = (sim.start, sim.nbr, sim.mid, sim.L, 0.0, sim.alpha)
    f0 = elastic_forces(x3, *args, np.zeros_like(x3))
    n3, st3 = fire_steps(x3, v3, F3, d3, *args, s3, 1e-12, 10.0, 200, 1e4)
    n4, st4 = padded_fire_steps()(x4, v4, F4, d4, *args, s4, 1e-12, 10.0, 200, 1e4)
    assert n3 == n4 == 200 and st3 == st4
    assert np.abs(x4[:, :3] - x3).max() < 1e-10
    assert np.allclose(s4, s3, rtol=1e-9, atol=0.0)
    assert not np.any(x4[:, 3]) and not np.any(v4[:, 3]) and not np.any(F4[:, 3])
    assert elastic_forces(x3, *args, np.zeros_like(x3)) < 1e-2 * f0


def test_fire_with_a_skin_below_the_sublist_skin_uses_the_verlet_list(jammed):
    """``engine.skin`` may be set below INNER_SKIN: FIRE then works on the Verlet list itself
    and still reaches equilibrium."""
    from engine.simulation import INNER_SKIN, Simulation
    pk = jammed(alpha=0.001)
    pk = _perturbed(pk, 6)
    sim = Simulation(pk, skin=0.5 * INNER_SKIN)
    steps, conv, _ = sim.minimize(1e-9, 2000.0)
    assert conv and sim._elastic_max_force() < 1e-9 and sim.n_builds > 1


def test_converged_mode_leaves_a_gas_with_floating_clusters_moving():
    """A cohesive gas with rigid clusters (a non-rattler network that neither wraps the box
    nor holds every particle) is a moving gas, not a solid to finish by FIRE: the converged
    mode runs it for T_R exactly as the fixed mode does, bitwise, instead of stopping every
    particle (referee review, 2026-12-21). Once the network wraps the box, FIRE finishes it
    (velocities 0)."""
    import copy
    sim = Simulation(engine.random_packing(200, 0.30, 5, alpha=0.05))
    seen = set()
    for phi in np.round(np.arange(0.30, 0.385, 0.01), 2):
        sim.rescale(phi)
        twin = copy.deepcopy(sim)
        twin.relax(100.0, mode="fixed")
        r = sim.relax(100.0, mode="converged")
        c = sim.contacts()
        seen.add((c.rigid, c.solid))
        if not c.solid:
            assert r.time == 100.0 and not r.converged
            assert np.array_equal(sim.x, twin.x) and np.array_equal(sim.v, twin.v), phi
            assert np.any(sim.v != 0)
        else:
            assert not np.any(sim.v) and r.time > 100.0
    assert {(True, False), (True, True)} <= seen  # floating clusters, then a wrapping network
