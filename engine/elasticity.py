"""The shear modulus G (and bulk modulus K) of a packing in mechanical equilibrium.

``linear_response`` (default), exact for the quasistatic modulus:
    G = (1/V) [ d2U/dgamma2|_affine - Xi^T M^+ Xi ],
with the affine strain derivative of the pair separations dr_ij/dgamma = y_ij e_x (simple shear in
the xy plane, x -> x + gamma y), the pair blocks B_ij of the Hessian (``hessian``),
    d2U/dgamma2|_affine = sum_<ij> (dr_ij)^T B_ij (dr_ij),   Xi_i = sum_j B_ij dr_ij
(the force on i per unit affine strain, with a minus sign), and M^+ the pseudo-inverse of M on
the space orthogonal to its zero modes. Rattlers are removed (rows, columns and their pairs),
except those held in tension (``hessian.floppy_rattlers``: under cohesion a particle with fewer
than 4 neighbours can carry tension and shear stress), and the three translations are removed
by pinning one particle (a cluster kept that floats free of the network adds zero modes of its
own, which CG handles and the direct solve falls back from): Xi sums to zero, so the pinned
solution solves M u = Xi exactly and Xi^T u is unchanged by translations. One sparse solve per
deformation: SuperLU in symmetric mode up to ``DIRECT_MAX_DOF`` degrees of freedom, block-Jacobi
preconditioned conjugate gradients above, matrix-free on the pair blocks (``cg``), with the
direct solve as fallback (``_solve``); each solution is checked by its residual.

G can be negative, also for a repulsive packing at rest. M is positive semi-definite at a
stable minimum, but G is the Schur complement of the Hessian in positions *and* strain: near a
shear instability (a soft mode of M whose stiffness vanishes at the next plastic event) the
non-affine term Xi^T M^+ Xi exceeds the affine one, and the stress falls with the strain, as it
does before a plastic event in quasistatic shear. The protocol meets such states near
rearrangements (the demo sweep's alpha = 0 runs, near and above jamming). Their G is the
exact quasistatic modulus of the configuration, not a failed solve:
``tests/test_elasticity.py::test_negative_G_near_a_shear_instability_is_the_quasistatic_modulus``
shears them quasistatically and checks that M has no negative mode. Seed means keep them.
"""

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import cg
from .errors import EngineError
from .hessian import PairHessian, hessian_blocks
from .observables import net_forces, scatter_pairs
from .packing import takes_packing

PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


@dataclass(frozen=True)
class Modulus:
    """A measured elastic modulus and how well it was measured.

    ``residual``: for linear response ||M u - Xi|| / max(||Xi||, ||(B_ij dr_ij)_pairs||) of the
    non-affine solve (the second norm keeps it meaningful when Xi cancels, as in a crystal); for the
    dynamic methods the quality figure documented in ``dynamic_moduli``. ``info``: any further
    numbers the method measured (e.g. the loss modulus of the oscillatory method; for linear
    response the solver whose solution was used and CG's iterations, see ``_solve``).
    """
    value: float
    residual: float       # see the class docstring
    affine: float         # (1/V) d2U/dgamma2 at fixed particle positions (affine)
    method: str
    info: dict = field(default_factory=dict, compare=False, repr=False)


def _strain_derivative(sep, kind, plane):
    """dr_ij/depsilon (M, 3) for simple shear in ``plane`` or isotropic compression."""
    d = np.zeros_like(sep)
    if kind == "shear":
        a, b = PLANES[plane]
        d[:, a] = sep[:, b]
    else:  # bulk: r -> (1 + eps) r
        d[:] = sep
    return d


#: Above this many degrees of freedom the non-affine solve uses conjugate gradients first, with
#: the direct solve as fallback. The matrix-free CG beats SuperLU's symmetric-mode LU on jammed
#: packings from N = 250 (4x) to N = 4000 (30x), and the fill of the LU grows fast in 3D;
#: only the smallest systems, where either takes milliseconds, go straight to the direct
#: solve (``python benchmarks/G_solve.py``; docs/benchmarks.md, the G-solve table).
DIRECT_MAX_DOF = 300
# CG runs matrix-free in one Numba kernel (``cg``, ``hessian.PairHessian``), at about 0.2 ms per
# iteration at N = 4000: where it converges on these Hessians it needs 300-1500 iterations, in
# the slowest positive-definite gels of the cohesive decompression near phi = 0.58 about 3500,
# still well under the direct solve. So CG may run to 6000 before the direct solve takes over
# (``benchmarks/G_solve.py``; docs/benchmarks.md, the G-solve table).
CG_MAX_ITER = 6000
# ... and earlier when it is not on course to: every CG_CHECK_EVERY iterations the true residual
# is measured; if its mean geometric decay since the start would not reach CG_RTOL within
# CG_MAX_ITER iterations, CG stops and the direct solve takes over.
CG_CHECK_EVERY = 100
CG_RTOL = 1e-11
#: A solution is accepted when ||M u - Xi|| / max(||Xi||, scale) is below this.
RESIDUAL_TOL = 1e-8


