"""The Hessian M of the seed (main text Eq. M) and its unstressed part M_un (Supplemental Eq. Mun).

    M = sum_<ij> |ij> [ s_ij k n_ij n_ij^T - (f_ij / r_ij) (I - n_ij n_ij^T) ] <ij|,

where <ij|u> = u_i - u_j, so the pair block B_ij enters as +B at (i,i) and (j,j) and -B at
(i,j) and (j,i). The sum runs over every pair closer than ell_c (s_ij != 0). ``stressed=False``
drops the tension term. Rattlers can be removed: their rows and columns and every pair that
involves them are dropped. ``remove_rattlers=True`` removes the rattlers of ``contacts`` (the
seed's Z rule: iteratively fewer than 4 interacting neighbours); ``"floppy"`` all of them but
those held in tension (``floppy_rattlers``), as the linear-response G needs.

``PairHessian`` holds M as its pair blocks and applies it without assembling it,
M u = sum_<ij> |ij> B_ij (u_i - u_j): per pair 6 numbers (B_ij is symmetric) instead of the 36
entries that the four blocks take in a sparse matrix, so that at N = 4000 the operator fits in
the core's cache (the conjugate-gradient solves of ``elasticity``, ``cg``).
"""

import numpy as np
import scipy.sparse as sp
from numba import njit

from .forces import pair_force, stiffness_sign
from .observables import contacts as _contacts
from .observables import pairs_within_cutoff, remove_rattlers, scatter_pairs
from .packing import takes_packing


def pair_blocks(packing, pairs, stressed=True):
    """The 3x3 blocks B_ij (M, 3, 3) of the pairs."""
    n = pairs.sep / pairs.r[:, None]
    nn = n[:, :, None] * n[:, None, :]
    s = stiffness_sign(pairs.r, packing.alpha)
    B = s[:, None, None] * nn
    if stressed:
        f = pair_force(pairs.r, packing.alpha)
        B = B - (f / pairs.r)[:, None, None] * (np.eye(3)[None] - nn)
    return B


def assemble(N, i, j, B):
    """Sparse 3N x 3N matrix from pair blocks (symmetric by construction)."""
    a = 3 * i[:, None] + np.arange(3)[None, :]
    b = 3 * j[:, None] + np.arange(3)[None, :]
    rows = np.concatenate([np.repeat(a, 3, 1), np.repeat(b, 3, 1),
                           np.repeat(a, 3, 1), np.repeat(b, 3, 1)]).ravel()
    cols = np.concatenate([np.tile(a, 3), np.tile(b, 3), np.tile(b, 3), np.tile(a, 3)]).ravel()
    Bf = B.reshape(-1, 9)
    vals = np.concatenate([Bf, Bf, -Bf, -Bf]).ravel()
    return sp.csr_matrix((vals, (rows, cols)), shape=(3 * N, 3 * N))


#: the 6 entries (xx, xy, xz, yy, yz, zz) of a symmetric 3x3 block, in the flattened 3x3 order
SYM6 = (0, 1, 2, 4, 5, 8)


@njit(cache=True, nogil=True, fastmath={"contract", "reassoc", "nsz"})
def apply_pairs(i_of, j_of, B6, u, out):
    """out = M u for M = sum_<ij> |ij> B_ij <ij| with symmetric blocks B6 (M, 6) (see SYM6)."""
    out[:] = 0.0
    for k in range(i_of.size):
        i = np.uint64(3 * i_of[k])
        j = np.uint64(3 * j_of[k])
        dx = u[i] - u[j]
        dy = u[i + 1] - u[j + 1]
        dz = u[i + 2] - u[j + 2]
        b = B6[k]
        fx = b[0] * dx + b[1] * dy + b[2] * dz
        fy = b[1] * dx + b[3] * dy + b[4] * dz
        fz = b[2] * dx + b[4] * dy + b[5] * dz
        out[i] += fx
        out[i + 1] += fy
        out[i + 2] += fz
        out[j] -= fx
        out[j + 1] -= fy
        out[j + 2] -= fz


