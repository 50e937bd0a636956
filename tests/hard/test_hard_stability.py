"""Case 8: dt near the stability limit; blow-ups raise EngineError, never return NaN; the energy
drift monitor.

Damped leapfrog for a mode x'' = -lam x - c x' (damping at the half step) has the amplification
matrix [[1 - lam dt^2, dt (1 - c dt)], [-lam dt, 1 - c dt]] on (x, v); it is stable iff
lam dt^2 + 2 c dt < 4 (and c dt < 2, implied). ``max_stable_dt(eta)`` solves this for lam = 16,
c = 16 eta. Undamped, a real packing is stable iff dt < 2 / sqrt(lam_max(M)).
"""

import re
import warnings

import numpy as np
import pytest
import scipy.sparse.linalg as spla

import engine
from engine import protocols, simulation
from engine.integrate import B_T
from engine.simulation import Simulation, max_stable_dt



def spectral_radius(lam, c, dt):
    A = np.array([[1 - lam * dt * dt, dt * (1 - c * dt)], [-lam * dt, 1 - c * dt]])
    return max(abs(np.linalg.eigvals(A)))


@pytest.mark.parametrize("eta", [0.0, 0.1, 1.0, 10.0, 100.0])
def test_max_stable_dt_is_the_jury_boundary(eta):
    dt = max_stable_dt(eta)
    lam, c = 16.0, 16.0 * eta
    assert lam * dt * dt + 2 * c * dt == pytest.approx(4.0, rel=1e-9)
    assert spectral_radius(lam, c, 0.999 * dt) <= 1 + 1e-9
    assert spectral_radius(lam, c, 1.01 * dt) > 1 + 1e-6


@pytest.mark.parametrize("eta", [0.0, 1.0, 10.0, 100.0])
def test_runspec_rejects_dt_beyond_the_bound_naming_field_and_range(eta):
    bound = max_stable_dt(eta)
    ok = engine.RunSpec(N=200, engine=dict(dt=0.99 * bound, eta=eta))
    assert ok.engine.dt < bound
    for dt in (bound, 1.01 * bound, 10 * bound):
        with pytest.raises(ValueError) as err:
            engine.RunSpec(N=200, engine=dict(dt=dt, eta=eta))
        msg = str(err.value)
        assert "engine.dt" in msg
        m = re.search(r"must be in \(0, ([0-9.]+)\)", msg)
        assert m and float(m.group(1)) == pytest.approx(bound, abs=1e-4)


@pytest.fixture(scope="module")
def jammed():
    pk = engine.random_packing(100, 0.3, 2, 0.0).rescaled(0.72)
    return engine.relax(pk, force_tol=1e-10, time_max=2e3)


def test_the_bound_is_conservative_for_dense_packings(jammed):
    """lam_max(M) <= 16 for a dense random packing and for compressed FCC (Z = 12)."""
    for pk in (jammed, engine.lattice_packing("fcc", 3, 0.85)):
        lam = float(spla.eigsh(engine.hessian(pk), k=1, which="LA")[0][0])
        assert lam < 16.0
        assert max_stable_dt(0.0) <= 2.0 / np.sqrt(lam)


def _kicked(pk, seed=0, scale=1e-3):
    rng = np.random.default_rng(seed)
    v = scale * rng.standard_normal(pk.positions.shape)
    return pk.with_(velocities=v - v.mean(0))


def integer_time_energy(sim):
    """U + K with the leapfrog velocity at the integer step, v_n = v_(n-1/2) + dt/2 F(x_n)
    (undamped runs only): the energy leapfrog conserves to O(dt^2) without secular drift."""
    pk = sim.packing()
    v = pk.velocities + 0.5 * sim.dt * engine.observables.net_forces(pk)
    return engine.potential_energy(pk) + 0.5 * float(np.sum(v * v))