def _residual(M, u, Xi, nb):
    return float(np.linalg.norm(M @ u - Xi) / nb) if nb > 0 else 0.0


def _solve_cg(H, Xi, stats=None):
    """Block-Jacobi preconditioned CG (``cg.solve``, matrix-free on the PairHessian H) on the
    full (singular, consistent) M u = Xi.

    Xi is orthogonal to the translations, so CG stays in the range of M; the translation part
    of u is irrelevant (Xi^T u and M u do not see it). The error of Xi^T u is ||u - u*||_M^2,
    quadratic in the CG error. CG gives up (returns None) after CG_MAX_ITER iterations, as
    soon as its residual's decay shows it will not get there (CG_CHECK_EVERY): past that the
    direct solve that ``_solve`` falls back to is the better route. ``stats`` (a dict,
    optional) receives ``iterations``, ``stopped`` (``cg.STOPPED``: "converged", "off course",
    "max_iter", "breakdown" or "non-finite") and ``negative_curvature`` (CG met a direction
    p with p^T M p < 0: M is not positive definite, the packing not at a minimum).
    """
    if not isinstance(H, PairHessian):
        raise TypeError(f"H: CG needs a hessian.PairHessian, got {type(H).__name__}")
    b = Xi.reshape(-1, 3)
    b = (b - b.mean(axis=0)).ravel()
    stats = {} if stats is None else stats
    u, k, stopped, negative = cg.solve(H, b, CG_RTOL, CG_MAX_ITER, CG_CHECK_EVERY)
    if stopped == "converged" and not np.all(np.isfinite(u)):
        stopped = "non-finite"
    stats.update(iterations=k, stopped=stopped, negative_curvature=negative)
    return u if stopped == "converged" else None


def _particle_order(M):
    """A fill-reducing order of the particles of the 3n x 3n matrix M: METIS's multilevel nested
    dissection (``pymetis``) of the graph whose edges are the nonzero 3x3 blocks off the diagonal.

    Ordered by particles, each particle's three rows stay together (dense 3x3 blocks, which
    SuperLU's supernodes use). On the Hessians of the seed's protocol at N = 4000 its LU takes
    0.4-0.55 of the time it takes in SuperLU's own minimum degree order of M + M^T
    (``benchmarks/G_solve.py``; docs/benchmarks.md, the G-solve table).
    """
    import pymetis
    n = M.shape[0] // 3
    C = M.tocoo()
    a, b = C.row // 3, C.col // 3
    off = a != b
    G = sp.csr_matrix((np.ones(int(off.sum())), (a[off], b[off])), shape=(n, n))
    G = (G + G.T).tocsr()  # symmetric pattern, as METIS needs, whatever M's round-off
    perm, _ = pymetis.nested_dissection(pymetis.CSRAdjacency(G.indptr, G.indices))
    return np.asarray(perm, dtype=np.int64)


def _solve_direct(H, Xi, symmetric=True):
    """Sparse LU of M (H assembled) with particle 0 pinned (removes the translations; exact since Xi sums to 0).

    ``symmetric``: the particles in nested-dissection order (``_particle_order``) and diagonal
    pivots (SuperLU's symmetric mode, a Cholesky-like factorisation, 3-6x faster than COLAMD
    with partial pivoting here); otherwise COLAMD with partial pivoting (for indefinite M).
    Exactly singular: least squares.
    """
    M = H.tocsr() if isinstance(H, PairHessian) else sp.csr_matrix(H)
    n = M.shape[0] // 3
    if symmetric:
        p = _particle_order(M)
        free = (3 * p[p != 0][:, None] + np.arange(3)).ravel()  # particle 0 pinned
    else:
        free = np.arange(3, 3 * n)
    A = M[free][:, free].tocsc()
    b = Xi[free]
    try:
        if symmetric:
            lu = spla.splu(A, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                           options=dict(SymmetricMode=True))
        else:
            lu = spla.splu(A, permc_spec="COLAMD")
        u_free = lu.solve(b)
    except RuntimeError:  # exactly singular: extra zero modes; least squares on them
        u_free = spla.lsqr(A, b, atol=1e-14, btol=1e-14, iter_lim=20 * A.shape[0])[0]
    u = np.zeros_like(Xi)
    u[free] = u_free
    return u


