"""The Verlet list equals a brute-force pair search, in strained and rescaled boxes."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from engine import neighbours
from engine.box import min_image_array, wrap, le_offset


def _config(N, L, gamma, seed):
    x = np.random.default_rng(seed).random((N, 3)) * L
    wrap(x, L, le_offset(L, gamma))
    return x


@settings(max_examples=40, deadline=None)
@given(N=st.integers(2, 300), L=st.floats(3.7, 9.0), gamma=st.floats(-3.0, 3.0),
       r_list=st.floats(0.5, 1.2), seed=st.integers(0, 2**31))
def test_list_equals_brute_force(N, L, gamma, r_list, seed):
    if L <= 3 * r_list:
        return
    x = _config(N, L, gamma, seed)
    start, nbr = neighbours.build(x, L, gamma, r_list)
    assert neighbours.pairs_of(start, nbr) == neighbours.brute_force_pairs(x, L, gamma, r_list)


@settings(max_examples=25, deadline=None)
@given(N=st.integers(2, 600), L=st.floats(3.4, 12.0), r_list=st.floats(0.5, 1.1),
       seed=st.integers(0, 2**31))
def test_unsheared_list_equals_brute_force(N, L, r_list, seed):
    """gamma = 0 takes the search's conditional-shift minimum image (a separate code path)."""
    if L <= 3 * r_list:
        return
    x = _config(N, L, 0.0, seed)
    start, nbr = neighbours.build(x, L, 0.0, r_list)
    assert neighbours.pairs_of(start, nbr) == neighbours.brute_force_pairs(x, L, 0.0, r_list)
    assert all(np.all(np.diff(nbr[start[i]:start[i + 1]]) > 0) for i in range(N))  # sorted rows


@pytest.mark.parametrize("gamma", [0.0, 0.37])
def test_positions_outside_the_box_give_the_list_of_the_wrapped_ones(gamma):
    """FIRE leaves positions unwrapped, and a caller's packing may be anywhere: the list is
    that of the wrapped positions, and the caller's array is not modified."""
    L, r_list = 7.0, 1.1
    x = _config(400, L, gamma, 3)
    n = np.random.default_rng(4).integers(-2, 3, size=x.shape)
    shifted = x + n * L
    shifted[:, 0] += n[:, 1] * le_offset(L, gamma)  # a Lees–Edwards image (module box)
    before = shifted.copy()
    a = neighbours.build(x, L, gamma, r_list)
    b = neighbours.build(shifted, L, gamma, r_list)
    assert neighbours.pairs_of(*a) == neighbours.pairs_of(*b)
    assert np.array_equal(shifted, before)


def test_lees_edwards_wrap_is_periodic_in_strain():
    """Strain of many box lengths: the geometry depends only on the fractional part."""
    x = _config(200, 6.0, 0.3, 1)
    for shift in (1.0, 7.0, -12.0):
        d1 = min_image_array(x[:, None] - x[None], 6.0, 0.3)
        d2 = min_image_array(x[:, None] - x[None], 6.0, 0.3 + shift)
        np.testing.assert_allclose(d1, d2, atol=1e-9)


def test_min_image_is_nearest_image():
    """Against an explicit search over 5^3 Lees–Edwards images."""
    rng = np.random.default_rng(3)
    L, gamma = 5.0, 0.37
    d = rng.uniform(-L, L, (500, 3))
    best = np.full(500, np.inf)
    for nx in range(-2, 3):
        for ny in range(-2, 3):
            for nz in range(-2, 3):
                img = d - np.array([nx * L + ny * gamma * L, ny * L, nz * L])
                best = np.minimum(best, np.linalg.norm(img, axis=1))
    mi = np.linalg.norm(min_image_array(d, L, gamma), axis=1)
    close = best < L / 3  # unique within the range the lists use
    np.testing.assert_allclose(mi[close], best[close], rtol=1e-12)


def test_drift_bound_triggers_for_rescale_beyond_skin():
    # a 10% box change moves pairs at r_list by 0.12 > skin 0.1
    assert neighbours.drift_bound(0.0, 1.1, 1.0, 0.0, 0.0, 1.2) >= 0.1
    assert neighbours.drift_bound(0.01, 1.0, 1.0, 0.02, 0.0, 1.2) < 0.1


@settings(max_examples=30, deadline=None)
@given(N=st.integers(2, 300), L=st.floats(3.7, 9.0), gamma=st.sampled_from([0.0, 0.0, 0.41]),
       r_cut=st.floats(0.5, 1.1), seed=st.integers(0, 2**31))
def test_sublist_keeps_the_listed_pairs_within_the_cutoff_in_row_order(N, L, gamma, r_cut,
                                                                       seed):
    """``sublist`` (the list of FIRE and the unsheared MD kernels) against a brute-force filter of the Verlet list's pairs by
    their minimum-image distance, on positions moved off the box after the build (as the
    unsheared kernels leave them): the same pairs, each row in its order, and the row split
    into interior and boundary pairs where the kernels expect it."""
    r_list = 1.1
    if L <= 3 * r_list:
        return
    x = _config(N, L, gamma, seed)
    start, nbr = neighbours.build(x, L, gamma, r_list)
    mid = neighbours.split_rows(x, start, nbr, L)
    x = x + np.random.default_rng(seed + 1).uniform(-0.02, 0.02, x.shape)  # drift, unwrapped
    s2, n2, m2 = neighbours.sublist(x, start, nbr, mid, L, gamma, r_cut)
    off = le_offset(L, gamma)
    for i in range(N):
        row = nbr[start[i]:start[i + 1]]
        d = min_image_array(x[i] - x[row], L, gamma)
        keep = np.einsum("ij,ij->i", d, d) < r_cut**2
        assert np.array_equal(n2[s2[i]:s2[i + 1]], row[keep])
        if off == 0.0:  # interior pairs (raw difference = minimum image) before m2[i]
            interior = np.arange(start[i], start[i + 1]) < mid[i]
            assert m2[i] - s2[i] == np.count_nonzero(interior & keep)


def test_dilute_box_uses_few_wide_cells_and_finds_every_pair():
    """In a box far wider than its particles need (L / r_list >> N^(1/3)) the cell grid is
    capped at CELLS_PER_PARTICLE N cells (N = 64 at phi = 1e-9 asked for 249 GB before); the
    wider cells find the same pairs as a brute-force search."""
    from engine import random_packing
    from engine.neighbours import CELLS_PER_PARTICLE, brute_force_pairs, build, cells_per_axis
    N, L = 50, 60.0
    assert cells_per_axis(L, 1.1, N) ** 3 <= CELLS_PER_PARTICLE * N < (L / 1.1) ** 3
    x = np.random.default_rng(3).random((N, 3)) * 4.0 + 30.0   # a clump: pairs exist
    x[:5] = [[0.2, 0.3, 0.1], [59.7, 0.3, 0.1], [0.2, 59.5, 0.4], [30.0, 0.5, 59.8], [5, 5, 5]]
    start, nbr = build(x, L, 0.0, 1.1)
    got = {(i, int(j)) for i in range(N) for j in nbr[start[i]:start[i + 1]]}
    want = brute_force_pairs(x, L, 0.0, 1.1)
    assert got == want and len(want) > 20
    pk = random_packing(64, 1e-9, 0)                            # placed in milliseconds
    assert pk.N == 64 and pk.L > 3000
