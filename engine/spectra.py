"""Vibrational density of states D(omega) from the Hessian M and the unstressed M_un (seed Suppl.).

The eigenvalues lambda_n of M (seed Eq. M) and of M_un (seed Eq. Mun, the stress term dropped)
give the frequencies omega_n = sqrt(lambda_n / m) (m = 1). Each spectrum is histogrammed on
``bins`` log-spaced bins between ``omega_min`` and ``omega_max`` and normalised so that
int D(omega) d omega = 1 (the seed's normalisation):

    D(omega_c) = n_c / (n_modes * (omega_upper_c - omega_lower_c)),

where n_modes counts every vibrational mode of that matrix: eigenvalues with
lambda > zero_tol * max|lambda|. Zero modes (|lambda| <= zero_tol * max|lambda|: the three
translations, and any floppy modes) are excluded and counted; unstable modes
(lambda < -zero_tol * max|lambda|, imaginary omega) are excluded and counted in
``n_negative_*``. Modes outside [omega_min, omega_max] stay in n_modes (so the integral over the
bins is then < 1) and are counted in ``n_outside_*``.

The defaults omega_min = 1e-4, omega_max = 10 are fixed (not taken from the data) so that the
spectra of different states share their ``omega`` coordinate and concatenate in a run dataset;
the largest frequency of a monodisperse packing with k = 1 is below ~5.

The area (seed Supplemental, "Vibrational density of states"):

    S = int d(ln omega) [D_M(omega) - D_Mun(omega)] = sum_c [D_M - D_Mun](omega_c) Delta(ln omega),

with the natural logarithm (divide by ln 10 for log10) and the sign of the seed, D_M minus
D_Mun: an excess of low-frequency modes in M gives S > 0. Since D is a density per d omega, S
has the units of 1/omega (tau). ``S_modes`` is the same integral without binning,
mean_n(1/omega_n)|_M - mean_n(1/omega_n)|_Mun over the modes in range; it is the limit of S for
fine bins.

Cost: two dense symmetric eigenvalue problems of size 3N' (N' = N minus rattlers when they are
removed), O((3N')^3) time and 8 (3N')^2 bytes each (one at a time). Measured on this machine
class (one thread): N = 256 0.08 s, N = 1000 4 s; N = 4000 ~4-5 min by the n^3 scaling (not
measured) and 1.2 GB per matrix.
"""

import numpy as np
import scipy.linalg as sla
import xarray as xr

from .hessian import hessian
from .packing import takes_packing

DEFAULT_OMEGA_MIN = 1e-4
DEFAULT_OMEGA_MAX = 10.0
ZERO_TOL = 1e-10


def eigenvalues(packing, stressed=True, remove_rattlers=True):
    """All eigenvalues of M (``stressed``) or M_un, ascending, by a dense symmetric solver."""
    M = hessian(packing, stressed=stressed, remove_rattlers=remove_rattlers)
    A = M.toarray()
    del M
    return sla.eigh(A, eigvals_only=True, overwrite_a=True, check_finite=False)


def classify(lam, zero_tol=ZERO_TOL):
    """(omega of the vibrational modes, n_zero, n_negative) of an eigenvalue array."""
    lam = np.asarray(lam, float)
    if lam.size == 0:
        return np.zeros(0), 0, 0
    tol = zero_tol * float(np.max(np.abs(lam)))
    pos = lam > tol
    neg = lam < -tol
    return np.sqrt(lam[pos]), int(lam.size - pos.sum() - neg.sum()), int(neg.sum())


def edges(bins, omega_min=None, omega_max=None):
    lo = DEFAULT_OMEGA_MIN if omega_min is None else float(omega_min)
    hi = DEFAULT_OMEGA_MAX if omega_max is None else float(omega_max)
    if isinstance(bins, bool) or not (isinstance(bins, (int, np.integer)) and bins >= 1):
        raise ValueError(f"bins = {bins!r}: must be an integer >= 1")
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"omega_min = {omega_min!r}, omega_max = {omega_max!r}: need "
                         "0 < omega_min < omega_max, both finite")
    return np.geomspace(lo, hi, bins + 1)


def density(omega, e):
    """Histogram D on edges ``e`` normalised by the number of modes: int D d omega = 1 in range."""
    counts, _ = np.histogram(omega, bins=e)
    n = max(omega.size, 1)
    return counts / (n * np.diff(e)), int(omega.size - counts.sum())


def _inv_mean(omega, e):
    inside = omega[(omega >= e[0]) & (omega <= e[-1])]
    return float(np.sum(1.0 / inside) / omega.size) if omega.size else 0.0