SOLVERS = ("auto", "cg", "direct")  # of the linear response (``_solve``)


def _solve(M, Xi, scale=None, solver="auto", stats=None):
    """u with M u = Xi and the residual ||M u - Xi|| / max(||Xi||, scale).

    M is a ``hessian.PairHessian`` (the direct solves alone also take a sparse matrix).

    ``scale`` is the size of the terms Xi is summed from (||B_ij dr_ij|| over pairs): for a
    centrosymmetric packing Xi cancels to round-off and a residual relative to ||Xi|| alone
    would be a ratio of round-off errors. ``solver``: "auto" (CG above ``DIRECT_MAX_DOF``
    degrees of freedom, else direct), "cg" or "direct". Every solution is checked: one whose
    residual exceeds ``RESIDUAL_TOL`` is replaced by the next method (CG -> symmetric LU ->
    pivoting LU); the residual of the best one is returned. ``stats`` (a dict, optional)
    receives ``solver``, the method whose solution is returned ("cg", "direct" or
    "direct_pivoting"), and, where CG ran, ``cg_iterations`` and ``cg_stopped``.
    """
    stats = {} if stats is None else stats
    n = M.shape[0] // 3
    if n < 2:
        stats["solver"] = "none"
        return np.zeros_like(Xi), 0.0
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r}: must be 'auto', 'cg' or 'direct'")
    nb = max(np.linalg.norm(Xi), 0.0 if scale is None else scale)
    if solver == "auto":
        solver = "cg" if M.shape[0] > DIRECT_MAX_DOF else "direct"
    cg_stats = {}
    attempts = ([("cg", lambda: _solve_cg(M, Xi, cg_stats))] if solver == "cg" else []) + [
        ("direct", lambda: _solve_direct(M, Xi, True)),
        ("direct_pivoting", lambda: _solve_direct(M, Xi, False))]
    best = None
    for name, attempt in attempts:
        u = attempt()
        if u is None or not np.all(np.isfinite(u)):
            continue
        res = _residual(M, u, Xi, nb)
        if best is None or res < best[1]:
            best = (u, res)
            stats["solver"] = name
        if res < RESIDUAL_TOL:
            break
    if cg_stats:
        stats.update(cg_iterations=cg_stats["iterations"], cg_stopped=cg_stats["stopped"],
                     cg_negative_curvature=cg_stats["negative_curvature"])
    if best is None:
        raise EngineError("non-affine solve failed: no finite solution of M u = Xi")
    return best


def _check_equilibrium(packing, equilibrium_tol):
    if equilibrium_tol is not None:
        F = net_forces(packing)
        fmax = float(np.sqrt(np.max(np.einsum("ij,ij->i", F, F))))
        if fmax > equilibrium_tol:
            raise ValueError(f"packing: not in mechanical equilibrium (max |F_i| = {fmax:.3g} > "
                             f"equilibrium_tol = {equilibrium_tol:g}); relax it first")


def _affine_forces(B, d, n, i, j):
    """Bd = B_ij d_ij per pair and the affine force field Xi (3n,) it sums to on particles i, j."""
    Bd = np.einsum("kab,kb->ka", B, d)
    return Bd, scatter_pairs(n, i, j, Bd).ravel()


def elastic_constants(packing, deformations, equilibrium_tol=1e-6, solver="auto"):
    """(1/V)[affine - Xi^T M^+ Xi] for each (kind, plane) in ``deformations``, one Hessian."""
    _check_equilibrium(packing, equilibrium_tol)
    M, pairs, B, keep, (i, j) = hessian_blocks(packing, stressed=True, remove_rattlers="floppy")
    if pairs.r.size == 0:
        return [Modulus(0.0, 0.0, 0.0, "linear_response") for _ in deformations]
    V = packing.volume
    out = []
    for kind, plane in deformations:
        d = _strain_derivative(pairs.sep, kind, plane)
        Bd, Xi = _affine_forces(B, d, keep.size, i, j)
        affine = float(np.einsum("ka,ka->", d, Bd))
        info = {}
        u, res = _solve(M, Xi, scale=float(np.linalg.norm(Bd)), solver=solver, stats=info)
        nonaffine = float(Xi @ u)
        if kind == "bulk":
            # r -> (1 + eps) r, V = (1 + eps)^3 V0: K = -V dp/dV = U''(eps) / (9V) + 2p/3
            from .observables import pressure
            value = (affine - nonaffine) / (9.0 * V) + 2.0 * pressure(packing) / 3.0
            aff = affine / (9.0 * V) + 2.0 * pressure(packing) / 3.0
        else:
            value = (affine - nonaffine) / V
            aff = affine / V
        if not np.isfinite(value):
            raise EngineError("non-finite elastic constant from the Hessian solve")
        out.append(Modulus(float(value), res, float(aff), "linear_response", info))
    return out


