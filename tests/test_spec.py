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
])
def test_inconsistent_specs_rejected_before_running(kw, field):
    with pytest.raises(ValueError) as e:
        engine.RunSpec(N=256, **kw)
    assert field in str(e.value)


def test_gr_within_half_box_accepted():
    engine.RunSpec(N=256, measure=dict(gr=dict(phi=[0.66], r_max=2.2)))
