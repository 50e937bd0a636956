"""Cell list plus Verlet list with a skin, valid under Lees–Edwards strain and box rescaling.

Cells are laid out in the sheared (lattice) coordinates s_x = x - g y (g the reduced strain), in
which the Lees–Edwards box is an ordinary periodic box; a cell's width along s_x is widened by
(1 + |g|) so that the 27 surrounding cells hold every pair closer than ``r_list`` in real space.
The search visits each pair of adjacent cells once (a cell with itself and with the forward
half of its 26 neighbours, ``HALF_STENCIL``) and files each pair under its lower index by a
counting sort. The search runs on positions wrapped into the box (``build``), so without shear
a candidate pair's minimum image is one conditional shift per axis (``box.min_image_wrapped``)
instead of the general floors. The list is a half list in CSR form: the neighbours j > i of
particle i are ``nbr[start[i]:start[i+1]]``, each pair once, in an order that depends only on the positions
(ascending j; ``Simulation.rebuild`` then moves a row's boundary pairs to its end,
``split_rows``).

Rebuild rule (``needs_rebuild``): a listed pair's separation changes by at most
2 max_i |u_i| + (|lambda - 1| + lambda |dgamma|) r_list, where u_i is the non-affine displacement
since the build and lambda, dgamma the box scale and strain changes. The list stays exact while
that bound is below the skin.
"""

import numpy as np
from numba import njit

from .box import le_offset, min_image, min_image_wrapped, wrap


# at most this many cells per particle: a dilute box (phi -> 0) would otherwise have ~(L/r)^3
# cells, more memory than its particles need (N = 64 at phi = 1e-9: 249 GB); fewer, wider cells
# find the same pairs (each row is sorted afterwards, so the list does not depend on them)
CELLS_PER_PARTICLE = 8


@njit(cache=True)
def cells_per_axis(L, width, N):
    """Cells per axis of a periodic box of side L for cells at least ``width`` wide: L/width,
    capped so that there are at most max(27, CELLS_PER_PARTICLE N) cells."""
    cap = max(3, int((CELLS_PER_PARTICLE * N) ** (1.0 / 3.0)))
    return max(1, min(int(L / width), cap))


# the forward half of the 26 neighbour offsets (lexicographically positive)
HALF_STENCIL = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)
                         if (a, b, c) > (0, 0, 0)], dtype=np.int64)


