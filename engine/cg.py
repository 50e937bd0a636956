"""Block-Jacobi preconditioned conjugate gradients on a ``hessian.PairHessian``, in one kernel.

Solves M u = b for the stressed Hessian M of a packing (``elasticity``'s non-affine solve) with
the textbook preconditioned CG recursion (Saad, *Iterative Methods for Sparse Linear Systems*,
Alg. 9.1), the preconditioner the inverse 3x3 diagonal blocks of M. The matrix is applied from
its pair blocks (``hessian.apply_pairs``) and the whole iteration runs in one Numba call: at N =
4000 an iteration costs a fraction of what scipy's ``cg`` on the assembled matrix costs, whose
sparse product streams 36 numbers per pair and whose Python loop and preconditioner add more
(``benchmarks/G_solve.py``; docs/benchmarks.md, the G-solve table under "Where the time goes").

The kernel stops with one of:
- CONVERGED: the recursive residual ||r_k|| <= rtol ||b||;
- OFF_COURSE: every ``check_every`` iterations the true residual ||b - M u_k|| / ||b|| is
  measured; if its mean geometric decay since the start would not reach rtol within ``maxiter``
  iterations, CG stops (the caller then takes a direct solve). Once a direction of negative
  curvature has been met (below), also if its decay over the last ``RECENT_CHECKS`` checks
  would not: on an indefinite M the residual can stall for good after a fast start, which the
  mean rate notices only late (the decompression gels of the seed's protocol stalled near
  1e-3 from a few hundred iterations on and ran to 1700-2000 before the mean rule stopped
  them), while a positive-definite M keeps the mean rule, robust to a slow interval;
- MAX_ITER: ``maxiter`` iterations;
- BREAKDOWN: a search direction p with p^T M p = 0, where the recursion cannot go on;
- NON_FINITE: a NaN or infinity in the recursion.

A direction of negative curvature, p^T M p < 0, does not stop CG: M is then not positive
definite (a packing that is not at a minimum, or a cohesive one with a few tensile
instabilities), CG loses its energy-norm optimality, but the recursion is still the Lanczos
process on M and often converges to M^-1 b all the same (seen in the cohesive packings of the
seed's protocol, where stopping there sent solves to the direct solver for nothing). The caller
learns that it happened (``negative_curvature``) and checks the solution by its residual.
"""

import numpy as np
from numba import njit

from .hessian import apply_pairs

CONVERGED, OFF_COURSE, MAX_ITER, BREAKDOWN, NON_FINITE = range(5)
RECENT_CHECKS = 5  # the recent decay of the off-course rule after negative curvature
STOPPED = {CONVERGED: "converged", OFF_COURSE: "off course", MAX_ITER: "max_iter",
           BREAKDOWN: "breakdown", NON_FINITE: "non-finite"}

_FAST = {"contract", "reassoc", "nsz"}   # no 'nnan'/'ninf': the finiteness checks must stay


@njit(cache=True, inline="always")
def _finite(s):
    # not np.isfinite, which LLVM folded to true for this kernel's NaN reductions (caught by
    # tests/test_elasticity.py::test_cg_never_labels_a_non_finite_solution_converged); an
    # ordered comparison is false for NaN under these flags
    return abs(s) < np.inf


@njit(cache=True, nogil=True, fastmath=_FAST)
def _precondition(D9, r, z):
    """z = D^-1 r blockwise (D9: the (n, 9) inverse diagonal blocks); returns r^T z."""
    rz = 0.0
    for k in range(D9.shape[0]):
        d = D9[k]
        r0 = r[3 * k]
        r1 = r[3 * k + 1]
        r2 = r[3 * k + 2]
        z0 = d[0] * r0 + d[1] * r1 + d[2] * r2
        z1 = d[3] * r0 + d[4] * r1 + d[5] * r2
        z2 = d[6] * r0 + d[7] * r1 + d[8] * r2
        z[3 * k] = z0
        z[3 * k + 1] = z1
        z[3 * k + 2] = z2
        rz += z0 * r0 + z1 * r1 + z2 * r2
    return rz


