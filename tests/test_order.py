"""Steinhardt's global Q_l (engine.order) against the closed-form values of perfect lattices and
a brute-force neighbour search."""

import numpy as np
import pytest

import engine
from engine.order import bond_order
from engine.packing import Packing, lattice_packing


def _q_closed_form(l, directions):
    """Q_l of a set of equivalent bond directions (every particle sees the same), from the
    Legendre addition theorem: Q_l^2 = (1/n^2) sum_{a,b} P_l(u_a . u_b)."""
    from scipy.special import eval_legendre
    u = directions / np.linalg.norm(directions, axis=1)[:, None]
    return np.sqrt(eval_legendre(l, u @ u.T).sum()) / len(u)


FCC12 = np.array([[a, b, 0] for a in (1, -1) for b in (1, -1)]
                 + [[a, 0, b] for a in (1, -1) for b in (1, -1)]
                 + [[0, a, b] for a in (1, -1) for b in (1, -1)], float)
SC6 = np.vstack([np.eye(3), -np.eye(3)])


@pytest.mark.parametrize("kind, k, bonds, known", [
    ("fcc", 12, FCC12, {4: 0.19094, 6: 0.57452}),
    ("sc", 6, SC6, {4: 0.76376, 6: 0.35355})])
def test_lattices_give_their_closed_form(kind, k, bonds, known):
    pk = lattice_packing(kind, 4, 0.5)
    for l, q in known.items():
        exact = _q_closed_form(l, bonds)
        assert exact == pytest.approx(q, abs=1e-5)   # (the literature's values)
        assert bond_order(pk, l, k) == pytest.approx(exact, rel=1e-12)


def test_a_rotated_cluster_keeps_its_value():
    """Q_l is rotation invariant: a cluster far from the walls of a large box, rotated."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(4)
    c = rng.normal(size=(300, 3)) * 3.0
    L = 1000.0
    q = [bond_order(Packing(c + L / 2, L, 0.0), l) for l in (4, 6)]
    for seed in range(3):
        r = Rotation.random(random_state=seed).apply(c)
        assert [bond_order(Packing(r + L / 2, L, 0.0), l) for l in (4, 6)] == \
            pytest.approx(q, rel=1e-10)


def test_relabelling_and_translation_leave_it_unchanged_and_a_gas_is_disordered():
    pk = engine.random_packing(400, 0.3, 5, 0.0)
    q = bond_order(pk)
    assert 0.0 < q < 0.1   # (uncorrelated bonds: about 1/sqrt(N k / 2) = 0.02)
    perm = np.random.default_rng(1).permutation(pk.N)
    assert bond_order(Packing(pk.positions[perm], pk.L, 0.0)) == pytest.approx(q, rel=1e-12)
    # a box translation of every particle (wrapped) changes no bond
    shifted = Packing((pk.positions + 0.37 * pk.L) % pk.L, pk.L, 0.0)
    assert bond_order(shifted) == pytest.approx(q, rel=1e-10)


def test_neighbours_are_those_of_a_brute_force_minimum_image_search():
    """Q_6 from every pair's minimum image, sorted, against the k-d tree's (small N)."""
    from scipy.special import sph_harm_y
    pk = engine.random_packing(60, 0.2, 2, 0.0)
    x, L = pk.positions, pk.L
    d = x[None, :, :] - x[:, None, :]
    d -= L * np.round(d / L)
    r = np.linalg.norm(d, axis=2)
    np.fill_diagonal(r, np.inf)
    nb = np.argsort(r, axis=1)[:, :8]
    b = np.take_along_axis(d, nb[..., None], axis=1).reshape(-1, 3)
    theta = np.arccos(b[:, 2] / np.linalg.norm(b, axis=1))
    phi = np.arctan2(b[:, 1], b[:, 0])
    qlm = np.array([sph_harm_y(6, m, theta, phi).mean() for m in range(-6, 7)])
    want = np.sqrt(4 * np.pi / 13 * np.sum(np.abs(qlm) ** 2))
    assert bond_order(pk, 6, 8) == pytest.approx(want, rel=1e-12)


def test_coordinates_at_the_box_edges_are_wrapped():
    """A coordinate a round-off below 0 (np.mod takes it to L itself) or several boxes away."""
    pk = lattice_packing("sc", 4, 0.5)
    want = bond_order(pk, 6, 6)
    x = pk.positions - pk.positions[0]   # (a translation: particle 0 at the origin)
    x[0, 0] = -1e-17
    x[1] += 7 * pk.L
    assert bond_order(Packing(x, pk.L, 0.0), 6, 6) == pytest.approx(want, rel=1e-12)


def test_bad_input_names_the_argument():
    pk = engine.random_packing(20, 0.1, 1, 0.0)
    with pytest.raises(ValueError, match=r"l = 6.5: must be an even integer"):
        bond_order(pk, 6.5)
    with pytest.raises(ValueError, match=r"l = 3: must be an even integer"):
        bond_order(pk, 3)
    # a box too small for k: a periodic image would be missed (SC of 2^3 cells, 6 neighbours)
    with pytest.raises(ValueError, match=r"k = 6: the 6 nearest neighbours reach .* >= L/2"):
        bond_order(lattice_packing("sc", 2, 0.5), 6, 6)
    with pytest.raises(ValueError, match=r"k = 20: must be an integer in \[1, N - 1\] = \[1, 19\]"):
        bond_order(pk, 6, 20)
    with pytest.raises(ValueError, match="strain"):
        bond_order(Packing(pk.positions, pk.L, 0.0, strain=0.1))
    with pytest.raises(TypeError, match="engine.Packing"):
        bond_order(pk.positions)
