"""RunSpec: identity and the cross-field checks that keep a run from failing halfway."""

import pytest

import engine


def test_run_id_is_stable_and_sensitive():
    a = engine.RunSpec(N=300, alpha=0.001, seed=1)
    assert a.run_id == engine.RunSpec(N=300, alpha=0.001, seed=1).run_id
    assert a.run_id != engine.RunSpec(N=300, alpha=0.001, seed=2).run_id
    assert engine.RunSpec.from_flat(a.flat()).run_id == a.run_id


@pytest.mark.parametrize("kw, field", [
    (dict(measure=dict(gr=dict(phi=[0.66], r_max=3.0))), "measure.gr.r_max"),
    (dict(measure=dict(vdos=dict(phi=[0.75]))), "measure.vdos.phi[0]"),
    (dict(phi=dict(phi_initial=0.3, phi_max=0.6, phi_min=0.55, dphi=0.1)), "phi.dphi"),
    (dict(engine=dict(dt=0.2)), "engine.dt"),
    (dict(protocol="pressure", pressure=dict(p_max=0.3)), "pressure.p_max"),
    # runs that could not finish, or would measure nothing, refused before they start
    (dict(phi=dict(phi_initial=0.3, phi_max=0.6, phi_min=0.55, dphi=1e-12)), "phi.dphi"),
    (dict(protocol="pressure", pressure=dict(dp=1e-13)), "pressure.dp"),
    (dict(engine=dict(dt=1e-200)), "engine.dt"),
    (dict(engine=dict(dt=0.1), measure=dict(G=dict(method="oscillatory", omega=10.0))),
     "measure.G.omega"),
    (dict(measure=dict(G=dict(method="oscillatory", omega=1e-12))), "measure.G.omega"),
    (dict(measure=dict(G=dict(method="quasistatic", gamma0=1e-10))), "measure.G.gamma0"),
])
def test_inconsistent_specs_rejected_before_running(kw, field):
    with pytest.raises(ValueError) as e:
        engine.RunSpec(N=256, **kw)
    assert field in str(e.value)


def test_gr_within_half_box_accepted():
    engine.RunSpec(N=256, measure=dict(gr=dict(phi=[0.66], r_max=2.2)))


@pytest.mark.parametrize("kw, field", [
    (dict(protocol="pressure", pressure=dict(A=1e10)), "pressure.A"),
    (dict(seed=2**63), "seed"),  # (the catalog's int64 columns)
    (dict(measure=dict(G=dict(every=10**20))), "measure.G.every"),
    (dict(phi=dict(phi_initial=1e-12)), "phi.phi_initial"),  # (rounded to 0 on the grid)
    (dict(phi=dict(phi_min=1e-12)), "phi.phi_min"),
    (dict(engine=dict(eta=0.0), measure=dict(G=dict(method="quasistatic"))), "engine.eta"),
    (dict(engine=dict(eta=0.0), measure=dict(G=dict(method="oscillatory"))), "engine.eta"),
    (dict(phi=dict(stop_after_unjammed=10**20)), "phi.stop_after_unjammed"),
])
def test_out_of_range_fields_are_named(kw, field):
    """A too large to move the box within a run, integers netCDF cannot store, a phi the
    grid's rounding would take to 0, a G method that needs the damping without it."""
    with pytest.raises(ValueError) as e:
        engine.RunSpec(N=256, **kw)
    assert field in str(e.value).replace("\n  ", ".")


def test_the_seed_study_is_within_the_size_bounds():
    """The bounds leave the seed's own parameters alone: dphi = 1e-4, T_R = 100 at dt = 0.05,
    oscillatory G at Omega tau = 1e-4 over four cycles, quasistatic gamma0 = 1e-4."""
    engine.RunSpec(N=4000, phi=dict(dphi=1e-4), measure=dict(G=dict(method="oscillatory")))
    engine.RunSpec(N=4000, measure=dict(G=dict(method="quasistatic", gamma0=1e-4)))
    engine.RunSpec(N=4000, protocol="pressure", pressure=dict(dp=1e-5, A=10.0))


def test_quasistatic_G_refuses_a_strain_within_force_tol(jammed):
    """The engine function too: below 100 force_tol the strained copies would start at rest
    and the 'modulus' would be the affine one."""
    from engine.elasticity import shear_modulus_details
    with pytest.raises(ValueError, match="gamma0"):
        shear_modulus_details(jammed(), "quasistatic", gamma0=1e-10, force_tol=1e-10)