@njit(cache=True, nogil=True, fastmath=_FAST)
def _pcg(i_of, j_of, B6, D9, b, x, rtol, maxiter, check_every):
    """Preconditioned CG from x = 0 (x is overwritten); returns (iterations, status, whether a
    direction of negative curvature was met)."""
    n = b.size
    nb = np.sqrt(np.dot(b, b))
    x[:] = 0.0
    negative = False
    if nb == 0.0:
        return 0, CONVERGED, negative
    r = b.copy()
    z = np.empty(n)
    q = np.empty(n)
    rz = _precondition(D9, r, z)
    p = z.copy()
    log_rtol = np.log(rtol)
    past = np.ones(maxiter // check_every + 1)  # the true residual at each check
    for k in range(1, maxiter + 1):
        apply_pairs(i_of, j_of, B6, p, q)
        pq = 0.0
        for a in range(n):
            pq += p[a] * q[a]
        if not _finite(pq):
            return k, NON_FINITE, negative
        if pq == 0.0:
            return k, BREAKDOWN, negative
        negative |= pq < 0.0
        step = rz / pq
        rr = 0.0
        for a in range(n):
            x[a] += step * p[a]
            r[a] -= step * q[a]
            rr += r[a] * r[a]
        if not _finite(rr):
            return k, NON_FINITE, negative
        if np.sqrt(rr) <= rtol * nb:
            return k, CONVERGED, negative
        if k % check_every == 0:
            apply_pairs(i_of, j_of, B6, x, q)
            tr = 0.0
            for a in range(n):
                tr += (b[a] - q[a]) ** 2
            rel = np.sqrt(tr) / nb
            # iterations to rtol at the mean decay rate so far (robust to a slow interval)
            if rel > rtol and not (rel < 1.0 and k * log_rtol / np.log(rel) <= maxiter):
                return k, OFF_COURSE, negative
            c = k // check_every
            past[c] = rel
            if negative and rel > rtol and c > RECENT_CHECKS:
                # ... and, M indefinite, at the decay rate of the last RECENT_CHECKS checks
                decay = np.log(rel / past[c - RECENT_CHECKS]) / (RECENT_CHECKS * check_every)
                if not (decay < 0.0 and k + np.log(rtol / rel) / decay <= maxiter):
                    return k, OFF_COURSE, negative
        rz_new = _precondition(D9, r, z)
        beta = rz_new / rz
        rz = rz_new
        for a in range(n):
            p[a] = z[a] + beta * p[a]
    return maxiter, MAX_ITER, negative


def block_jacobi(H):
    """The inverse 3x3 diagonal blocks of H as (n, 9); scalar Jacobi where a block is singular
    (a zero diagonal entry is left at 1)."""
    D = H.diagonal_blocks()
    try:
        Dinv = np.linalg.inv(D)
    except np.linalg.LinAlgError:
        d = np.einsum("kaa->ka", D)
        Dinv = np.zeros_like(D)
        idx = np.arange(3)
        Dinv[:, idx, idx] = np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), 1.0)
    return np.ascontiguousarray(Dinv.reshape(-1, 9))


def solve(H, b, rtol, maxiter, check_every):
    """u with H u = b by block-Jacobi PCG (module docstring): (u, iterations, stopped,
    negative_curvature), where ``stopped`` is one of the names in ``STOPPED``. u is returned
    whatever the stop."""
    b = np.ascontiguousarray(b, dtype=float)
    if b.shape != (3 * H.n,):
        raise ValueError(f"b: must have shape ({3 * H.n},); got {b.shape}")
    if not (0.0 < rtol < 1.0) or maxiter < 1 or check_every < 1:
        raise ValueError(f"rtol = {rtol}, maxiter = {maxiter}, check_every = {check_every}: "
                         "need 0 < rtol < 1, maxiter >= 1, check_every >= 1")
    x = np.empty_like(b)
    k, status, negative = _pcg(H.i, H.j, H.B6, block_jacobi(H), b, x, float(rtol),
                               int(maxiter), int(check_every))
    return x, int(k), STOPPED[status], bool(negative)
