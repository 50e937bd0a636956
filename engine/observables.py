"""Measurements on a configuration: stress (p, sigma_xy), contacts (Z, rattlers, Psi), energies.

Stress, seed Supplemental Eqs. for p and sigma:
    T_ab = (1/V) [ sum_i m v_ia v_ib + sum_{i<j} r_ij,a F_ij,b ],
    p = tr(T) / 3,   sigma_xy = -T_xy,
with F_ij = f(r_ij) n_ij (plus the damping force when velocities and eta are given). For a
configuration at rest p = -dU/dV and sigma_xy = (1/V) dU/dgamma.

Contacts: a pair interacts when r < ell_c (DESIGN.md: f(r) != 0, r < ell_c; a pair exactly at
r = (1 - 2 alpha) ell_c has f = 0 but stiffness s = +1 and counts, as in the Hessian). Rattlers are removed iteratively: a
particle with fewer than 4 interacting neighbours among the remaining particles is a rattler.
Z = 2 N_pair / N_non-rattler over pairs of non-rattlers (0 when every particle is a rattler).
Psi is the fraction of those pairs in the locally destabilising regime (1 - alpha) <= r < 1.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from . import neighbours
from .box import le_offset, min_image
from .packing import takes_packing


@njit(cache=True)
def _pair_geometry(x, start, nbr, L, gamma):
    off = le_offset(L, gamma)
    M = start[-1]
    i_of = np.empty(M, np.int64)
    sep = np.empty((M, 3))
    for i in range(x.shape[0]):
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            dx, dy, dz = min_image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], L, off)
            i_of[k] = i
            sep[k, 0] = dx
            sep[k, 1] = dy
            sep[k, 2] = dz
    return i_of, sep


@njit(cache=True, nogil=True)
def _scatter(n, i, j, V):
    out = np.zeros((n, V.shape[1]))
    for k in range(i.size):
        for c in range(V.shape[1]):
            out[i[k], c] += V[k, c]
    for k in range(j.size):
        for c in range(V.shape[1]):
            out[j[k], c] -= V[k, c]
    return out


def scatter_pairs(n, i, j, V):
    """sum over pairs of +V_k on particle i_k and -V_k on j_k, shape (n,) + V.shape[1:].

    The same sums in the same order as ``np.add.at(out, i, V); np.add.at(out, j, -V)``
    (bitwise), without add.at's slow unbuffered path.
    """
    V = np.asarray(V, dtype=float)
    flat = np.ascontiguousarray(V.reshape(V.shape[0], int(np.prod(V.shape[1:]))))
    out = _scatter(int(n), np.asarray(i, np.int64), np.asarray(j, np.int64), flat)
    return out.reshape((int(n),) + V.shape[1:])


@dataclass(frozen=True)
class Pairs:
    """Every pair closer than ell_c: indices i < j, separation r_i - r_j (min image), distance."""
    i: np.ndarray
    j: np.ndarray
    sep: np.ndarray
    r: np.ndarray


def pairs_within_cutoff(packing, cutoff=1.0):
    """All pairs with r < cutoff (ell_c by default), via the cell list."""
    start, nbr = neighbours.build(packing.positions, packing.L, packing.strain, cutoff)
    i, sep = _pair_geometry(packing.positions, start, nbr, packing.L, packing.strain)
    return Pairs(i, nbr.copy(), sep, np.sqrt(np.einsum("ij,ij->i", sep, sep)))


def _check_no_coincident(pairs, packing):
    if pairs.r.size and pairs.r.min() == 0.0:
        k = int(np.argmin(pairs.r))
        raise ValueError(f"positions: particles {pairs.i[k]} and {pairs.j[k]} coincide (r = 0); "
                         "the force direction is undefined")


def pair_forces(packing, pairs=None, eta=0.0, gdot=0.0, edot=0.0):
    """F_ij (force on i from j) for every pair within the cutoff, shape (M, 3).

    With eta > 0 the damping force uses the lab-frame relative velocity: peculiar velocities
    plus the shear flow gdot y_ij e_x and the box flow edot r_ij (seed Eqs. S5-S6, as the step
    kernels take it).
    """
    from .forces import pair_force
    pairs = pairs_within_cutoff(packing) if pairs is None else pairs
    _check_no_coincident(pairs, packing)
    f = pair_force(pairs.r, packing.alpha)
    if eta > 0:
        dv = packing.velocities[pairs.i] - packing.velocities[pairs.j]
        if gdot:
            dv[:, 0] += gdot * pairs.sep[:, 1]
        if edot:
            dv += edot * pairs.sep
        vn = np.einsum("ij,ij->i", dv, pairs.sep) / pairs.r
        f = f - eta * vn * (pairs.r < packing.d)
    return (f / pairs.r)[:, None] * pairs.sep if pairs.r.size else np.zeros((0, 3))


@takes_packing
def stress_tensor(packing, *, kinetic=False, eta=0.0, gdot=0.0, edot=0.0, pairs=None):
    """T_ab of the module docstring (3x3); kinetic and damping parts only when asked, the
    damping at shear rate gdot and box strain rate edot (``pair_forces``)."""
    pairs = pairs_within_cutoff(packing) if pairs is None else pairs
    F = pair_forces(packing, pairs, eta, gdot, edot)
    T = pairs.sep.T @ F
    if kinetic:
        T += packing.velocities.T @ packing.velocities
    return T / packing.volume


@takes_packing
def pressure(packing):
    """Static virial pressure p = (1/3V) sum_{i<j} f(r_ij) r_ij of a configuration at rest, in
    E = k/ell_c (a float; negative under cohesive tension)."""
    return float(np.trace(stress_tensor(packing)) / 3.0)


@takes_packing
def shear_stress(packing):
    """Static shear stress sigma_xy = -(1/V) sum_{i<j} x_ij F_ij,y (seed Supplemental Eq.), in
    E = k/ell_c (a float)."""
    return float(-stress_tensor(packing)[0, 1])


@takes_packing
def potential_energy(packing, pairs=None):
    """Total potential energy U = sum over pairs of U(r_ij)."""
    from .forces import pair_energy
    pairs = pairs_within_cutoff(packing) if pairs is None else pairs
    return float(np.sum(pair_energy(pairs.r, packing.alpha)))


def net_forces(packing, pairs=None):
    """The total elastic force on every particle, shape (N, 3)."""
    pairs = pairs_within_cutoff(packing) if pairs is None else pairs
    return scatter_pairs(packing.N, pairs.i, pairs.j, pair_forces(packing, pairs))


@dataclass(frozen=True)
class Contacts:
    """The interacting-contact network after rattler removal.

    ``solid``: the particles form one solid: a non-rattler network that wraps the box (a
    jammed packing or a gel, whose rattlers alone move, in their cages), or a non-rattler
    network whose interacting pairs, rattlers' included, link every particle into one cluster
    (a collapsed cohesive system). Rigid clusters floating in a granular gas, or one cluster
    and a single free particle, are ``rigid`` but not solid.
    """
    Z: float
    n_rattlers: int
    rattler: np.ndarray      # bool (N,)
    psi: float
    pairs: np.ndarray        # (M, 2) non-rattler interacting pairs
    n_interacting: int       # all interacting pairs, rattlers included
    wraps: bool              # the non-rattler network wraps the periodic box (``percolates``)
    solid: bool              # one solid (above)

    @property
    def rigid(self):
        """True when a non-rattler contact network exists (DESIGN.md's rigidity: a floating
        cluster of a cohesive gas counts)."""
        return self.pairs.shape[0] > 0


def remove_rattlers(N, i, j, z_min=4, stays=None):
    """Boolean rattler mask: iteratively drop particles with fewer than z_min neighbours.

    ``stays(candidates, alive_pair)``, optional: a boolean array, true for those of this
    round's candidates (particle indices) that are kept all the same, given the pairs still
    alive (``hessian.floppy_rattlers``)."""
    alive_pair = np.ones(i.size, bool)
    rattler = np.zeros(N, bool)
    while True:
        deg = np.bincount(i[alive_pair], minlength=N) + np.bincount(j[alive_pair], minlength=N)
        new = np.flatnonzero((deg < z_min) & ~rattler)
        if stays is not None and new.size:
            new = new[~stays(new, alive_pair)]
        if not new.size:
            return rattler
        rattler[new] = True
        alive_pair &= ~(rattler[i] | rattler[j])


@njit(cache=True)
def _root(parent, a):
    """The root of a in a union-find forest, halving the path on the way."""
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True)
def _root_and_image(parent, img, a):
    """The root of a in the union-find with image offsets and a's image relative to it (three
    integers); compresses the path, each node on it then pointing at the root with its image
    relative to the root."""
    o0 = o1 = o2 = 0
    q = a
    while parent[q] != q:
        o0 += img[q, 0]
        o1 += img[q, 1]
        o2 += img[q, 2]
        q = parent[q]
    root = q
    c0, c1, c2 = o0, o1, o2
    q = a
    while q != root:
        nxt = parent[q]
        d0, d1, d2 = img[q, 0], img[q, 1], img[q, 2]
        parent[q] = root
        img[q, 0], img[q, 1], img[q, 2] = c0, c1, c2
        c0, c1, c2 = c0 - d0, c1 - d1, c2 - d2
        q = nxt
    return root, o0, o1, o2


@njit(cache=True)
def _network(x, L, off, i, j, sep, r, rattler, clusters):
    """One pass over the pairs (i_k, j_k) with minimum-image separations sep_k and distances
    r_k; those with r_k < ell_c interact. Returns (wraps, one_cluster):

    - wraps: the interacting pairs of non-rattlers wrap the box. A union-find whose nodes
      carry their image of the box relative to their root: pair k puts j_k's image next to
      i_k at label(i_k) - n_k, with n_k the three integers of the lattice vector
      sep_k - (x_i - x_j) = n_x L e_x + n_y (off, L, 0) + n_z L e_z (Lees–Edwards images,
      ``box``); two paths that reach one particle in different images close a cycle around
      the box.
    - one_cluster (only with ``clusters`` and where the network does not wrap): all
      interacting pairs, rattlers' included, link every particle into one cluster.
    """
    N = x.shape[0]
    parent = np.arange(N)
    img = np.zeros((N, 3), np.int64)  # a particle's image relative to its parent's
    comp = np.arange(N)  # the plain union-find of the clusters
    n_comp = N
    for k in range(i.size):
        if r[k] >= 1.0:
            continue
        a, b = i[k], j[k]
        if clusters:
            ca, cb = _root(comp, a), _root(comp, b)
            if ca != cb:
                comp[cb] = ca
                n_comp -= 1
        if rattler[a] or rattler[b]:
            continue
        ny = np.rint((sep[k, 1] - (x[a, 1] - x[b, 1])) / L)
        n0 = np.int64(np.rint((sep[k, 0] - (x[a, 0] - x[b, 0]) - ny * off) / L))
        n2 = np.int64(np.rint((sep[k, 2] - (x[a, 2] - x[b, 2])) / L))
        n1 = np.int64(ny)
        ra, a0, a1, a2 = _root_and_image(parent, img, a)
        rb, b0, b1, b2 = _root_and_image(parent, img, b)
        t0, t1, t2 = a0 - n0, a1 - n1, a2 - n2  # b's image next to a, relative to ra
        if ra == rb:
            if b0 != t0 or b1 != t1 or b2 != t2:
                return True, False
        else:
            parent[rb] = ra
            img[rb, 0], img[rb, 1], img[rb, 2] = t0 - b0, t1 - b1, t2 - b2
    return False, clusters and n_comp == 1


def _network_of(packing, pairs, rattler, clusters):
    off = (packing.strain - np.floor(packing.strain + 0.5)) * packing.L
    return _network(packing.positions, packing.L, off, np.asarray(pairs.i, np.int64),
                    np.asarray(pairs.j, np.int64), pairs.sep, pairs.r, rattler, clusters)


@takes_packing
def percolates(packing, pairs=None):
    """Whether the network of interacting pairs (r < ell_c, the contacts' rule) wraps the
    periodic box: a closed path of pairs that goes from a particle to one of its own images
    (in any direction). Only such a network can hold a stress across the box; a finite
    cluster, rigid or not, leaves the box free to expand around it (a tensile failure of the
    pressure protocol, ``engine.driver.run``). Each pair's image vector is the lattice vector
    between its minimum-image and raw separations (Lees–Edwards images included, ``box``;
    positions may differ from the wrapped ones by lattice vectors, as between list rebuilds)."""
    pairs = pairs_within_cutoff(packing) if pairs is None else pairs
    return bool(_network_of(packing, pairs, np.zeros(packing.N, np.bool_), False)[0])


@takes_packing
def contacts(packing, pairs=None):
    """The contact network of the module docstring as a ``Contacts`` record: ``Z`` (2 N_pair /
    N_non-rattler, 0 without a network), ``n_rattlers`` and the boolean mask ``rattler``
    (iteratively fewer than 4 interacting neighbours), ``psi`` (fraction of the non-rattler
    contacts in the destabilising regime), ``pairs`` ((M, 2) non-rattler interacting pairs),
    ``n_interacting`` (all interacting pairs), ``rigid`` (a network exists), ``wraps`` (it
    wraps the periodic box, ``percolates``) and ``solid`` (it wraps the box, or the
    interacting pairs link all particles into one cluster; ``Contacts``)."""
    pairs = pairs_within_cutoff(packing) if pairs is None else pairs
    inter = pairs.r < 1.0  # the same rule as the Hessian and the MD kernels (s != 0)
    i, j, r = pairs.i[inter], pairs.j[inter], pairs.r[inter]
    rattler = remove_rattlers(packing.N, i, j)
    keep = ~(rattler[i] | rattler[j])
    n_nr = packing.N - int(rattler.sum())
    npair = int(keep.sum())
    Z = 2.0 * npair / n_nr if n_nr > 0 else 0.0
    psi = float(np.mean(r[keep] >= packing.d)) if npair else 0.0
    wraps, one_cluster = _network_of(packing, pairs, rattler, True) if npair else (False, False)
    return Contacts(Z, int(rattler.sum()), rattler, psi, np.stack([i[keep], j[keep]], 1),
                    int(inter.sum()), bool(wraps), bool(wraps or one_cluster))