def elastic_constant(packing, kind="shear", plane="xy", equilibrium_tol=1e-6, solver="auto"):
    """(1/V)[affine - Xi^T M^+ Xi] for one deformation; see module docstring."""
    return elastic_constants(packing, [(kind, plane)], equilibrium_tol, solver)[0]


@takes_packing
def shear_modulus(packing, method="linear_response", *, planes="xy", equilibrium_tol=1e-6,
                  **options):
    """G of a packing in E = k/ell_c. ``method``: "linear_response" (default), "oscillatory",
    "quasistatic".

    ``planes``: "xy" (simple shear x -> x + gamma y, as the seed), "xz" (x -> x + gamma z),
    "yz" (y -> y + gamma z), or "all" (the mean over the three). The dynamic methods shear the
    xy plane of the Lees–Edwards box; for the others they measure the packing with its axes
    relabelled so that the plane becomes xy (``axes_to_xy``; a symmetry of the cubic box, so
    the packing's strain must be 0). Options of the dynamic methods are passed on (see
    ``dynamic_moduli.measure``; an unknown one is a ValueError); the linear response takes
    none (ValueError). ValueError, for every method, if the packing's max |F_i| exceeds
    ``equilibrium_tol`` (None: no check).
    Returns the modulus as a float; ``shear_modulus_details`` returns the ``Modulus`` record.
    """
    return shear_modulus_details(packing, method, planes=planes, equilibrium_tol=equilibrium_tol,
                                 **options).value


@takes_packing
def shear_modulus_details(packing, method="linear_response", *, planes="xy",
                          equilibrium_tol=1e-6, solver="auto", **options):
    """The ``Modulus`` record of ``shear_modulus`` (value, residual, affine part, method, info).

    ``solver`` (linear response): "auto", "cg" or "direct" (see ``_solve``).
    """
    if method not in ("linear_response", "oscillatory", "quasistatic"):
        raise ValueError(f"method = {method!r}: must be 'linear_response', 'oscillatory' or "
                         "'quasistatic'")
    if not (isinstance(planes, str) and (planes == "all" or planes in PLANES)):
        raise ValueError(f"planes = {planes!r}: must be one of 'xy', 'xz', 'yz', 'all'")
    names = list(PLANES) if planes == "all" else [planes]
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r}: must be one of {', '.join(map(repr, SOLVERS))}")
    if method == "linear_response":
        if options:
            raise ValueError(f"{', '.join(sorted(options))}: not an option of the linear-response "
                             "method (only 'solver'; the others belong to 'oscillatory' and "
                             "'quasistatic')")
        ms = elastic_constants(packing, [("shear", n) for n in names], equilibrium_tol, solver)
    else:
        from . import dynamic_moduli
        dynamic_moduli.check_options(options)
        if names != ["xy"] and packing.strain != 0.0:
            raise ValueError(f"planes = {planes!r}: the {method} method shears a plane other than "
                             f"xy by relabelling the axes, which needs strain 0 (the packing "
                             f"has strain {packing.strain:g})")
        _check_equilibrium(packing, equilibrium_tol)
        ms = [dynamic_moduli.measure(axes_to_xy(packing, n), method, **options) for n in names]
    return Modulus(float(np.mean([m.value for m in ms])), max(m.residual for m in ms),
                   float(np.mean([m.affine for m in ms])), method,
                   ms[0].info if len(ms) == 1 else {"planes": [m.info for m in ms]})


def axes_to_xy(packing, plane):
    """``packing`` with its axes relabelled so that the shear ``plane`` of PLANES (a -> a +
    gamma b) becomes xy (x -> x + gamma y): new axes (a, b, the third). Unstrained packings
    only; "xy" returns the packing itself."""
    a, b = PLANES[plane]
    if (a, b) == (0, 1):
        return packing
    order = [a, b, 3 - a - b]
    v = packing.velocities
    return packing.with_(positions=packing.positions[:, order],
                         velocities=None if v is None else v[:, order])


@takes_packing
def bulk_modulus(packing, equilibrium_tol=1e-6, solver="auto"):
    """K = -V dp/dV in E = k/ell_c, from the same machinery (isotropic affine strain plus
    non-affine relaxation); the same equilibrium check as ``shear_modulus``."""
    return elastic_constant(packing, "bulk", equilibrium_tol=equilibrium_tol, solver=solver).value
