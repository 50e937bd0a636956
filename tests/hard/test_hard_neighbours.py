"""Case 6: box rescaling steps that move particles further than the skin.

After ``Simulation.rescale`` (the phi protocol's affine step) the Verlet list must still hold every
pair closer than ell_c: either it was rebuilt (then it equals brute force at r_list exactly) or the
drift bound proves it still complete. Checked against ``brute_force_pairs`` for single jumps far
beyond the skin, for sequences of sub-skin steps that add up to more than the skin, under a
Lees–Edwards strain, and through the MD kernel's forces.
"""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

import engine
from engine.neighbours import brute_force_pairs, pairs_of
from engine.observables import net_forces
from engine.simulation import Simulation


@pytest.fixture(scope="module")
def jammed64():
    pk = engine.random_packing(64, 0.3, 5, 0.0).rescaled(0.70)
    return engine.relax(pk, force_tol=1e-10, time_max=2e3)


@pytest.fixture(scope="module")
def jammed100():
    pk = engine.random_packing(100, 0.3, 5, 0.0).rescaled(0.70)
    return engine.relax(pk, force_tol=1e-10, time_max=2e3)


def assert_list_complete(sim):
    pk = sim.packing()
    listed = pairs_of(sim.start, sim.nbr)
    need = brute_force_pairs(pk.positions, pk.L, pk.strain, 1.0)
    missing = need - listed
    assert not missing, f"{len(missing)} interacting pairs missing from the list, e.g. {sorted(missing)[:3]}"
    return listed


def skin_drift(phi_from, phi_to, r_list=1.2):
    """Change of a pair at r_list under the affine rescale phi_from -> phi_to."""
    return abs((phi_from / phi_to) ** (1 / 3) - 1) * r_list


@pytest.mark.parametrize("phi_to", [0.30, 0.45, 0.62, 0.69, 0.71, 0.75, 0.85])
def test_single_rescale_far_beyond_the_skin(jammed100, phi_to):
    sim = Simulation(jammed100)
    builds = sim.n_builds
    sim.rescale(phi_to)
    assert sim.phi == pytest.approx(phi_to, rel=1e-12)
    listed = assert_list_complete(sim)
    if skin_drift(0.70, phi_to) >= sim.skin:
        assert sim.n_builds == builds + 1
        pk = sim.packing()
        assert listed == brute_force_pairs(pk.positions, pk.L, pk.strain, sim.r_list)


def test_compressing_jump_beyond_skin_rebuilds(jammed64):
    """0.30 -> 0.70 shrinks every separation by 25%: a pair at 1.3 (outside the list) comes to
    0.98 (interacting). The rescale must rebuild."""
    pk = jammed64.rescaled(0.30)
    sim = Simulation(pk)
    builds = sim.n_builds
    sim.rescale(0.70)
    assert sim.n_builds == builds + 1
    assert_list_complete(sim)


@pytest.mark.parametrize("gamma", [0.0, 0.37, 2.9])
@pytest.mark.parametrize("direction", [+1, -1])
def test_many_small_rescales_accumulate_beyond_the_skin(jammed100, gamma, direction):
    """80 steps of 0.004 in phi between 0.42 and 0.74, each moving a pair at r_list by < 0.002
    (< 2% of the skin), together by 0.25 > skin: the drift bookkeeping must rebuild on the way and
    the list must never miss an interacting pair."""
    phis = 0.42 + 0.004 * np.arange(81)
    if direction < 0:
        phis = phis[::-1]
    sim = Simulation(jammed100.rescaled(float(phis[0])).with_(strain=gamma), skin=0.2)
    builds = sim.n_builds
    for phi in phis[1:]:
        assert skin_drift(phi - 0.004 * direction, phi) < 0.02 * sim.skin
        sim.rescale(float(phi))
        assert_list_complete(sim)
    assert sim.n_builds > builds
    assert sim.gamma == gamma


def test_rescale_then_kernel_forces_match_brute_force(jammed64):
    """After a rescale that did not rebuild, the kernel's forces are those of all pairs."""
    sim = Simulation(jammed64, eta=1.0)
    sim.rescale(0.712)
    builds = sim.n_builds
    pk = sim.packing()
    sim.advance(1)
    assert sim.n_builds == builds  # no rebuild needed: the drift bound held
    np.testing.assert_allclose(sim.F, net_forces(pk), atol=1e-12)


def test_barostat_compression_beyond_skin(jammed100):
    """The pressure-controlled box rate shrinks L by 19% (a pair at r_list moves by more than the
    skin) from a dilute state to jamming; the list stays complete at every check."""
    sim = Simulation(jammed100.rescaled(0.36))
    L0 = sim.L
    builds = sim.n_builds
    for _ in range(15):
        sim.advance(200, barostat=(0.01, 1.0, 2e-3, 1e-7))
        assert_list_complete(sim)
    assert (1 - sim.L / L0) * sim.r_list > sim.skin
    assert sim.n_builds > builds
    assert np.isfinite(engine.pressure(sim.packing()))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(steps=st.lists(st.floats(-0.04, 0.04), min_size=1, max_size=6),
       gamma=st.sampled_from([0.0, 0.25, -0.4]))
def test_random_rescale_sequences_never_miss_a_pair(jammed100, steps, gamma):
    sim = Simulation(jammed100.with_(strain=gamma))
    phi = 0.70
    for s in steps:
        phi = float(np.clip(phi + s, 0.40, 0.76))
        sim.rescale(phi)
        assert_list_complete(sim)


def test_rescale_to_a_box_too_small_for_the_list_is_refused(jammed64):
    """N = 64 at phi = 0.9, skin 0.2: L = 3.34 < 3 r_list = 3.6. The rescale must refuse."""
    sim = Simulation(jammed64, skin=0.2)
    with pytest.raises(ValueError, match=r"L = .*box must be longer than 3 r_list"):
        sim.rescale(0.9)
        sim.rebuild()