def from_eigenvalues(lam_M, lam_Mun, bins=60, omega_min=None, omega_max=None,
                     zero_tol=ZERO_TOL):
    """The vDOS dataset of two eigenvalue spectra (the work of ``vdos`` after the eigensolves)."""
    e = edges(bins, omega_min, omega_max)
    if not (np.ndim(zero_tol) == 0 and np.asarray(zero_tol).dtype.kind in "iuf"
            and 0.0 <= float(zero_tol) < 1.0):
        raise ValueError(f"zero_tol = {zero_tol!r}: must be a number in [0, 1) (relative to "
                         "max |lambda|)")
    centres = np.sqrt(e[:-1] * e[1:])
    dlog = np.diff(np.log(e))
    ds = xr.Dataset(coords={
        "omega": ("omega", centres, {"units": "tau^-1",
                                     "long_name": "angular frequency (geometric bin centre)"}),
        "omega_lower": ("omega", e[:-1], {"units": "tau^-1", "long_name": "lower bin edge"}),
        "omega_upper": ("omega", e[1:], {"units": "tau^-1", "long_name": "upper bin edge"}),
        "omega_edges": ("omega_edge", e, {"units": "tau^-1", "long_name": "bin edges"}),
    })
    D, S_modes = {}, {}
    for name, lam, label in (("M", lam_M, "Hessian M"), ("Mun", lam_Mun, "unstressed Hessian M_un")):
        w, nz, nneg = classify(lam, zero_tol)
        D[name], nout = density(w, e)
        S_modes[name] = _inv_mean(w, e)
        ds[f"D_{name}"] = ("omega", D[name], {
            "units": "tau", "long_name": f"vibrational density of states of the {label}"})
        ds[f"n_modes_{name}"] = ((), w.size, {
            "units": "1", "long_name": f"vibrational modes of the {label} (normalisation)"})
        ds[f"n_zero_{name}"] = ((), nz, {
            "units": "1", "long_name": f"zero modes of the {label} (excluded)"})
        ds[f"n_negative_{name}"] = ((), nneg, {
            "units": "1", "long_name": f"negative eigenvalues of the {label} (excluded)"})
        ds[f"n_outside_{name}"] = ((), nout, {
            "units": "1", "long_name": f"modes of the {label} outside the omega range"})
    ds["S"] = ((), float(np.sum((D["M"] - D["Mun"]) * dlog)), {
        "units": "tau", "long_name": "area S = int d(ln omega) (D_M - D_Mun)"})
    ds["S_modes"] = ((), S_modes["M"] - S_modes["Mun"], {
        "units": "tau", "long_name": "S without binning: mean(1/omega)_M - mean(1/omega)_Mun"})
    ds.attrs.update(vdos_log_base="e", vdos_zero_tol=zero_tol,
                    vdos_normalisation="int D d omega = 1 over all vibrational modes")
    return ds


@takes_packing
def vdos(packing, bins=60, omega_min=None, omega_max=None, remove_rattlers=True,
         zero_tol=ZERO_TOL, equilibrium_tol=1e-6):
    """D_M, D_Mun and the area S of ``packing`` as an xarray.Dataset (module docstring).

    Dimension ``omega`` (log-spaced bin centres, 1/tau) with the bin edges as coordinates
    ``omega_lower``/``omega_upper`` (and ``omega_edges`` on ``omega_edge``); scalars ``S``,
    ``S_modes`` and the mode counts. Rattlers are removed by default (their rows would add zero
    modes and, under compression, negative eigenvalues of the stress term): the Z rule's
    (``remove_rattlers=True``), which under cohesion also removes particles held by pairs in
    tension and their modes; ``"floppy"`` keeps those, the same set from M and M_un, as the
    linear-response G does (``hessian.floppy_rattlers``). The protocol takes the Z rule, the
    seed's rattlers. A particle hung from the network by one pair is in force balance only at
    f = 0, so in a relaxed state its |f| is about the force tolerance; kept, it has two
    transverse modes at omega^2 = |f|/r in M and zero modes in M_un. Each adds about
    1/(omega n_modes) to S_modes (module docstring): about 1.3 at |f| = 1e-6, r = 1 and
    N = 256 (n_modes = 3 N - 3). The spectrum is of
    vibrations about a minimum, so, as for the moduli (``engine.elasticity``), a packing whose
    max |F_i| exceeds ``equilibrium_tol`` raises ValueError (None: no check; the protocol
    measures each state as it is).
    """
    from .elasticity import _check_equilibrium
    _check_equilibrium(packing, equilibrium_tol)
    lam_M = eigenvalues(packing, True, remove_rattlers)
    lam_Mun = eigenvalues(packing, False, remove_rattlers)
    ds = from_eigenvalues(lam_M, lam_Mun, bins, omega_min, omega_max, zero_tol)
    ds.attrs["vdos_remove_rattlers"] = str(remove_rattlers)
    return ds