class PairHessian:
    """M = sum_<ij> |ij> B_ij <ij| on n particles, applied from its pairs (module docstring).

    ``i``, ``j``: the pairs' particle (row-block) indices, ``B`` (M, 3, 3) their symmetric
    blocks. ``matvec(u)`` is M u; ``diagonal_blocks()`` the (n, 3, 3) blocks M_kk = sum of the
    B of k's pairs; ``tocsr()`` the assembled sparse matrix (``assemble``, built once, on demand).
    """

    def __init__(self, n, i, j, B):
        i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
        B = np.asarray(B, float)
        if B.shape != (i.size, 3, 3) or j.shape != i.shape:
            raise ValueError(f"B: must have shape (pairs, 3, 3) = ({i.size}, 3, 3) with one i "
                             f"and one j per pair; got {B.shape}, {i.shape}, {j.shape}")
        if i.size and (min(i.min(), j.min()) < 0 or max(i.max(), j.max()) >= n):
            raise ValueError(f"i, j: particle indices must lie in [0, {n}); got "
                             f"[{min(i.min(), j.min())}, {max(i.max(), j.max())}]")
        if not np.array_equal(B, B.transpose(0, 2, 1), equal_nan=True):
            raise ValueError("B: the pair blocks must be symmetric")
        self.n, self.i, self.j, self.B = int(n), i, j, B
        self.B6 = np.ascontiguousarray(self.B.reshape(-1, 9)[:, list(SYM6)])
        self.shape = (3 * self.n, 3 * self.n)
        self._csr = None

    def matvec(self, u):
        u = np.ascontiguousarray(u, dtype=float)
        if u.shape != (3 * self.n,):  # the kernel indexes without bounds checks
            raise ValueError(f"u: must have shape ({3 * self.n},); got {u.shape}")
        out = np.empty(3 * self.n)
        apply_pairs(self.i, self.j, self.B6, u, out)
        return out

    def __matmul__(self, u):
        return self.matvec(u)

    def diagonal_blocks(self):
        # +B on both particles of every pair: the i's, then the j's (np.add.at's order)
        return scatter_pairs(self.n, np.concatenate([self.i, self.j]), np.zeros(0, np.int64),
                             np.concatenate([self.B, self.B]))

    def tocsr(self):
        if self._csr is None:
            self._csr = assemble(self.n, self.i, self.j, self.B)
        return self._csr


#: a particle's diagonal block of M whose smallest eigenvalue is at most this (in k) is floppy
FLOPPY_TOL = 1e-10


def floppy_rattlers(packing, pairs, z_min=4, tol=FLOPPY_TOL, blocks=None):
    """Boolean mask of the particles that the linear response leaves out of M: the rattlers of
    the Z rule (iteratively fewer than ``z_min`` interacting neighbours among the particles not
    yet left out), except those held in tension: a particle with at least one pair in tension
    (f < 0) whose diagonal block M_kk (the sum of the B_kj of its pairs, stress term included)
    is positive definite, smallest eigenvalue > ``tol``, stays in.

    Why: the Z rule leaves a particle with at most 3 neighbours out of M u = Xi, which is exact
    at a force minimum without cohesion: there its pairs carry no force (a particle in
    equilibrium under one to three compressive forces would buckle sideways, so it is not at a
    minimum), and a particle tied by 1 or 2 force-free central springs, or by 3 of independent
    directions, follows any displacement of its neighbours at no cost to first order (3
    coplanar ones would still tie its neighbours together: a case of measure zero that the Z
    rule ignores too). Under
    cohesion a particle with fewer than 4 neighbours can be held in tension: a chain particle
    between two pairs, or one pulled by three coplanar ones, has the tension term -f/r > 0
    across each pair, a positive-definite block, and carries shear stress; leaving it out
    takes its part out of G (tests/test_elasticity.py, against quasistatic shear). Without a pair
    in tension (always at alpha = 0) the rule is the Z rule, also on a state that is not at a
    minimum, where neither rule gives a modulus. A particle kept may belong to a cluster that
    floats free of the network: it adds zero modes to M, which CG handles (Xi has no part
    along them at a force minimum) and the direct solve falls back from (``elasticity``).
    ``blocks``: the pairs' stressed blocks, if already computed.
    """
    N = packing.N
    i, j = pairs.i, pairs.j
    B = pair_blocks(packing, pairs, stressed=True) if blocks is None else blocks
    tension = pair_force(pairs.r, packing.alpha) < 0.0

    def held_in_tension(cand, alive):
        held = alive & tension
        pulled = (np.bincount(i[held], minlength=N) + np.bincount(j[held], minlength=N))[cand] > 0
        stays = np.zeros(cand.size, bool)
        if pulled.any():
            ia, ja, Ba = i[alive], j[alive], B[alive]
            D = scatter_pairs(N, np.concatenate([ia, ja]), np.zeros(0, np.int64),
                              np.concatenate([Ba, Ba]))
            stays[pulled] = np.linalg.eigvalsh(D[cand[pulled]])[:, 0] > tol
        return stays

    return remove_rattlers(N, i, j, z_min, stays=held_in_tension)


