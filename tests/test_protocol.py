"""The phi protocol end to end on a small packing: schema, physics invariants, shortcuts."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import engine
from engine import protocols
from engine.driver import VARIABLES


@pytest.fixture(scope="module")
def runs(spec_factory):
    return {a: engine.run(spec_factory(alpha=a)) for a in (0.0, 0.001)}


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_schema(runs, spec_factory, alpha):
    ds = runs[alpha]
    spec = spec_factory(alpha=alpha)
    assert ds.sizes["state"] == ds["p"].size > 10
    assert set(np.unique(ds["branch"].values)) == {"compression", "decompression"}
    for name in list(VARIABLES) + ["phi"]:
        assert name in ds.variables
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs
    for k, v in spec.flat().items():
        assert k in ds.attrs
    assert ds.attrs["run_id"] == spec.run_id
    assert ds["G"].attrs["method"] == "linear_response"
    assert ds.attrs["ended_by"] == "plan" and ds.sizes["state"] == ds.attrs["n_planned_states"]
    # no NaN anywhere but G where not measured
    for name in VARIABLES:
        if name != "G":
            assert np.all(np.isfinite(ds[name].values)), name
    comp = ds.where(ds.branch == "compression", drop=True)
    assert np.all(np.diff(comp.phi.values) > 0)


def test_repulsive_pressure_never_negative(runs):
    ds = runs[0.0]
    assert np.all(ds.p.values >= -ds.attrs["p_tol"])


def test_dilute_gas_has_no_contacts(runs):
    for ds in runs.values():
        first = ds.isel(state=0)
        assert float(first.Z) == 0.0 and int(first.n_rattlers) == ds.attrs["N"]


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_converged_states_have_no_destabilising_contacts(runs, alpha):
    ds = runs[alpha]
    conv = ds.converged.values.astype(bool)
    rigid = ds.n_contacts.values > 0
    assert conv[rigid].sum() >= 2  # damped dynamics converges far above jamming within 10 T_R
    assert np.all(ds.psi.values[conv] == 0.0)


def test_jammed_at_top_with_positive_modulus(runs):
    for ds in runs.values():
        top = ds.isel(state=int(np.argmax(ds.phi.values)))
        assert float(top.p) > 1e-3 and float(top.Z) > 6.0 and float(top.G) > 0


def test_cohesive_holds_tension_on_decompression(spec_factory):
    """Decompression steps stretch contacts by ~dphi/(3 phi): alpha must exceed that to hold.

    With dphi = 0.02 a step stretches by ~1%, so alpha = 0.03 (not the seed's 1e-3, which needs
    the seed's dphi = 1e-4) keeps the network and lets the packing go into tension.
    """
    ds = engine.run(spec_factory(alpha=0.03, measure=dict(G=dict(method="none"))))
    dec = ds.where(ds.branch == "decompression", drop=True)
    assert dec.p.min() < -ds.attrs["p_tol"]  # negative pressure: cohesive packings hold tension
    tense = dec.where(dec.p < -ds.attrs["p_tol"], drop=True)
    assert np.all(tense.n_contacts > 0)  # ... through a contact network


def test_same_spec_bitwise_identical(spec_factory):
    """The whole dataset, every variable and coordinate and attribute, but the wall times."""
    spec = spec_factory(N=128, phi=dict(phi_initial=0.3, phi_max=0.66, phi_min=0.6, dphi=0.06))
    a, b = engine.run(spec), engine.run(spec)
    timing = {"wall_time", "total_wall_time"}
    assert set(a.variables) == set(b.variables) and "p" in a.variables
    for name in set(a.variables) - timing:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
        assert a[name].attrs == b[name].attrs, name
    assert a.attrs.keys() == b.attrs.keys() and {k: str(v) for k, v in a.attrs.items()
                                                if k not in timing} == {
        k: str(v) for k, v in b.attrs.items() if k not in timing}


@pytest.mark.parametrize("N, phi, time", [
    (128, dict(phi_initial=0.2, phi_max=0.62, phi_min=0.5, dphi=0.06), 30.0),
    # a gas whose pairs stop interacting in the middle of a kernel call (free flight after it)
    (64, dict(phi_initial=0.3, phi_max=0.36, phi_min=0.34, dphi=0.02), 100.0)])
def test_shortcuts_and_specialisation_agree_with_plain_integration(spec_factory, N, phi, time):
    """Free flight / skipping rest states and the specialised kernels change nothing but
    round-off, and a fixed relaxation lasts exactly T_R either way."""
    spec = spec_factory(N=N, alpha=0.0, phi=phi, relax=dict(mode="fixed", time=time),
                        measure=dict(G=dict(method="none")))
    fast = engine.run(spec)
    plain = engine.run(spec, shortcuts=False, specialise=False)
    assert fast.relax_skipped.sum() > 0 and plain.relax_skipped.sum() == 0
    steps = round(time / spec.engine.dt)
    for ds in (fast, plain):
        assert ((ds.relax_steps + ds.relax_skipped).values == steps).all()
        np.testing.assert_allclose(ds.relax_time.values, time, rtol=1e-12)
    # round-off differences (x + k dt v against k additions) are amplified by the granular gas's
    # collisions, so agreement is to ~1e-8 relative after several states, not to 1e-16
    for name in ("p", "Z", "energy"):
        np.testing.assert_allclose(fast[name].values, plain[name].values, rtol=1e-6, atol=1e-12)
    np.testing.assert_array_equal(fast.Z.values, plain.Z.values)


def test_stop_after_unjammed_ends_decompression(spec_factory):
    spec = spec_factory(N=128, phi=dict(phi_initial=0.3, phi_max=0.68, phi_min=0.3, dphi=0.04,
                                        stop_after_unjammed=2), measure=dict(G=dict(method="none")))
    ds = engine.run(spec)
    dec = ds.where(ds.branch == "decompression", drop=True)
    assert dec.phi.min() > 0.3 + 1e-9  # stopped before phi_min
    assert (dec.n_contacts.values[-2:] == 0).all()
    assert ds.attrs["ended_by"] == "stop_after_unjammed"
    assert ds.sizes["state"] < ds.attrs["n_planned_states"]


def test_checkpoint_resume_is_bitwise_identical(tmp_path, spec_factory, resume_run):
    spec = spec_factory(N=128, phi=dict(phi_initial=0.3, phi_max=0.66, phi_min=0.6, dphi=0.03))
    ref = engine.run(spec)
    resumed = resume_run(spec, tmp_path / "c.npz", stop_at=7, every_states=3)
    for name in ("p", "Z", "G", "sigma_xy", "energy", "phi"):
        np.testing.assert_array_equal(ref[name].values, resumed[name].values)
    # the run's total wall time covers both sessions: at least the sum of its states' (it
    # once counted the resumed session alone)
    assert resumed.attrs["total_wall_time"] >= float(resumed["wall_time"].sum()) > 0


def test_fire_first_resume_keeps_the_predictor(tmp_path, spec_factory, resume_run):
    """FIRE-first carries bookkeeping from state to state (at rest, the predictor of the last
    step's non-affine response). A run resumed from a checkpoint written where a predictor is
    pending must be bitwise the uninterrupted run (before the bookkeeping was checkpointed
    the resumed state started without the predictor and p, G and the steps differed)."""
    spec = spec_factory(N=128, alpha=0.001, relax=dict(fire_first=True),
                        phi=dict(phi_initial=0.3, phi_max=0.66, phi_min=0.6, dphi=0.001))
    ref = engine.run(spec)

    def pending_predictor(z):
        assert int(z["next"]) == 351 and bool(z["sim_has_response"]), \
            "the scenario needs a pending predictor at the resumed state"
    resumed = resume_run(spec, tmp_path / "c.npz", stop_at=355, every_states=13,
                         check=pending_predictor)
    for name in ("p", "Z", "G", "relax_steps", "energy"):
        np.testing.assert_array_equal(ref[name].values, resumed[name].values)


def test_every_variable_and_coordinate_has_units_and_long_name():
    """DESIGN.md: every variable has units and long_name, the blocks' coordinates included."""
    spec = engine.RunSpec(N=64, alpha=0.001, seed=3,
                          phi=dict(phi_initial=0.30, phi_max=0.64, phi_min=0.60, dphi=0.02),
                          relax=dict(mode="converged", time=20.0),
                          measure=dict(vdos=dict(phi=[0.62]), gr=dict(phi=[0.62], r_max=1.5),
                                       snapshot=dict(phi=[0.62])))
    ds = engine.run(spec)
    assert {"vdos_state", "gr_state", "snapshot_index"} <= set(ds.variables)
    # the snapshot as a Packing: the state it was taken at, by its stored p, Z and g(r)
    pk = engine.snapshot_packing(ds, 0)
    k = int(ds.snapshot_index[0])
    assert pk.phi == pytest.approx(0.62, abs=1e-12) and pk.N == 64
    # (p is kinetic plus virial; at rest the kinetic part is below the static one's round-off)
    assert engine.pressure(pk) == pytest.approx(float(ds.p[k]), rel=1e-6)
    assert engine.contacts(pk).Z == pytest.approx(float(ds.Z[k]), abs=1e-12)
    gr = engine.pair_distribution(pk, bins=ds.sizes["r"], r_max=1.5)
    np.testing.assert_array_equal(gr.gr_counts.values, ds.gr_counts.values[0])
    with pytest.raises(ValueError, match="snapshot = 1: this run has 1"):
        engine.snapshot_packing(ds, 1)
    with pytest.raises(ValueError, match="stored no snapshot"):
        engine.snapshot_packing(ds.drop_vars("positions"))
    missing = [k for k in ds.variables
               if not {"units", "long_name"} <= set(ds[k].attrs)]
    assert not missing, missing


@settings(max_examples=200, deadline=None)
@given(lo=st.floats(0.01, 0.5), span=st.floats(1e-3, 0.3), steps=st.floats(1.0, 200.0),
       landing=st.booleans())
def test_protocol_ladders_end_on_their_bounds(lo, span, steps, landing):
    """Both grids step by exactly dphi (dp) from where their branch starts and end on their
    bounds (within LADDER_SNAP of a step), the last step shorter where the step does not
    divide the range (decompression stopped short of phi_min and p_min before), but not so
    short that two states fall within the grid's rounding of each other."""
    step = span / (np.round(steps) if landing else steps)
    hi = lo + span
    comp, decomp = protocols.phi_grid(lo, hi, lo, step)
    up, down = protocols.pressure_targets(step, hi, lo)
    # (branch, the state it starts from, its bound)
    for branch, origin, bound in ((comp[1:], comp[0], hi), (decomp, hi, lo), (up, 0.0, hi),
                                  (down, hi, lo)):
        assert branch[-1] == pytest.approx(bound, abs=protocols.LADDER_SNAP * step + 1e-9)
        d = np.abs(np.diff(np.concatenate([[origin], branch])))
        np.testing.assert_allclose(d[:-1], step, atol=1e-9)
        assert protocols.LADDER_SNAP * step - 1e-9 < d[-1] <= step + 1e-9
    assert comp[0] == pytest.approx(lo, abs=1e-9)


def test_run_records_the_engine_sources_it_ran(spec_factory):
    """Provenance beside git_commit: the SHA-256 of engine/*.py as this process loaded them, so
    that runs of an edited working tree are told apart (recomputed here from the files)."""
    import hashlib
    from pathlib import Path
    h = hashlib.sha256()
    for path in sorted(Path(engine.__file__).parent.glob("*.py"), key=lambda p: p.name):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    spec = spec_factory(alpha=0.0, phi=dict(phi_initial=0.3, phi_max=0.4, phi_min=0.35,
                                            dphi=0.05))
    assert engine.run(spec).attrs["engine_sources"] == h.hexdigest()[:16]


def test_a_snapshot_never_reached_is_said_so():
    """A snapshot selected on the part of decompression that stop_after_unjammed cuts off is
    never taken: snapshot_packing says so, instead of asking for a measure.snapshot the spec
    has."""
    spec = engine.RunSpec(N=64, alpha=0.0, seed=3,
                          phi=dict(phi_initial=0.30, phi_max=0.70, phi_min=0.40, dphi=0.05,
                                   stop_after_unjammed=1),
                          relax=dict(mode="converged", time=20.0),
                          measure=dict(G=dict(method="none"),
                                       snapshot=dict(phi=[0.40], branch="decompression")))
    ds = engine.run(spec)
    assert ds.phi.values[-1] > 0.40  # (decompression stopped once unjammed)
    with pytest.raises(ValueError, match=r"none of its snapshot states \(snapshot_phi = \[0.4\]"):
        engine.snapshot_packing(ds)


def test_no_two_states_share_a_rounded_phi_at_the_finest_dphi():
    """dphi = 1e-9 (the finest the state bound allows here): a last step of 3.1e-12 would have
    rounded onto the state before it (the grid keeps PHI_DECIMALS decimals)."""
    comp, decomp = protocols.phi_grid(0.3, 0.3000010000031, 0.3, 1e-9)
    for branch in (comp, decomp):
        assert np.all(np.abs(np.diff(branch)) > 0)


def test_measured_state_energies_and_force_by_brute_force():
    """measure_state's per-particle energies and max |F_i| against every pair written out
    (minimum image, seed Eq. 1 and its energy) on an unrelaxed, moving cohesive packing:
    energy = sum_<ij> U(r_ij) / N, kinetic_energy = sum_i |v_i|^2 / (2 N) (m = 1),
    max_force = max_i |sum_j f(r_ij) n_ij|."""
    from engine.simulation import Simulation
    pk = engine.random_packing(80, 0.3, 5, alpha=0.1).rescaled(0.6)
    rng = np.random.default_rng(4)
    pk = pk.with_(velocities=1e-2 * rng.standard_normal(pk.positions.shape))
    sim = Simulation(pk, eta=1.0, dt=0.05)
    _, _, m = protocols.measure_state(sim, 1.0)
    x, v, L, a = pk.positions, pk.velocities, pk.L, pk.alpha
    U, F = 0.0, np.zeros_like(x)
    for i in range(pk.N):
        d = x[i] - x
        d -= L * np.round(d / L)
        r = np.sqrt((d * d).sum(1))
        r[i] = np.inf
        f = np.where(r < 1 - a, (1 - 2 * a) - r, np.where(r < 1, r - 1, 0.0))
        u = np.where(r < 1 - a, 0.5 * ((1 - 2 * a) - r) ** 2 - a * a,
                     np.where(r < 1, -0.5 * (1 - r) ** 2, 0.0))
        U += 0.5 * u.sum()
        F[i] = (f / r) @ d
    assert m["energy"] == pytest.approx(U / pk.N, rel=1e-12)
    assert m["kinetic_energy"] == pytest.approx(0.5 * np.sum(v * v) / pk.N, rel=1e-12)
    assert m["max_force"] == pytest.approx(np.sqrt(np.max(np.sum(F * F, 1))), rel=1e-10)
    assert m["L"] == L