@njit(cache=True, nogil=True)
def _build(x, L, gamma, r_list, start, nbr):
    N = x.shape[0]
    off = le_offset(L, gamma)
    g = off / L
    rl2 = r_list * r_list
    ncx = cells_per_axis(L, r_list * (1.0 + abs(g)), N)
    ncy = cells_per_axis(L, r_list, N)
    ncz = ncy
    npairs = 0
    if ncx < 3 or ncy < 3:
        for i in range(N):
            start[i] = npairs
            for j in range(i + 1, N):
                dx, dy, dz = min_image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1],
                                       x[i, 2] - x[j, 2], L, off)
                if dx * dx + dy * dy + dz * dz < rl2:
                    if npairs >= nbr.shape[0]:
                        return -1
                    nbr[npairs] = j
                    npairs += 1
        start[N] = npairs
        return npairs
    ncell = ncx * ncy * ncz
    cell = np.empty(N, np.int64)
    count = np.zeros(ncell + 1, np.int64)
    for i in range(N):
        sx = x[i, 0] - g * x[i, 1]
        sx -= np.floor(sx / L) * L
        cx = min(int(sx / L * ncx), ncx - 1)
        cy = min(int(x[i, 1] / L * ncy), ncy - 1)
        cz = min(int(x[i, 2] / L * ncz), ncz - 1)
        c = (cx * ncy + cy) * ncz + cz
        cell[i] = c
        count[c + 1] += 1
    for c in range(ncell):
        count[c + 1] += count[c]
    fill = count[:-1].copy()
    members = np.empty(N, np.int64)
    for i in range(N):
        members[fill[cell[i]]] = i
        fill[cell[i]] += 1
    # each pair of adjacent cells once: a cell with itself (later members) and with the 13
    # cells of the forward half of its 3x3x3 stencil; pairs go to (min, max), then by row
    cap = nbr.shape[0]
    lo = np.empty(cap, np.int64)
    near = np.empty(14, np.int64)  # the cell itself, then its forward half-stencil
    for c in range(ncell):
        if count[c] == count[c + 1]:
            continue  # an empty cell (most of them in a dilute gas)
        cz = c % ncz
        cy = (c // ncz) % ncy
        cx = c // (ncz * ncy)
        near[0] = c
        for h in range(13):  # periodic neighbours by a conditional shift, not an integer %
            ox = cx + HALF_STENCIL[h, 0]
            oy = cy + HALF_STENCIL[h, 1]
            oz = cz + HALF_STENCIL[h, 2]
            ox += ncx if ox < 0 else (-ncx if ox >= ncx else 0)
            oy += ncy if oy < 0 else (-ncy if oy >= ncy else 0)
            oz += ncz if oz < 0 else (-ncz if oz >= ncz else 0)
            near[h + 1] = (ox * ncy + oy) * ncz + oz
        for m1 in range(count[c], count[c + 1]):
            i = members[m1]
            xi0, xi1, xi2 = x[i, 0], x[i, 1], x[i, 2]
            for h in range(14):
                oc = near[h]
                first = m1 + 1 if h == 0 else count[oc]
                for m2 in range(first, count[oc + 1]):
                    j = members[m2]
                    if off == 0.0:  # wrapped positions: one conditional shift per axis
                        dx, dy, dz = min_image_wrapped(xi0 - x[j, 0], xi1 - x[j, 1],
                                                       xi2 - x[j, 2], L)
                    else:
                        dx, dy, dz = min_image(xi0 - x[j, 0], xi1 - x[j, 1],
                                               xi2 - x[j, 2], L, off)
                    if dx * dx + dy * dy + dz * dz < rl2:
                        if npairs >= cap:
                            return -1
                        lo[npairs] = min(i, j)
                        nbr[npairs] = max(i, j)
                        npairs += 1
    # counting sort of the pairs by their lower index into the CSR rows
    start[:] = 0
    for k in range(npairs):
        start[lo[k] + 1] += 1
    for r in range(N):
        start[r + 1] += start[r]
    fill = start[:-1].copy()
    hi = nbr[:npairs].copy()
    for k in range(npairs):
        nbr[fill[lo[k]]] = hi[k]
        fill[lo[k]] += 1
    return npairs


@njit(cache=True, nogil=True)
def _sort_rows(start, nbr):
    # order within a row independent of cell traversal, so the list depends only on positions;
    # rows are short (a few to ~15 entries), where insertion sort beats a sort call per row
    for i in range(start.shape[0] - 1):
        for k in range(start[i] + 1, start[i + 1]):
            v = nbr[k]
            m = k - 1
            while m >= start[i] and nbr[m] > v:
                nbr[m + 1] = nbr[m]
                m -= 1
            nbr[m + 1] = v


@njit(cache=True, nogil=True)
def split_rows(x, start, nbr, L):
    """Reorder each row into its interior pairs, then its boundary pairs; returns ``mid``, where
    row i's boundary pairs begin.

    A pair is *interior* when the raw difference x_i - x_j of the (wrapped) positions is its
    minimum image (|d| <= L/2 on every axis), *boundary* when the image across a face is the
    nearer one. Until the next build the particles move by less than half the skin and a pair
    stays closer than r_list << L/2, so an interior pair's raw difference stays its minimum
    image as long as the positions are not wrapped in between: the unsheared kernels
    (``engine.integrate``) then skip the minimum image for interior pairs. Each part keeps the
    row's order (a stable partition), so the list still depends only on the positions.
    """
    N = x.shape[0]
    h = 0.5 * L
    mid = np.empty(N, np.int64)
    bnd = np.empty(nbr.shape[0], nbr.dtype)  # a row's boundary pairs, until it is done
    for i in range(N):
        n_in = start[i]
        n_b = 0
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            if (abs(x[i, 0] - x[j, 0]) <= h and abs(x[i, 1] - x[j, 1]) <= h
                    and abs(x[i, 2] - x[j, 2]) <= h):
                nbr[n_in] = j  # never ahead of k: interior pairs move up in place
                n_in += 1
            else:
                bnd[n_b] = j
                n_b += 1
        mid[i] = n_in
        nbr[n_in:start[i + 1]] = bnd[:n_b]
    return mid


@njit(cache=True, nogil=True)
def sublist(x, start, nbr, mid, L, gamma, r_cut):
    """(start, nbr, mid) of the listed pairs closer than ``r_cut``, each row in its order.

    Distances as the kernels take them (``engine.integrate``, ``engine.minimize``): in an
    unstrained box the raw difference for a row's interior pairs and one conditional shift
    per axis for its boundary pairs (from ``mid[i]`` on), in a strained one the Lees–Edwards
    minimum image for every pair. The kept pairs stay in the row's order and split, so a
    kernel that skips pairs beyond the cutoff adds up exactly the same terms, in the same
    order, on the sub-list as on the list, as long as the sub-list holds every pair within
    the cutoff (``Simulation.minimize`` keeps it for as long as the particles moved less than
    half of r_cut - 1 since it was cut).
    """
    N = x.shape[0]
    off = le_offset(L, gamma)
    sheared = off != 0.0
    rc2 = r_cut * r_cut
    s2 = np.empty(N + 1, np.int64)
    n2 = np.empty(nbr.shape[0], np.int64)
    m2 = np.empty(N, np.int64)
    kept = 0
    for i in range(N):
        s2[i] = kept
        m2[i] = -1
        for k in range(start[i], start[i + 1]):
            if k == mid[i]:
                m2[i] = kept
            j = nbr[k]
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            if sheared:
                dx, dy, dz = min_image(dx, dy, dz, L, off)
            elif k >= mid[i]:
                dx, dy, dz = min_image_wrapped(dx, dy, dz, L)
            if dx * dx + dy * dy + dz * dz < rc2:
                n2[kept] = j
                kept += 1
        if m2[i] < 0:  # no boundary pairs in the row
            m2[i] = kept
    s2[N] = kept
    return s2, n2[:kept].copy(), m2


@njit(cache=True, nogil=True)
def closest_listed_pair(x, start, nbr, L, gamma):
    """(r^2, i, j) of the closest pair in a half list (r^2 = inf when the list is empty)."""
    off = le_offset(L, gamma)
    best, bi, bj = np.inf, -1, -1
    for i in range(x.shape[0]):
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            dx, dy, dz = min_image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], L, off)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < best:
                best, bi, bj = r2, i, j
    return best, bi, bj


