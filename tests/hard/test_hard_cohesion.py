"""Cases 2 and 4: negative pressure down to cavitation; strong cohesion; alpha -> 0.

Cavitation: a cohesive packing decompressed from above jamming holds tension (p < 0), the
tension peaks and then relaxes as the packing tears into clusters, and the clusters finally break
into a gas (the affine step dphi / (3 phi) exceeds the attraction range alpha at low phi); the
run must then end by ``stop_after_unjammed`` instead of stepping on to phi_min.

Strong cohesion: alpha = 0.1 is a gel that holds tension at every state; alpha = 0.3 collapses
into one dense cluster in which every particle interacts with every other (the repulsive core
f(0) = 1 - 2 alpha = 0.4 is soft and each particle has ~N attractive neighbours), which the default
dt = 0.05 cannot integrate: the engine must say so (EngineError with run id, step and phi), and a
smaller dt must complete with the physics of an isolated cluster (p = 0, G = 0).

alpha -> 0: the protocol is chaotic (collisions in the gas phase amplify any perturbation), so the
runs at alpha = 1e-6 and alpha = 0 agree only statistically; at fixed configuration the response
converges linearly in alpha (test_relaxed_state_converges_linearly_in_alpha).
"""

import numpy as np
import pytest

import engine

from hardcases import rel


def run_spec(**kw):
    base = dict(N=100, alpha=0.01, seed=1,
                phi=dict(phi_initial=0.30, phi_max=0.64, phi_min=0.05, dphi=0.01,
                         stop_after_unjammed=2),
                relax=dict(mode="converged", time=30.0, time_max=300.0, force_tol=1e-9),
                measure=dict(G=dict(method="none")))
    for k, v in kw.items():
        base[k] = {**base[k], **v} if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return engine.RunSpec(**base)


def assert_all_finite(ds):
    for name in ds.data_vars:
        if name in ("G", "G_residual") or ds[name].dtype.kind not in "fi":
            continue
        assert np.all(np.isfinite(ds[name].values)), name
    assert np.all(np.isfinite(ds.phi.values))


# --- cavitation ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cavitation():
    spec = run_spec()
    return spec, engine.run(spec)


def test_cavitation_holds_tension_then_tears(cavitation):
    spec, ds = cavitation
    assert_all_finite(ds)
    dec = ds.where(ds.branch == "decompression", drop=True)
    p = dec.p.values
    k = int(np.argmin(p))
    assert p[k] < -1e-4                      # tension, well beyond p_tol
    assert 0 < k < p.size - 3                # the tension peaks inside the branch ...
    assert abs(p[-3:]).max() < 0.1 * abs(p[k])  # ... and is released by cavitation
    assert np.all(np.diff(dec.phi.values) < 0)


def test_cavitation_run_ends_cleanly_after_unjamming(cavitation):
    spec, ds = cavitation
    n_stop = spec.phi.stop_after_unjammed
    assert ds.sizes["state"] < ds.attrs["n_planned_states"]   # stopped before phi_min
    assert ds.phi.values[-1] > spec.phi.phi_min
    dec = ds.where(ds.branch == "decompression", drop=True)
    rigid = dec.n_contacts.values > 0
    assert not rigid[-n_stop:].any()                 # ended on n_stop unjammed states ...
    runs = np.convolve(~rigid, np.ones(n_stop, int), "valid")
    assert np.flatnonzero(runs == n_stop)[0] == rigid.size - n_stop  # ... the first such run
    last = ds.isel(state=-1)
    assert float(last.Z) == 0.0 and int(last.n_rattlers) == spec.N


# --- strong cohesion ----------------------------------------------------------------------------

def test_alpha_01_gel_protocol_completes_under_tension():
    spec = run_spec(N=150, alpha=0.1,
                    phi=dict(phi_initial=0.30, phi_max=0.60, phi_min=0.30, dphi=0.05,
                             stop_after_unjammed=None),
                    relax=dict(time=50.0, time_max=500.0),
                    measure=dict(G=dict(method="linear_response")))
    ds = engine.run(spec)
    assert_all_finite(ds)
    assert ds.sizes["state"] == ds.attrs["n_planned_states"]
    assert np.all(np.isfinite(ds.G.values))
    dec = ds.branch.values == "decompression"
    assert np.all(ds.p.values[dec] < 0)               # the gel holds tension on decompression
    conv = ds.converged.values.astype(bool)
    # ... and already in the dilute gel, once at rest (the first state, the random placement,
    # is still relaxing at time_max: its p is a residue either side of the converged ~ -1e-11)
    assert conv[1:3].all() and np.all(ds.p.values[1:3] < -spec.p_tol)
    assert np.all(ds.n_contacts.values > 0)           # ... and stays connected
    assert np.all(ds.G.values[conv] > 0)              # stable states are shear rigid
    assert np.all(ds.max_force.values[conv] < spec.relax.force_tol)