def test_undamped_stable_just_below_the_true_limit_and_energy_bounded(jammed):
    lam = float(spla.eigsh(engine.hessian(jammed), k=1, which="LA")[0][0])
    dt = 0.85 * 2.0 / np.sqrt(lam)  # 0.85: vibrations close near-contacts, stiffening M a bit
    sim = Simulation(_kicked(jammed), eta=0.0, dt=dt, check_dt=False)
    E0 = integer_time_energy(sim)
    K0 = 0.5 * float(np.sum(sim.v**2))
    E = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", engine.EnergyDriftWarning)
        for _ in range(10):
            sim.advance(400)
            assert np.all(np.isfinite(sim.x)) and np.all(np.isfinite(sim.v))
            E.append(integer_time_energy(sim))
    # no secular growth: the error stays a bounded fraction of the vibrational energy
    assert np.max(np.abs(np.array(E) - E0)) < 2.0 * K0


@pytest.mark.parametrize("factor", [1.05, 1.5, 3.0])
def test_undamped_beyond_the_true_limit_raises_before_nan(jammed, factor):
    lam = float(spla.eigsh(engine.hessian(jammed), k=1, which="LA")[0][0])
    dt = factor * 2.0 / np.sqrt(lam)
    sim = Simulation(_kicked(jammed), eta=0.0, dt=dt, check_dt=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", engine.EnergyDriftWarning)
        with pytest.raises(engine.EngineError) as err:
            sim.advance(20000)
    e = err.value
    assert e.step is not None and 0 < e.step < 20000
    assert e.phi == pytest.approx(jammed.phi, rel=1e-5)
    assert "dt" in str(e)
    # raised before anything became NaN: the state is still a valid (if violent) configuration
    assert np.all(np.isfinite(sim.x)) and np.all(np.isfinite(sim.v))


@pytest.mark.parametrize("dt", [2.0, 5.0, 50.0])
@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_huge_dt_raises_engine_error_with_step_and_phi(jammed, dt, eta):
    sim = Simulation(jammed.rescaled(0.75), eta=eta, dt=dt, check_dt=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", engine.EnergyDriftWarning)
        with pytest.raises(engine.EngineError) as err:
            sim.advance(5000)
    assert err.value.step is not None and err.value.phi == pytest.approx(0.75, rel=1e-5)


def test_damped_just_below_the_runspec_bound_is_stable(jammed):
    dt = 0.98 * max_stable_dt(1.0)
    sim = Simulation(_kicked(jammed, scale=1e-2), eta=1.0, dt=dt)
    ke0 = 0.5 * np.sum(sim.v**2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", engine.EnergyDriftWarning)
        sim.advance(4000)
    assert 0.5 * np.sum(sim.v**2) < 1e-6 * ke0
    F = engine.observables.net_forces(sim.packing())
    assert np.sqrt(np.max(np.einsum("ij,ij->i", F, F))) < 1e-4


def test_box_shrunk_below_the_minimum_image_raises_with_step_phi_and_run():
    """A barostat driving a small box past what the minimum image allows (RunSpec refuses such
    runs; a Simulation used directly does not): the list rebuild's failure carries the step of
    the advance, the packing fraction and the run id like every other EngineError."""
    sim = Simulation(engine.random_packing(64, 0.3, seed=1, alpha=0.0), eta=1.0, dt=0.05,
                     run_id="small-box")
    with pytest.raises(engine.EngineError, match="box must be longer") as err:
        sim.advance(200_000, barostat=(10.0, 1.0, 0.01, 1e-6))
    e = err.value
    assert e.run_id == "small-box" and e.step == round(sim.box[B_T] / sim.dt)  # (its clock)
    assert e.phi == pytest.approx(sim.phi, rel=1e-5) and e.phi > 0.3


def test_pressure_relaxation_reports_the_step_of_the_state_not_of_its_chunk():
    """``relax_at_pressure`` advances in chunks of 500 steps (and shrinks a gas exactly, whole
    steps at a time): a failure in a later chunk reports the steps of the whole relaxation,
    which the simulation's clock counts independently."""
    spec = engine.RunSpec(protocol="pressure", N=512, alpha=0.0,
                          relax=dict(mode="fixed", time=400.0))
    sim = Simulation(engine.random_packing(64, 0.1, seed=1, alpha=0.0), eta=1.0, dt=0.05)
    with pytest.raises(engine.EngineError, match="box must be longer") as err:
        protocols.relax_at_pressure(sim, 10.0, spec)  # far past what N = 64 allows
    assert err.value.step > 500 and err.value.step == round(sim.box[B_T] / sim.dt)


def test_driver_blow_up_raises_with_run_id_and_no_dataset(monkeypatch, tmp_path):
    """A run whose dt the validation let through (bound patched away) must fail loudly."""
    monkeypatch.setattr(simulation, "max_stable_dt", lambda eta, **k: 1e9)
    spec = engine.RunSpec(N=100, phi=dict(phi_initial=0.3, phi_max=0.7, phi_min=0.6, dphi=0.1),
                          relax=dict(mode="fixed", time=200.0), engine=dict(dt=1.5),
                          measure=dict(G=dict(method="none")))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", engine.EnergyDriftWarning)
        with pytest.raises(engine.EngineError) as err:
            engine.run(spec)
    e = err.value
    assert e.run_id == spec.run_id and e.step is not None and e.phi is not None


def test_public_relax_validates_dt_before_work(jammed):
    with pytest.raises(ValueError, match="dt"):
        engine.relax(jammed.rescaled(0.75), dt=5.0)


# --- the energy-drift monitor -------------------------------------------------------------------

def test_drift_monitor_silent_on_healthy_runs(jammed):
    with warnings.catch_warnings():
        warnings.simplefilter("error", engine.EnergyDriftWarning)
        sim = Simulation(_kicked(jammed), eta=0.0, dt=0.05)
        sim.advance(6000)                       # NVE: bounded energy error
        sim = Simulation(_kicked(jammed), eta=1.0, dt=0.05)
        sim.advance(6000)                       # damped: energy decreases
        sim = Simulation(_kicked(jammed.with_(alpha=1e-3)), eta=1.0)
        sim.advance(6000)


def test_drift_monitor_flags_growth_before_the_blow_up(jammed):
    """Slightly beyond the true limit the unstable mode grows slowly: the monitor should warn
    (or the guard raise) -- the run is never silently continued with growing energy."""
    lam = float(spla.eigsh(engine.hessian(jammed), k=1, which="LA")[0][0])
    dt = 1.002 * 2.0 / np.sqrt(lam)
    sim = Simulation(_kicked(jammed, scale=1e-6), eta=0.0, dt=dt, check_dt=False)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always", engine.EnergyDriftWarning)
        try:
            sim.advance(40000)
            raised = False
        except engine.EngineError:
            raised = True
    warned = any(issubclass(w.category, engine.EnergyDriftWarning) for w in rec)
    assert warned or raised
    if warned:
        msg = str(next(w.message for w in rec if issubclass(w.category, engine.EnergyDriftWarning)))
        assert "dt" in msg and "step" in msg


def test_drift_monitor_silent_on_a_healthy_warm_nve_run(jammed):
    sim = Simulation(_kicked(jammed, scale=1e-2), eta=0.0, dt=0.05)
    E0 = integer_time_energy(sim)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always", engine.EnergyDriftWarning)
        for _ in range(6):
            sim.advance(1000)
            # the run is healthy: the energy leapfrog conserves stays within 1e-4 (DRIFT_TOL)
            assert abs(integer_time_energy(sim) - E0) < 1e-4 * abs(E0)
    assert not [w for w in rec if issubclass(w.category, engine.EnergyDriftWarning)]


def test_a_failed_G_measurement_names_the_run_and_phi(monkeypatch):
    """An EngineError from the measurements after a state's relaxation (here the G solve,
    patched to fail as a quasistatic relaxation that does not converge would) carries the run
    id and the state's phi like the relaxation's own errors."""
    from engine import mechanics

    def fail(*a, **k):
        raise engine.EngineError("quasistatic G: relaxation not converged")

    monkeypatch.setattr(mechanics, "measure_G_at", fail)
    spec = engine.RunSpec(N=64, phi=dict(phi_initial=0.3, phi_max=0.5, phi_min=0.4, dphi=0.1),
                          relax=dict(mode="fixed", time=10.0))
    with pytest.raises(engine.EngineError, match="not converged") as err:
        engine.run(spec)
    assert err.value.run_id == spec.run_id and err.value.phi == pytest.approx(0.3)
