"""Pressure-controlled protocol (seed Supplemental): targets met, stable barostat, no lost contacts."""

import numpy as np
import pytest

import engine
from engine import integrate as ig
from engine import neighbours, protocols
from engine.simulation import Simulation


def pressure_spec(**kw):
    base = dict(N=128, alpha=0.0, seed=1, protocol="pressure", phi=dict(phi_initial=0.3),
                pressure=dict(dp=2e-3, p_max=6e-3, A=10.0, pressure_tol=1e-7),
                relax=dict(mode="converged", time=400.0, time_max=10000.0, force_tol=1e-7),
                measure=dict(G=dict(method="none")))
    base.update(kw)
    return engine.RunSpec(**base)


@pytest.fixture(scope="module")
def pressure_run():
    return engine.run(pressure_spec())


def test_converged_states_meet_their_target(pressure_run):
    ds = pressure_run
    assert "p_target" in ds.coords
    np.testing.assert_allclose(ds.p_target.values, [2e-3, 4e-3, 6e-3, 4e-3, 2e-3])
    conv = ds.converged.values.astype(bool)
    assert conv.sum() >= 3  # the barostat's slow ringdown needs up to ~4500 tau at N = 128
    assert np.all(np.abs(ds.p.values[conv] - ds.p_target.values[conv]) < 1e-7)
    # from the dilute start the box shrank exactly (shortcut) before the first contact
    assert int(ds.relax_skipped.values[0]) > 0
    # higher target, denser packing
    comp = ds.where(ds.branch == "compression", drop=True)
    assert np.all(np.diff(comp.phi.values) > 0)


def test_negative_target_rejected_for_repulsive():
    with pytest.raises(ValueError, match="p_min"):
        pressure_spec(pressure=dict(dp=1e-3, p_max=5e-3, p_min=-1e-3))
    pressure_spec(alpha=0.001, pressure=dict(dp=1e-3, p_max=5e-3, p_min=-1e-3))  # allowed


def test_target_jump_of_100_dp_is_stable_and_misses_no_contact():
    pk = engine.random_packing(128, 0.3, 2).rescaled(0.645)
    sim = Simulation(pk)
    lim = protocols.edot_limit(sim)
    sim.advance(4000, barostat=(1e-4, 10.0, lim, 1e-7))
    phis = []
    for _ in range(40):
        sim.advance(500, barostat=(1e-2, 10.0, protocols.edot_limit(sim), 1e-7))
        phis.append(sim.phi)
        # the Verlet list still holds every interacting pair
        listed = neighbours.pairs_of(sim.start, sim.nbr)
        assert neighbours.brute_force_pairs(sim.x, sim.L, sim.gamma, 1.0) <= listed
    assert max(phis) < 0.74  # no runaway compression
    assert abs(sim.out[ig.O_PRESSURE] - 1e-2) < 1e-4  # the target is reached
    assert abs(phis[-1] - phis[-2]) < 1e-4  # and held


@pytest.mark.slow
def test_repulsive_G_of_p_agrees_between_protocols():
    """G(p) of the pressure protocol matches the phi protocol's at the same p, within the
    seed-to-seed spread (N = 128, seeds 1-3, compression branch, linear-response G)."""
    targets = np.array([2e-3, 4e-3, 6e-3])
    g_phi, g_p = [], []
    for seed in (1, 2, 3):
        ph = engine.run(engine.RunSpec(
            N=128, alpha=0.0, seed=seed, phi=dict(phi_initial=0.3, phi_max=0.68, phi_min=0.6,
                                                  dphi=0.004),
            relax=dict(mode="converged", time=100.0, time_max=2000.0, force_tol=1e-9)))
        comp = ph.where((ph.branch == "compression") & (ph.n_contacts > 0), drop=True)
        g_phi.append(np.interp(targets, comp.p.values, comp.G.values))
        pr = engine.run(pressure_spec(seed=seed, measure=dict(G=dict(method="linear_response"))))
        up = pr.where(pr.branch == "compression", drop=True)
        g_p.append(up.G.values)
    g_phi, g_p = np.array(g_phi), np.array(g_p)
    spread = np.std(np.concatenate([g_phi, g_p]), axis=0, ddof=1)
    diff = np.abs(g_phi.mean(0) - g_p.mean(0))
    assert np.all(diff < 2 * spread + 1e-12), (g_phi, g_p)


