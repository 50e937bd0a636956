"""The shear modulus G (and bulk modulus K) of a packing in mechanical equilibrium.

``linear_response`` (default), exact for the quasistatic modulus:
    G = (1/V) [ d2U/dgamma2|_affine - Xi^T M^+ Xi ],
with the affine strain derivative of the pair separations dr_ij/dgamma = y_ij e_x (simple shear in
the xy plane, x -> x + gamma y), the pair blocks B_ij of the Hessian (``hessian``),
    d2U/dgamma2|_affine = sum_<ij> (dr_ij)^T B_ij (dr_ij),   Xi_i = sum_j B_ij dr_ij
(the force on i per unit affine strain, with a minus sign), and M^+ the pseudo-inverse of M on
the space orthogonal to its zero modes. Rattlers are removed (rows, columns and their pairs) and
the three translations are removed by pinning one particle: Xi sums to zero, so the pinned
solution solves M u = Xi exactly and Xi^T u is unchanged by translations. One sparse LU solve.
"""

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as spla

from .errors import EngineError
from .hessian import hessian_parts
from .observables import net_forces

PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


@dataclass(frozen=True)
class Modulus:
    """A measured elastic modulus and how well it was measured.

    ``residual``: for linear response ||M u - Xi|| / max(||Xi||, ||(B_ij dr_ij)_pairs||) of the
    non-affine solve (the second norm keeps it meaningful when Xi cancels, as in a crystal); for the
    dynamic methods the quality figure documented in ``dynamic_moduli``. ``info``: any further
    numbers the method measured (e.g. the loss modulus of the oscillatory method).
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


def _solve(M, Xi, scale=None):
    """u with M u = Xi (particle 0 pinned) and ||M u - Xi|| / max(||Xi||, scale).

    ``scale`` is the size of the terms Xi is summed from (||B_ij dr_ij|| over pairs): for a
    centrosymmetric packing Xi cancels to round-off and a residual relative to ||Xi|| alone
    would be a ratio of round-off errors.
    """
    n = M.shape[0] // 3
    if n < 2:
        return np.zeros_like(Xi), 0.0
    free = np.arange(3, 3 * n)  # pin particle 0
    A = M[free][:, free].tocsc()
    b = Xi[free]
    try:
        u_free = spla.splu(A, permc_spec="COLAMD").solve(b)
    except RuntimeError:  # exactly singular: extra zero modes; least squares on them
        u_free = spla.lsqr(A, b, atol=1e-14, btol=1e-14, iter_lim=20 * A.shape[0])[0]
    u = np.zeros_like(Xi)
    u[free] = u_free
    nb = max(np.linalg.norm(Xi), 0.0 if scale is None else scale)
    res = float(np.linalg.norm(M @ u - Xi) / nb) if nb > 0 else 0.0
    return u, res


def elastic_constant(packing, kind="shear", plane="xy", equilibrium_tol=1e-6):
    """(1/V)[affine - Xi^T M^+ Xi] for one deformation; see module docstring."""
    if equilibrium_tol is not None:
        F = net_forces(packing)
        fmax = float(np.sqrt(np.max(np.einsum("ij,ij->i", F, F))))
        if fmax > equilibrium_tol:
            raise ValueError(f"packing: not in mechanical equilibrium (max |F_i| = {fmax:.3g} > "
                             f"equilibrium_tol = {equilibrium_tol:g}); relax it first")
    M, pairs, B, keep, (i, j) = hessian_parts(packing, stressed=True, remove_rattlers=True)
    if pairs.r.size == 0:
        return Modulus(0.0, 0.0, 0.0, "linear_response")
    d = _strain_derivative(pairs.sep, kind, plane)
    Bd = np.einsum("kab,kb->ka", B, d)
    affine = float(np.einsum("ka,ka->", d, Bd))
    Xi = np.zeros((keep.size, 3))
    np.add.at(Xi, i, Bd)
    np.add.at(Xi, j, -Bd)
    Xi = Xi.ravel()
    u, res = _solve(M, Xi, scale=float(np.linalg.norm(Bd)))
    nonaffine = float(Xi @ u)
    V = packing.volume
    if kind == "bulk":
        # r -> (1 + eps) r, V = (1 + eps)^3 V0: K = -V dp/dV = U''(eps) / (9V) + 2p/3
        from .observables import pressure
        value = (affine - nonaffine) / (9.0 * V) + 2.0 * pressure(packing) / 3.0
    else:
        value = (affine - nonaffine) / V
    if not np.isfinite(value):
        raise EngineError("non-finite elastic constant from the Hessian solve")
    return Modulus(float(value), res, affine / V, "linear_response")


def shear_modulus(packing, method="linear_response", *, planes="xy", equilibrium_tol=1e-6,
                  **options):
    """G of a packing. ``method``: "linear_response" (default), "oscillatory", "quasistatic".

    ``planes``: "xy" (simple shear x -> x + gamma y, as the seed) or "all" (mean over xy, xz, yz).
    Options of the dynamic methods are passed on (see ``dynamic_moduli``).
    Returns the modulus as a float; ``shear_modulus_details`` returns the ``Modulus`` record.
    """
    return shear_modulus_details(packing, method, planes=planes, equilibrium_tol=equilibrium_tol,
                                 **options).value


def shear_modulus_details(packing, method="linear_response", *, planes="xy",
                          equilibrium_tol=1e-6, **options):
    if method == "linear_response":
        names = list(PLANES) if planes == "all" else [planes]
        if any(n not in PLANES for n in names):
            raise ValueError(f"planes = {planes!r}: must be one of 'xy', 'xz', 'yz', 'all'")
        ms = [elastic_constant(packing, "shear", n, equilibrium_tol) for n in names]
        return Modulus(float(np.mean([m.value for m in ms])), max(m.residual for m in ms),
                       float(np.mean([m.affine for m in ms])), method)
    if method in ("oscillatory", "quasistatic"):
        from . import dynamic_moduli
        return dynamic_moduli.measure(packing, method, **options)
    raise ValueError(f"method = {method!r}: must be 'linear_response', 'oscillatory' or "
                     "'quasistatic'")


def bulk_modulus(packing, equilibrium_tol=1e-6):
    """K = -V dp/dV from the same machinery (isotropic affine strain plus non-affine relaxation)."""
    return elastic_constant(packing, "bulk", equilibrium_tol=equilibrium_tol).value