def check_box(L, r_list):
    """The minimum-image convention needs r_list < L / 2 (1 + 1/2) for the worst reduced strain."""
    if not L > 3.0 * r_list:
        raise ValueError(
            f"L = {L:.4g}: the box must be longer than 3 r_list = {3 * r_list:.4g} "
            "(increase N or lower phi)")


def build(x, L, gamma, r_list):
    """Half Verlet list (start, nbr) of all pairs closer than r_list (see module docstring).

    The cell search needs the positions in the box: if any is outside [0, L) (FIRE does not
    wrap, a caller's packing may not be), the search runs on a wrapped copy."""
    check_box(L, r_list)
    N = x.shape[0]
    if not (x.min() >= 0.0 and x.max() < L):
        x = x.copy()
        wrap(x, L, le_offset(L, gamma))
    start = np.empty(N + 1, np.int64)
    size = max(64, int(16 * N))
    while True:
        nbr = np.empty(size, np.int64)
        n = _build(x, L, gamma, r_list, start, nbr)
        if n >= 0:
            nbr = nbr[:n].copy()
            _sort_rows(start, nbr)
            return start, nbr
        size *= 2


def brute_force_pairs(x, L, gamma, r_cut):
    """All pairs (i < j) closer than r_cut, by checking every pair (for tests)."""
    from .box import min_image_array
    i, j = np.triu_indices(x.shape[0], 1)
    d = min_image_array(x[i] - x[j], L, gamma)
    keep = np.einsum("ij,ij->i", d, d) < r_cut * r_cut
    return set(zip(i[keep].tolist(), j[keep].tolist()))


def pairs_of(start, nbr):
    """The set of pairs (i, j) held by a CSR half list."""
    i = np.repeat(np.arange(start.shape[0] - 1), np.diff(start))
    return set(zip(i.tolist(), nbr.tolist()))


def drift_bound(max_disp, L, L0, gamma, gamma0, r_list):
    """Largest change of any listed pair's separation since the build (module docstring)."""
    lam = L / L0
    return 2.0 * max_disp + (abs(lam - 1.0) + lam * abs(gamma - gamma0)) * r_list