def _is_flag(value):
    """True or False as Python, numpy (also 0-d arrays) or the integers 1 and 0 give them."""
    return np.ndim(value) == 0 and (np.asarray(value).dtype.kind == "b" or (
        np.asarray(value).dtype.kind in "iu" and value in (0, 1)))


def hessian_blocks(packing, stressed=True, remove_rattlers=False):
    """(H, pairs, blocks, keep, (i, j)) as ``hessian_parts``, with M as a ``PairHessian`` H
    (not assembled). ``remove_rattlers``: False, True (the Z rule) or "floppy" (module
    docstring)."""
    if not (remove_rattlers == "floppy" if isinstance(remove_rattlers, str)
            else _is_flag(remove_rattlers)):
        raise ValueError(f"remove_rattlers = {remove_rattlers!r}: must be False, True or 'floppy'")
    if not _is_flag(stressed):
        raise ValueError(f"stressed = {stressed!r}: must be True (M) or False (M_un)")
    pairs = pairs_within_cutoff(packing)
    if pairs.r.size and pairs.r.min() == 0.0:
        raise ValueError("positions: two particles coincide (r = 0): the Hessian is undefined")
    keep = np.arange(packing.N)
    sel = np.ones(pairs.r.size, bool)
    B = pair_blocks(packing, pairs, stressed)
    if remove_rattlers:
        if remove_rattlers == "floppy":
            rat = floppy_rattlers(packing, pairs, blocks=B if stressed else None)
        else:
            rat = _contacts(packing, pairs).rattler
        sel = ~(rat[pairs.i] | rat[pairs.j])
        keep = np.flatnonzero(~rat)
    new = -np.ones(packing.N, np.int64)
    new[keep] = np.arange(keep.size)
    i, j = new[pairs.i[sel]], new[pairs.j[sel]]
    from .observables import Pairs
    p = Pairs(pairs.i[sel], pairs.j[sel], pairs.sep[sel], pairs.r[sel])
    B = B[sel]
    return PairHessian(keep.size, i, j, B), p, B, keep, (i, j)


def hessian_parts(packing, stressed=True, remove_rattlers=False):
    """(M, pairs, blocks, keep, (i, j)): ``keep`` the particle indices the matrix rows refer to
    (row block k is particle keep[k]), ``pairs`` and ``blocks`` the pairs kept and their B_ij,
    (i, j) those pairs' row-block indices in M."""
    H, p, B, keep, ij = hessian_blocks(packing, stressed, remove_rattlers)
    return H.tocsr(), p, B, keep, ij


@takes_packing
def hessian(packing, stressed=True, remove_rattlers=False):
    """M (``stressed=True``) or M_un as a scipy.sparse CSR matrix, 3N x 3N (or 3N' x 3N' without
    the rattlers), in k (the mass is 1, so its eigenvalues are omega^2 in 1/tau^2)."""
    return hessian_parts(packing, stressed, remove_rattlers)[0]