def test_alpha_03_default_dt_unstable_is_reported_not_stored():
    """alpha = 0.3 with dt = 0.05: the collapse is faster than leapfrog can follow. The run must
    raise EngineError carrying the run id, step and phi -- never return a dataset of garbage."""
    spec = run_spec(N=120, alpha=0.3,
                    phi=dict(phi_initial=0.30, phi_max=0.45, phi_min=0.30, dphi=0.05,
                             stop_after_unjammed=None))
    with pytest.raises(engine.EngineError) as err:
        engine.run(spec)
    e = err.value
    assert e.run_id == spec.run_id and e.step is not None and e.phi is not None
    assert e.phi == pytest.approx(0.30) and e.step > 0
    assert "unstable" in str(e)


def test_run_error_keeps_the_dt_hint():
    spec = run_spec(N=120, alpha=0.3,
                    phi=dict(phi_initial=0.30, phi_max=0.45, phi_min=0.30, dphi=0.05,
                             stop_after_unjammed=None))
    with pytest.raises(engine.EngineError, match=r"dt = 0\.05"):
        engine.run(spec)


@pytest.fixture(scope="module")
def collapsed():
    spec = run_spec(N=120, alpha=0.3,
                    phi=dict(phi_initial=0.30, phi_max=0.45, phi_min=0.30, dphi=0.05,
                             stop_after_unjammed=None),
                    relax=dict(time=50.0, time_max=200.0),
                    measure=dict(G=dict(method="linear_response")),
                    engine=dict(dt=0.01))
    return spec, engine.run(spec)


def test_alpha_03_small_dt_completes_as_one_isolated_cluster(collapsed):
    spec, ds = collapsed
    assert_all_finite(ds)
    assert ds.sizes["state"] == ds.attrs["n_planned_states"]
    # one cluster far denser than any repulsive packing, not spanning the box:
    assert np.all(ds.Z.values > 12)
    assert np.all(np.abs(ds.p.values) < 1e-6)      # no stress is transmitted through the box
    assert np.all(np.abs(ds.G.values) < 1e-8)      # and no shear rigidity across it
    E = ds.energy.values
    assert np.ptp(E) < 1e-6 * abs(E).max()         # the same cluster at every phi


def test_converged_states_meet_the_force_tolerance(collapsed):
    spec, ds = collapsed
    conv = ds.converged.values.astype(bool)
    assert conv.any()
    assert np.all(ds.max_force.values[conv] < spec.relax.force_tol)


# --- alpha -> 0 ---------------------------------------------------------------------------------

def test_protocol_at_alpha_1e6_approaches_alpha_0():
    def spec(a):
        return run_spec(N=128, alpha=a,
                        phi=dict(phi_initial=0.30, phi_max=0.68, phi_min=0.60, dphi=0.02,
                                 stop_after_unjammed=None),
                        relax=dict(time=50.0, time_max=500.0),
                        measure=dict(G=dict(method="linear_response")))
    a0, a6 = engine.run(spec(0.0)), engine.run(spec(1e-6))
    assert a0.sizes["state"] == a6.sizes["state"]
    np.testing.assert_allclose(a6.phi.values, a0.phi.values, rtol=0, atol=1e-12)
    assert_all_finite(a6)
    top = int(np.argmax(a0.phi.values))
    s0, s6 = a0.isel(state=top), a6.isel(state=top)
    # far above jamming the state is insensitive to the (chaotic) history: same p, Z, G within
    # the sample-to-sample spread of N = 128 packings
    assert rel(float(s6.p), float(s0.p)) < 0.2
    assert abs(float(s6.Z) - float(s0.Z)) < 0.5
    assert rel(float(s6.G), float(s0.G)) < 0.8
    # the dilute start is identical: same random placement scaled by d, nothing interacts yet
    assert float(a6.p[0]) == float(a0.p[0]) == 0.0


@pytest.fixture(scope="module")
def jammed_ref():
    pk = engine.random_packing(100, 0.3, 7, 0.0).rescaled(0.68)
    return engine.relax(pk, force_tol=1e-12, time_max=1e4)


def test_relaxed_state_converges_linearly_in_alpha(jammed_ref):
    """The alpha = 0 equilibrium, re-relaxed at alpha = 1e-4, 1e-5, 1e-6 (same particles, box
    scaled with d): p, Z, G differ from alpha = 0 by O(alpha), with no contact change."""
    p0 = engine.pressure(jammed_ref)
    c0 = engine.contacts(jammed_ref)
    G0 = engine.shear_modulus(jammed_ref)
    dp, dG = [], []
    for a in (1e-4, 1e-5, 1e-6):
        s = (1 - a)  # keep phi: positions and L scale with d
        pk = engine.Packing(jammed_ref.positions * s, jammed_ref.L * s, a)
        r = engine.relax(pk, force_tol=1e-12, time_max=1e4)
        c = engine.contacts(r)
        assert c.Z == c0.Z and c.n_rattlers == c0.n_rattlers
        dp.append(abs(engine.pressure(r) - p0))
        dG.append(abs(engine.shear_modulus(r) - G0))
    dp, dG = np.array(dp), np.array(dG)
    assert np.all(dp < 10 * np.array([1e-4, 1e-5, 1e-6]))
    assert dp[0] / dp[1] == pytest.approx(10, rel=0.2) and dp[1] / dp[2] == pytest.approx(10, rel=0.2)
    assert dG[2] < 1e-4 * G0
