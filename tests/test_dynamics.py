"""SLLOD leapfrog: conservation, energy drift and its dt^2 scaling, shear and box-rate terms."""

import numpy as np
import pytest

import engine
from engine.simulation import Simulation
from engine import integrate as ig


def total_energy(sim):
    pk = sim.packing()
    # leapfrog velocities live at half steps: average the neighbouring half steps' kinetic energy
    return engine.potential_energy(pk)


def _energy_series(pk, dt, T, seed=0):
    rng = np.random.default_rng(seed)
    v = 1e-3 * rng.standard_normal(pk.positions.shape)
    v -= v.mean(0)
    sim = Simulation(pk.with_(velocities=v), eta=0.0, dt=dt)
    E = []
    n = int(round(T / dt))
    every = max(1, n // 200)
    for _ in range(n // every):
        sim.advance(every)
        # kinetic energy at integer time: v(t) ~ v(t - dt/2) + dt/2 F(t)
        sim._forces_now()
        vt = sim.v + 0.5 * dt * sim.F
        E.append(engine.potential_energy(sim.packing()) + 0.5 * np.sum(vt**2))
    return np.array(E), sim


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_momentum_conserved_without_damping(jammed, alpha):
    pk = jammed(alpha=alpha)
    rng = np.random.default_rng(2)
    v = 1e-3 * rng.standard_normal(pk.positions.shape)
    v -= v.mean(0)
    sim = Simulation(pk.with_(velocities=v), eta=0.0, dt=0.05)
    sim.advance(2000)
    assert np.abs(sim.v.sum(0)).max() < 1e-13


def test_damping_conserves_momentum_and_dissipates(jammed):
    """Damping only takes energy out: the total energy after every kernel call (whichever
    kernel the advance runs, padded on the sub-list or not) stays at or below the start's,
    and the kinetic energy decays."""
    pk = jammed()
    rng = np.random.default_rng(4)
    v = 1e-3 * rng.standard_normal(pk.positions.shape)
    v -= v.mean(0)
    sim = Simulation(pk.with_(velocities=v), eta=1.0, dt=0.05)
    ke0 = 0.5 * np.sum(sim.v**2)
    E0 = sim.energy()
    energies = []
    sim.advance(500, on_chunk=lambda n: energies.append(sim.energy()))
    assert energies and max(energies) <= E0 + 0.01 * ke0  # (half-step velocities: not exact)
    assert np.abs(sim.v.sum(0)).max() < 1e-13
    assert 0.5 * np.sum(sim.v**2) < 0.1 * ke0


def test_energy_drift_bounded_and_scales_as_dt_squared(jammed):
    pk = jammed()
    E1, _ = _energy_series(pk, 0.05, 500.0)
    E2, _ = _energy_series(pk, 0.025, 500.0)
    U0 = engine.potential_energy(pk)
    dev1 = np.max(np.abs(E1 - E1[0])) / U0
    dev2 = np.max(np.abs(E2 - E2[0])) / U0
    assert dev1 < 1e-4
    assert 2.5 < dev1 / dev2 < 6.0  # ~4 for a second-order integrator


def test_uniform_shear_is_steady_state_of_sllod():
    """Particles far apart, no velocities: SLLOD moves them affinely with the flow, v stays 0."""
    pk = engine.random_packing(64, 0.02, 1)
    sim = Simulation(pk, eta=1.0, dt=0.05)
    x0 = sim.x.copy()
    sim.advance(100, gdot=1e-3)
    assert np.all(sim.v == 0.0)
    assert sim.gamma == pytest.approx(100 * 0.05 * 1e-3)
    # each particle moved by gdot t y (up to the Lees–Edwards wrap, absent at this small strain)
    dx = sim.x[:, 0] - x0[:, 0]
    expected = 1e-3 * 0.05 * 100 * x0[:, 1]
    np.testing.assert_allclose(np.mod(dx - expected + 1, pk.L) - 1, 0, atol=1e-9)


def test_box_rate_scales_affinely():
    pk = engine.random_packing(64, 0.02, 2)
    sim = Simulation(pk, eta=1.0, dt=0.05)
    L0 = sim.L
    x0 = sim.x.copy()
    # barostat with p = 0 and target 1e-3: edot = -1e-4 per tau
    sim.advance(100, barostat=(1e-3, 10.0, 1.0, 0.0))
    lam = (1 - 1e-4 * 0.05) ** 100
    assert sim.L == pytest.approx(L0 * lam, rel=1e-12)
    np.testing.assert_allclose(sim.x, x0 * lam, rtol=1e-10)


@pytest.mark.parametrize("sheared, rated", [(True, False), (False, True), (True, True)])
def test_damping_uses_the_lab_frame_relative_velocity(sheared, rated):
    """Seed Eq. S5: the damping force acts on the normal component of the lab-frame relative
    velocity v_i - v_j + gdot y_ij e_x + edot r_ij. Two overlapping particles at rest (zero
    peculiar velocities) in a flow: the step's force is f(r) n minus eta times the flow's
    normal relative velocity, (gdot y_ij x_ij / r + edot r) n."""
    alpha, eta, gdot, edot = 0.001, 0.7, 3e-3, -2e-3
    rij = np.array([0.5, 0.6, 0.2]) * 0.9 / np.sqrt(0.65)   # |r_ij| = 0.9 < d
    x = np.array([[2.0, 2.0, 2.0], [2.0, 2.0, 2.0]]) - np.array([np.zeros(3), rij])
    sim = Simulation(engine.Packing(x, 5.0, alpha=alpha), eta=eta, dt=0.05)
    par = sim._par(gdot=gdot if sheared else 0.0, p_target=0.0, A=1.0, edot_max=1.0)
    out = sim.out.copy()
    out[ig.O_EDOT] = edot if rated else 0.0  # the box rate the step's damping uses
    F, v, box = np.zeros_like(sim.x), np.zeros_like(sim.x), sim.box.copy()
    run = ig.kernel(True, True, sheared, rated)
    n, status = run(sim.x.copy(), v, F, sim.disp.copy(), sim.start, sim.nbr, sim.mid, box, par,
                    1, 0, out, sim.kemask)
    assert (n, status) == (1, ig.DONE)
    r = np.linalg.norm(rij)
    vn = (gdot * rij[1] * rij[0] / r if sheared else 0.0) + (edot * r if rated else 0.0)
    expected = ((1 - 2 * alpha - r) - eta * vn) * rij / r
    np.testing.assert_allclose(F[0], expected, rtol=1e-12)
    np.testing.assert_allclose(F[1], -expected, rtol=1e-12)


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_specialised_and_general_kernels_agree(jammed, alpha):
    pk = jammed(alpha=alpha)
    rng = np.random.default_rng(5)
    pk = pk.with_(velocities=1e-3 * rng.standard_normal(pk.positions.shape))
    a = Simulation(pk, eta=1.0, dt=0.05, specialise=True)
    b = Simulation(pk, eta=1.0, dt=0.05, specialise=False)
    a.advance(300)
    b.advance(300)
    # (packing(): the specialised kernel leaves positions unwrapped between list rebuilds)
    np.testing.assert_allclose(a.packing().positions, b.packing().positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.v, b.v, rtol=0, atol=1e-12)


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_particles_crossing_the_faces_between_rebuilds(jammed, alpha):
    """A uniform drift carries particles across the faces between list rebuilds, where the
    unsheared kernel leaves them unwrapped and takes the minimum image of boundary pairs only
    (``neighbours.split_rows``). Its trajectory must follow the general kernel's (minimum image
    of every pair, wrapped every step), and its forces the brute-force pair route's."""
    pk = jammed(alpha=alpha)
    rng = np.random.default_rng(6)
    v = 1e-3 * rng.standard_normal(pk.positions.shape) + np.array([0.3, -0.2, 0.25])
    pk = pk.with_(velocities=v)
    a = Simulation(pk, eta=1.0, dt=0.05, specialise=True)
    b = Simulation(pk, eta=1.0, dt=0.05, specialise=False)
    outside = 0
    for _ in range(30):
        a.advance(7)
        b.advance(7)
        outside += int(np.sum((a.x < 0) | (a.x >= a.L)))
        np.testing.assert_allclose(a.packing().positions, b.packing().positions, rtol=0,
                                   atol=1e-11)
        v_now = a.v.copy()
        a.v[:] = 0.0  # the elastic forces only (the brute-force route has no damping)
        a._forces_now()
        a.v[:] = v_now
        F = engine.observables.net_forces(a.packing())
        np.testing.assert_allclose(a.F, F, rtol=0, atol=1e-12)
        # FIRE's force kernel (engine.minimize.elastic_forces) takes the same unwrapped positions
        fmax = np.sqrt(np.max(np.einsum("ij,ij->i", F, F)))
        assert a._elastic_max_force() == pytest.approx(fmax, rel=1e-10, abs=1e-14)
    assert outside > 0 and a.n_builds > 2  # the case was exercised
    assert np.all((a.packing().positions >= 0) & (a.packing().positions < a.L))


def test_specialised_kernel_skips_unused_effects():
    """A repulsive unsheared relaxation compiles a kernel without the attractive branch."""
    k = ig.kernel(False, True, False, False)
    assert k is not ig.kernel(True, True, True, True)
    src = k.py_func.__code__.co_freevars
    assert set(src) >= {"cohesive", "sheared", "rated", "damped"}
    cells = dict(zip(src, [c.cell_contents for c in k.py_func.__closure__]))
    assert cells["cohesive"] is False and cells["sheared"] is False


def test_blow_up_raises_engine_error(jammed):
    pk = jammed()
    sim = Simulation(pk.rescaled(0.9), eta=1.0, dt=5.0, check_dt=False)  # far past the bound
    sim.phi_label = 0.9
    with pytest.raises(engine.EngineError) as e:
        sim.advance(5000)
    assert e.value.step is not None and e.value.phi == 0.9
    assert "step=" in str(e.value)


@pytest.mark.parametrize("cohesive", [False, True])
@pytest.mark.parametrize("damped", [False, True])
@pytest.mark.parametrize("sheared", [False, True])
@pytest.mark.parametrize("rated", [False, True])
def test_every_kernel_reports_a_non_finite_force_at_once(jammed, cohesive, damped, sheared,
                                                         rated):
    """A NaN position gives NaN forces: every specialised kernel stops within the step with
    NONFINITE. (Only the box-rate kernels sum the virial, whose finiteness they check; the others
    see the NaN as the step in the drift loop, ``engine.integrate``.)"""
    pk = jammed(alpha=0.001 if cohesive else 0.0)
    sim = Simulation(pk.with_(velocities=1e-4 * np.ones_like(pk.positions)), eta=1.0, dt=0.05)
    par = sim._par(gdot=1e-3 if sheared else 0.0, p_target=1e-3, A=1.0,
                   edot_max=1e-3 if rated else 0.0)
    i = int(np.argmax(np.diff(sim.start)))  # a particle with listed pairs of its own
    sim.x[i, 0] = np.nan
    run = ig.kernel(cohesive, damped, sheared, rated)
    n, status = run(sim.x, sim.v, sim.F, sim.disp, sim.start, sim.nbr, sim.mid, sim.box, par,
                    100, 0, sim.out, sim.kemask)
    assert status == ig.NONFINITE and n <= 1


@pytest.mark.parametrize("sheared", [False, True])
def test_kernel_stops_at_the_first_step_the_list_may_miss_a_contact(sheared):
    """A moving gas: the kernel returns REBUILD at the first step where twice the largest
    displacement since the build reaches the skin, not a step later or earlier. (The unsheared
    kernel tests a bound on the displacements, and the exact maximum only once the bound
    reaches the limit; the sheared one takes the exact maximum at every step.)"""
    pk = engine.random_packing(300, 0.05, 4, 0.001)
    v = np.random.default_rng(5).normal(0.0, 0.02, pk.positions.shape)
    sim = Simulation(pk.with_(velocities=v), eta=1.0, dt=0.05)
    par = sim._par(gdot=1e-12 if sheared else 0.0)
    run = ig.kernel(True, True, sheared, False)

    def steps(n):  # check_every = -1: no FREE status when no pair interacts
        x, v, F, disp, box, out = (a.copy() for a in (sim.x, sim.v, sim.F, sim.disp, sim.box,
                                                       sim.out))
        done, status = run(x, v, F, disp, sim.start, sim.nbr, sim.mid, box, par, n, -1, out,
                           sim.kemask)
        return done, status, 2.0 * np.sqrt(np.max(np.sum(disp * disp, axis=1)))

    n, status, drift = steps(10_000)
    assert status == ig.REBUILD and n > 5
    assert drift >= sim.skin  # (the box term is 0: no rescale, no strain worth the name)
    done, status, drift = steps(n - 1)
    assert (done, status) == (n - 1, ig.DONE) and drift < sim.skin


def test_kernel_reports_a_step_longer_than_half_the_skin():
    """UNSTABLE exactly when one particle's step exceeds half the skin (the unsheared kernel
    takes the exact steps only when the sum of all of them squared exceeds that)."""
    pk = engine.random_packing(300, 0.05, 4, 0.001)
    sim = Simulation(pk, eta=1.0, dt=0.05)
    run = ig.kernel(True, True, False, False)
    for speed, expected in ((0.99, ig.DONE), (1.01, ig.UNSTABLE)):
        v = np.zeros_like(pk.positions)
        v[:100] = 0.03 * sim.skin / sim.dt  # many small steps: their sum exceeds the limit
        v[7] = [0.0, speed * 0.5 * sim.skin / sim.dt, 0.0]
        x, F, disp, box, out = (a.copy() for a in (sim.x, sim.F, sim.disp, sim.box, sim.out))
        # (check_every = -1: no FREE status when no pair interacts)
        n, status = run(x, v, F, disp, sim.start, sim.nbr, sim.mid, box, sim._par(), 1, -1, out,
                        sim.kemask)
        assert (n, status) == (1, expected), speed


def test_advance_raises_on_a_non_finite_force(jammed):
    """A NaN velocity (NaN damping forces) in a sheared run, whose kernel sums no virial and
    runs no energy monitor, which would see it first: EngineError with the step and phi."""
    pk = jammed(alpha=0.001)
    sim = Simulation(pk, eta=1.0, dt=0.05)
    sim.phi_label = 0.7
    sim.v[int(np.argmax(np.diff(sim.start))), 1] = np.nan
    with pytest.raises(engine.EngineError, match="non-finite force") as e:
        sim.advance(100, gdot=1e-3)
    assert e.value.step is not None and e.value.phi == 0.7


def test_pause_only_before_long_kernel_calls(monkeypatch):
    """``simulation.pause_before`` sleeps PAUSE_S before calls of >= PAUSE_ATOM_STEPS
    atom-steps only, and never when PAUSE_S is 0 (the A/B of benchmarks/pause_before_kernel)."""
    from engine import simulation
    slept = []
    monkeypatch.setattr(simulation.time, "sleep", slept.append)
    simulation.pause_before(simulation.PAUSE_ATOM_STEPS - 1)
    assert slept == []
    simulation.pause_before(simulation.PAUSE_ATOM_STEPS)
    assert slept == [simulation.PAUSE_S]
    monkeypatch.setattr(simulation, "PAUSE_S", 0.0)
    simulation.pause_before(10 * simulation.PAUSE_ATOM_STEPS)
    assert len(slept) == 1


def test_one_pause_per_advance_however_many_kernel_calls(monkeypatch):
    """An ``advance`` pauses before its first long kernel call only, not before the calls that
    follow its own list rebuilds (a moving gas here: many rebuilds in one advance)."""
    from engine import simulation
    slept = []
    monkeypatch.setattr(simulation.time, "sleep", slept.append)
    pk = engine.random_packing(500, 0.3, 3, 0.001)
    v = 0.01 * np.random.default_rng(3).standard_normal(pk.positions.shape)
    sim = simulation.Simulation(pk.with_(velocities=v), eta=1.0, dt=0.05)
    builds = sim.n_builds
    steps = 2 * simulation.PAUSE_ATOM_STEPS // pk.N
    assert sim.advance(steps)[0] == steps
    assert sim.n_builds - builds >= 3  # several kernel calls, each after a rebuild
    assert slept == [simulation.PAUSE_S]
    sim.advance(steps)
    assert slept == [simulation.PAUSE_S] * 2


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_md_on_the_sublist_moves_exactly_as_on_the_verlet_list(jammed, pad4, alpha,
                                                              monkeypatch):
    """The unsheared MD kernels run on the Verlet list's pairs within 1 + INNER_SKIN
    (``Simulation._call``, by the padded kernel): the trajectory is bit for bit that of the
    same kernel on the whole list, over enough steps that the sub-list is cut anew."""
    from engine import integrate as ig
    from engine.simulation import Simulation
    pk = jammed(alpha=alpha)
    pk = pk.with_(velocities=1e-3 * np.random.default_rng(7).standard_normal(pk.positions.shape))
    a, b = Simulation(pk), Simulation(pk)
    assert a._cut(md=True) is not None  # a packing: the sub-list drops enough pairs
    calls = []
    from engine import neighbours
    cut = neighbours.sublist
    monkeypatch.setattr(neighbours, "sublist", lambda *args: calls.append(1) or cut(*args))
    a.advance(1500)
    run = ig.kernel(alpha > 0, True, False, False, padded=True)
    x, v, F, disp = pad4(b.x, b.v, b.F, b.disp)
    n, status = run(x, v, F, disp, b.start, b.nbr, b.mid, b.box, b._par(), 1500, 0, b.out,
                    b.kemask)
    assert len(calls) >= 2 and a.n_builds == b.n_builds == 1 and n == 1500
    assert np.array_equal(a.x, x[:, :3]) and np.array_equal(a.v, v[:, :3])


def test_md_of_a_packing_rebuilds_early_rather_than_leave_the_sublist(jammed):
    """When the fastest particle (of a local rearrangement, say) has used up the room of the
    sub-list, MD of a packing rebuilds the Verlet list and cuts a new sub-list; before
    2026-12-21 it ran on the whole Verlet list until that list's own rebuild
    (docs/benchmarks.md). A gas, whose cut drops too few pairs to be used, keeps the Verlet
    list instead of rebuilding early."""
    from engine.simulation import INNER_SKIN, Simulation
    packed = Simulation(jammed(alpha=0.001))
    assert packed._cut(md=True) is not None
    packed.disp[0] = [0.5 * (packed.skin - 0.4 * INNER_SKIN), 0.0, 0.0]  # left: 0.4 INNER_SKIN
    builds = packed.n_builds
    cut = packed._cut(md=True)
    assert cut is not None and packed.n_builds == builds + 1 and cut[3] == INNER_SKIN
    assert not packed.disp.any()  # (the rebuild's new reference positions)
    gas = Simulation(engine.random_packing(500, 0.05, 4, 0.001))
    assert gas._cut(md=True) is None  # too few pairs dropped
    gas.disp[0] = [0.5 * (gas.skin - 0.4 * INNER_SKIN), 0.0, 0.0]
    builds = gas.n_builds
    assert gas._cut(md=True) is None and gas.n_builds == builds


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_padded_kernel_agrees_with_the_three_component_kernel(jammed, pad4, alpha):
    """The padded kernel (``integrate.kernel(..., padded=True)``, four lanes per particle for
    the SLP vectoriser) computes the same physics as the (N, 3) kernel: over 300 steps of a
    jammed packing with damping, positions and velocities agree to round-off (the sums are
    taken in another order), and the padding stays exactly zero."""
    from engine import integrate as ig
    from engine.simulation import Simulation
    pk = jammed(alpha=alpha)
    pk = pk.with_(velocities=1e-3 * np.random.default_rng(3).standard_normal(pk.positions.shape))
    sim = Simulation(pk)
    x3, v3, F3, d3 = sim.x.copy(), sim.v.copy(), np.zeros_like(sim.x), np.zeros_like(sim.x)
    x4, v4, F4, d4 = pad4(x3, v3, F3, d3)
    box3, box4, out3, out4 = sim.box.copy(), sim.box.copy(), sim.out.copy(), sim.out.copy()
    par = sim._par()
    n3, s3 = ig.kernel(alpha > 0, True, False, False)(x3, v3, F3, d3, sim.start, sim.nbr,
                                                      sim.mid, box3, par, 300, 0, out3,
                                                      sim.kemask)
    n4, s4 = ig.kernel(alpha > 0, True, False, False, padded=True)(
        x4, v4, F4, d4, sim.start, sim.nbr, sim.mid, box4, par, 300, 0, out4, sim.kemask)
    assert (n3, s3) == (n4, s4) == (300, ig.DONE)
    assert np.abs(x4[:, :3] - x3).max() < 1e-12
    assert np.abs(v4[:, :3] - v3).max() < 1e-12 * max(1.0, np.abs(v3).max())
    assert np.abs(F4[:, :3] - F3).max() < 1e-8 * np.abs(F3).max()
    assert not np.any(x4[:, 3]) and not np.any(v4[:, 3]) and not np.any(F4[:, 3])
    assert out4[ig.O_NINTER] == out3[ig.O_NINTER] > 0


@pytest.mark.parametrize("alpha", [0.0, 0.001, 0.05])
def test_padded_kernel_matches_the_plain_numpy_integrator(jammed, pad4, alpha):
    """The padded kernel called directly (no fallback to the (N, 3) kernels can hide it) on a
    packing pushed off its minimum, with damping and velocities, against ``_sllod_reference``
    over every pair: the spring, the attractive branch (many pairs in d <= r < 1 at
    alpha = 0.05) and the damping's term over r, to round-off over 10 steps."""
    from engine import integrate as ig
    from engine.simulation import Simulation
    pk = jammed(alpha=alpha)
    rng = np.random.default_rng(11)
    x0 = pk.positions + 0.03 * rng.standard_normal(pk.positions.shape)
    v0 = 1e-2 * rng.standard_normal(pk.positions.shape)
    pk = pk.with_(positions=x0, velocities=v0)
    eta, dt, n = 0.8, 0.05, 10
    sim = Simulation(pk, eta=eta, dt=dt)
    x, v, F, disp = pad4(sim.x, sim.v, sim.F, sim.disp)
    steps, status = ig.kernel(alpha > 0, True, False, False, padded=True)(
        x, v, F, disp, sim.start, sim.nbr, sim.mid, sim.box, sim._par(), n, 0, sim.out,
        sim.kemask)
    assert (steps, status) == (n, ig.DONE)  # (more steps would drift past the list's skin)
    xr, vr, _, _ = _sllod_reference(pk, v0, n, eta, dt)
    dx = x[:, :3] - xr
    dx -= np.round(dx / pk.L) * pk.L
    assert np.abs(dx).max() < 1e-12
    np.testing.assert_allclose(v[:, :3], vr, rtol=0, atol=1e-13)
    assert np.abs(vr - v0).max() > 1e-3  # the forces did change the velocities
    if alpha == 0.05:
        i, j = np.triu_indices(pk.N, 1)
        s = x0[i] - x0[j]
        s -= np.round(s / pk.L) * pk.L
        r = np.sqrt((s * s).sum(1))
        assert np.count_nonzero((r >= 1 - alpha) & (r < 1.0)) > 20


def test_padded_kernel_only_where_it_exists():
    """Only the unsheared, unrated kernels have a padded variant: asking for another is a
    ValueError, not a kernel that silently drops the shear or the box rate."""
    from engine import integrate as ig
    with pytest.raises(ValueError, match="padded"):
        ig.kernel(True, True, True, False, padded=True)
    with pytest.raises(ValueError, match="padded"):
        ig.kernel(True, True, False, True, padded=True)


def _sllod_reference(pk, v, nsteps, eta, dt, gdot0=0.0, omega=0.0, barostat=None):
    """Seed Eqs. S1-S2 and S5 stepped by plain numpy over every pair (module docstring of
    engine.integrate, written out again): F = F(x_n, v_{n-1/2}), v += dt (F - gdot v_y e_x -
    edot v), x += dt (v + gdot y e_x + edot x), gamma += gdot dt, L *= 1 + edot dt; the
    barostat's edot = clip((p - p_target) / A) from this step's p, with the previous step's
    edot in the damping's flow term."""
    x, v, L, gamma, t, edot = pk.positions.copy(), v.copy(), pk.L, pk.strain, 0.0, 0.0
    a, d = pk.alpha, 1.0 - pk.alpha
    i, j = np.triu_indices(pk.N, 1)
    for _ in range(nsteps):
        gdot = gdot0 * np.cos(omega * t)
        s = x[i] - x[j]
        ny = np.round(s[:, 1] / L)                  # Lees-Edwards images
        s[:, 1] -= ny * L
        s[:, 0] -= ny * gamma * L
        s[:, 0] -= np.round(s[:, 0] / L) * L
        s[:, 2] -= np.round(s[:, 2] / L) * L
        r = np.sqrt((s * s).sum(1))
        k = r < 1.0
        s, r, ik, jk = s[k], r[k], i[k], j[k]
        vr = v[ik] - v[jk]
        vr[:, 0] += gdot * s[:, 1]
        vr += edot * s
        f = np.where(r < d, (1 - 2 * a) - r, r - 1.0) - eta * (vr * s).sum(1) / r * (r < d)
        w = (f / r)[:, None] * s
        F = np.zeros_like(x)
        np.add.at(F, ik, w)
        np.add.at(F, jk, -w)
        if barostat is not None:
            p_target, A, edot_max = barostat
            p = ((v * v).sum() + (f * r).sum()) / (3 * L**3)
            edot = float(np.clip((p - p_target) / A, -edot_max, edot_max))
        vn = v + dt * F
        vn[:, 0] -= dt * gdot * v[:, 1]
        vn -= dt * edot * v
        xn = x + dt * vn
        xn[:, 0] += dt * gdot * x[:, 1]
        xn += dt * edot * x
        x, v = xn, vn
        gamma += gdot * dt
        L *= 1 + edot * dt
        t += dt
    return x, v, L, gamma


@pytest.mark.parametrize("sheared, rated", [(False, False), (True, False), (True, True)])
def test_leapfrog_matches_a_plain_numpy_sllod_integrator(jammed, sheared, rated):
    """60 steps of a damped cohesive packing (moving, oscillatory shear, barostat) against
    ``_sllod_reference``: the engine's specialised kernels, Verlet and sub-lists, padded
    arrays and unwrapped positions included, give the same trajectory to round-off."""
    pk = jammed(alpha=0.001)
    v0 = 1e-3 * np.random.default_rng(2).standard_normal(pk.positions.shape)
    eta, dt, gdot0, omega, n = 1.0, 0.05, 1e-3 if sheared else 0.0, 0.05, 60
    baro = (1e-2, 10.0, 1e-3) if rated else None
    sim = Simulation(pk.with_(velocities=v0), eta=eta, dt=dt)
    sim.advance(n, gdot=gdot0, omega=omega, sheared=sheared,
                barostat=baro + (1e-7,) if rated else None)
    got = sim.packing()
    x, v, L, gamma = _sllod_reference(pk, v0, n, eta, dt, gdot0, omega, baro)
    assert got.L == pytest.approx(L, rel=1e-13) and got.strain == pytest.approx(gamma, abs=1e-15)
    dx = got.positions - x
    dx[:, 0] -= np.round(dx[:, 1] / L) * gamma * L
    dx -= np.round(dx / L) * L
    assert np.abs(dx).max() < 1e-12
    np.testing.assert_allclose(got.velocities, v, rtol=0, atol=1e-13)
    assert np.abs(v - v0).max() > 1e-4  # the forces did move the particles
    assert (L != pk.L) == rated and (gamma != pk.strain) == sheared


@pytest.mark.parametrize("N, phi, alpha, rms, time", [(100, 0.02, 0.0, 0.02, 200.0),
                                                     (60, 0.02, 0.001, 0.05, 400.0)])
def test_free_flight_shortcut_moves_a_colliding_gas_as_step_by_step_integration(
        N, phi, alpha, rms, time):
    """The exact free-flight shortcut (issue 2, item 9) on a gas that collides: with it the run
    skips steps, without it none, most particles collide, and the end positions and
    velocities agree to round-off (amplified by the collisions to ~1e-10, far below the
    displacement of a single skipped step, dt v ~ 1e-3)."""
    pk = engine.random_packing(N, phi, 3, alpha)
    v = rms * np.random.default_rng(2).standard_normal((N, 3))
    ends = {}
    for shortcuts in (True, False):
        sim = Simulation(pk.with_(velocities=v), eta=1.0, shortcuts=shortcuts)
        r = sim.relax(time, mode="fixed")
        ends[shortcuts] = sim.packing(), r.skipped
    (fast, skipped), (plain, none) = ends[True], ends[False]
    assert skipped > 0 and none == 0
    assert np.sum(np.any(plain.velocities != v, axis=1)) > N // 2  # collisions happened
    d = (fast.positions - plain.positions + 0.5 * pk.L) % pk.L - 0.5 * pk.L
    np.testing.assert_allclose(d, 0.0, atol=1e-8)
    np.testing.assert_allclose(fast.velocities, plain.velocities, rtol=0, atol=1e-9)
