"""The Hessian M of the seed (main text Eq. M) and its unstressed part M_un (Supplemental Eq. Mun).

    M = sum_<ij> |ij> [ s_ij k n_ij n_ij^T - (f_ij / r_ij) (I - n_ij n_ij^T) ] <ij|,

where <ij|u> = u_i - u_j, so the pair block B_ij enters as +B at (i,i) and (j,j) and -B at
(i,j) and (j,i). The sum runs over every pair closer than ell_c (s_ij != 0). ``stressed=False``
drops the tension term. Rattlers (``contacts``) can be removed: their rows and columns and every
pair that involves them are dropped.
"""

import numpy as np
import scipy.sparse as sp

from .forces import pair_force, stiffness_sign
from .observables import contacts as _contacts
from .observables import pairs_within_cutoff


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


def hessian_parts(packing, stressed=True, remove_rattlers=False):
    """(M, pairs, blocks, keep, (i, j)): ``keep`` the particle indices the matrix rows refer to
    (row block k is particle keep[k]), ``pairs`` and ``blocks`` the pairs kept and their B_ij,
    (i, j) those pairs' row-block indices in M."""
    pairs = pairs_within_cutoff(packing)
    if pairs.r.size and pairs.r.min() == 0.0:
        raise ValueError("positions: two particles coincide (r = 0): the Hessian is undefined")
    keep = np.arange(packing.N)
    sel = np.ones(pairs.r.size, bool)
    if remove_rattlers:
        rat = _contacts(packing, pairs).rattler
        sel = ~(rat[pairs.i] | rat[pairs.j])
        keep = np.flatnonzero(~rat)
    new = -np.ones(packing.N, np.int64)
    new[keep] = np.arange(keep.size)
    i, j = new[pairs.i[sel]], new[pairs.j[sel]]
    from .observables import Pairs
    p = Pairs(pairs.i[sel], pairs.j[sel], pairs.sep[sel], pairs.r[sel])
    B = pair_blocks(packing, p, stressed)
    return assemble(keep.size, i, j, B), p, B, keep, (i, j)


def hessian(packing, stressed=True, remove_rattlers=False):
    """M (``stressed=True``) or M_un as a scipy.sparse CSR matrix, 3N x 3N (or 3N' x 3N')."""
    return hessian_parts(packing, stressed, remove_rattlers)[0]
