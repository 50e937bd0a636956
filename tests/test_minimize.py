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