def test_checkpoint_resume_is_bitwise_identical(tmp_path, resume_run):
    """The barostat starts each kernel call from the last box rate (``out[O_EDOT]``), which
    the checkpoint must carry: before it did, a resumed pressure run differed in p."""
    spec = pressure_spec()
    ref = engine.run(spec)

    def box_rate_pending(z):
        assert int(z["next"]) == 2 and z["sim_out"][ig.O_EDOT] != 0.0
    resumed = resume_run(spec, tmp_path / "c.npz", stop_at=3, every_states=2,
                         check=box_rate_pending)
    for name in ("p", "Z", "phi", "relax_steps", "energy"):
        np.testing.assert_array_equal(ref[name].values, resumed[name].values)


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_measured_pressure_is_the_one_the_barostat_holds(jammed, alpha):
    """The stored p of a state under the barostat is the kernel's: kinetic plus virial with the
    damping on the lab-frame velocities, box flow edot r_ij included (``stress_tensor(edot=)``,
    a second implementation of the kernel's sum). Without that term it would differ by
    eta edot sum r^2 / 3V, which the test also requires to be resolved."""
    pk = jammed(N=128, phi=0.66, alpha=alpha)
    rng = np.random.default_rng(3)
    pk = pk.with_(velocities=1e-3 * rng.standard_normal(pk.positions.shape))
    sim = Simulation(pk, eta=1.0, dt=0.05)
    edot = -2e-3
    sim.out[ig.O_EDOT] = edot
    x0, v0 = sim.packing(), sim.v.copy()
    sim.advance(1, barostat=(1e-2, 10.0, 1.0, 0.0))
    kernel_p = sim.out[ig.O_PRESSURE]  # from the state before the step, at the old edot
    start = x0.with_(velocities=v0)
    with_flow = np.trace(engine.stress_tensor(start, kinetic=True, eta=1.0, edot=edot)) / 3
    without = np.trace(engine.stress_tensor(start, kinetic=True, eta=1.0)) / 3
    assert with_flow == pytest.approx(kernel_p, rel=1e-10)
    assert abs(without - kernel_p) > 1e-3 * abs(kernel_p)


def test_stored_pressure_includes_the_box_flow(jammed):
    """A fixed-mode state ends with the box still moving: the run stores the pressure with the
    box flow, as ``measure_state`` gives it at the barostat's last rate, which here changes p
    by more than the barostat's tolerance."""
    pk = jammed(N=128, phi=0.66, alpha=0.0)
    spec = pressure_spec(relax=dict(mode="fixed", time=50.0),
                         pressure=dict(dp=2e-3, p_max=4e-3, A=10.0, pressure_tol=1e-7))
    ds = engine.run(spec, initial=pk)
    sim = Simulation(pk, eta=spec.engine.eta, dt=spec.engine.dt, skin=spec.engine.skin)
    protocols.relax_at_pressure(sim, 2e-3, spec)
    edot = protocols.box_rate(sim)
    assert edot != 0.0
    assert protocols.measure_state(sim, spec.engine.eta, edot)[2]["p"] == float(ds.p[0])
    without = protocols.measure_state(sim, spec.engine.eta)[2]["p"]
    assert abs(without - float(ds.p[0])) > spec.pressure.pressure_tol


def test_converged_mode_does_not_prolong_a_gas():
    """Converged mode: a state without a rigid network at T_P (a gas still compressing) ends
    there, unconverged, as in the phi protocol; under the barostat more time would be more
    compression. A rigid state not yet at its target goes on past T_P."""
    ds = engine.run(pressure_spec(relax=dict(mode="converged", time=400.0, time_max=3000.0,
                                             force_tol=1e-7)))
    gas = ds.Z.values == 0
    assert gas[0] and not gas.all()
    np.testing.assert_allclose(ds.relax_time.values[gas], 400.0)
    assert not ds.converged.values[gas].any()
    assert ds.relax_time.values[~gas].max() > 400.0


def test_phi_of_an_expanded_box_keeps_its_digits():
    """Under a tension it cannot hold the barostat expands a cohesive box at its largest rate
    until the network breaks; the phi of the last state, far below the phi grid's 10
    decimals, is stored to 10 significant digits (it was rounded to 10 decimals: 3e-10,
    then 0)."""
    spec = engine.RunSpec(N=64, alpha=0.01, protocol="pressure", phi=dict(phi_initial=0.3),
                          pressure=dict(p_max=0.05, dp=0.05, p_min=-1.0, A=1e-3),
                          relax=dict(mode="fixed", time=2000.0), measure=dict(G=dict(method="none")))
    ds = engine.run(spec)
    phi = 64 * np.pi * (1 - 0.01) ** 3 / (6 * ds.L.values ** 3)
    assert phi.min() < 1e-5
    np.testing.assert_allclose(ds.phi.values, phi, rtol=1e-9)


def test_a_network_that_stops_wrapping_the_box_ends_the_run(jammed, monkeypatch):
    """Tensile failure: decompression to negative targets goes on while the network of
    interacting pairs wraps the periodic box (a stretched cohesive network holds tension) and
    ends at the first negative target whose state's network does not (clusters in an
    expanding box). Each state's answer is checked against the brute force over the box's
    images (tests/test_observables.py); the run records the target it failed at."""
    from engine import driver
    from test_observables import _wraps_by_replicas
    seen = []

    original = driver.percolates

    def recorded(pk, pairs=None):
        out = original(pk, pairs)
        seen.append((out, _wraps_by_replicas(pk)))
        return out

    monkeypatch.setattr(driver, "percolates", recorded)
    pk = jammed(N=128, phi=0.66, alpha=0.01)
    spec = pressure_spec(alpha=0.01, pressure=dict(p_max=0.004, dp=0.002, p_min=-0.05, A=10.0),
                         relax=dict(mode="fixed", time=200.0))
    ds = engine.run(spec, initial=pk)
    negative = ds.p_target.values < 0
    assert [a for a, _ in seen] == [b for _, b in seen]  # the union-find against brute force
    assert len(seen) == negative.sum()  # asked at every negative target, and only there
    assert all(a for a, _ in seen[:-1]) and not seen[-1][0]
    assert ds.sizes["state"] < ds.attrs["n_planned_states"]
    assert ds.attrs["ended_by"] == "tensile_failure" and ds.p_target.values[-1] < -0.002
    assert ds.p.values[negative].min() < 0  # the wrapping network held a tension
