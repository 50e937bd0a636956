"""The pair distribution function g(r) (seed Supplemental, "Pair distribution function").

    g(r_c) = n_c / [ (N (N - 1) / 2) (4 pi / 3) (r_upper^3 - r_lower^3) / V ],

with n_c the number of pairs i < j whose minimum-image distance (Lees–Edwards, ``box``) falls in
bin c of ``bins`` equal bins on [0, r_max). The denominator is the expected count of an ideal gas
of N points in the same box, so g -> 1 for an ideal gas and at large r. The minimum image is
unique only for r < L/2 (the shortest lattice vector of the sheared box is >= L), so
r_max >= L/2 raises ValueError; the default r_max (None) is R_MAX_DEFAULT = 3, or in a box with
L/2 <= 3 the largest float below L/2.

Pairs are found with the cell list (``neighbours.build``) when L > 3 r_max and by checking every
pair otherwise (O(N^2), used for small boxes). The attributes give the boundaries of the
force-law regimes (seed Fig. 2): repulsive r < 1 - 2 alpha, stabilising attractive
1 - 2 alpha <= r < 1 - alpha, locally destabilising 1 - alpha <= r < 1, no force beyond ell_c = 1.
"""

import numpy as np
import xarray as xr
from numba import njit

from . import neighbours
from .box import le_offset, min_image
from .packing import takes_packing


@njit(cache=True)
def _histogram_all(x, L, gamma, r_max, bins, counts):
    off = le_offset(L, gamma)
    h = r_max / bins
    rm2 = r_max * r_max
    for i in range(x.shape[0]):
        for j in range(i + 1, x.shape[0]):
            dx, dy, dz = min_image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], L, off)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < rm2:
                c = min(int(np.sqrt(r2) / h), bins - 1)
                counts[c] += 1


@njit(cache=True)
def _histogram_list(x, start, nbr, L, gamma, r_max, bins, counts):
    off = le_offset(L, gamma)
    h = r_max / bins
    rm2 = r_max * r_max
    for i in range(x.shape[0]):
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            dx, dy, dz = min_image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], L, off)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < rm2:
                c = min(int(np.sqrt(r2) / h), bins - 1)
                counts[c] += 1


def pair_counts(packing, bins, r_max, method="auto"):
    """Pair counts per bin on [0, r_max); ``method`` "auto", "cells" or "all" (every pair)."""
    counts = np.zeros(bins, np.int64)
    x, L, g = packing.positions, packing.L, packing.strain
    use_cells = L > 3.0 * r_max if method == "auto" else method == "cells"
    if use_cells:
        start, nbr = neighbours.build(x, L, g, r_max)
        _histogram_list(x, start, nbr, L, g, r_max, bins, counts)
    else:
        _histogram_all(x, L, g, r_max, bins, counts)
    return counts


R_MAX_DEFAULT = 3.0


@takes_packing
def pair_distribution(packing, bins=300, r_max=None, method="auto"):
    """g(r) of ``packing`` as an xarray.Dataset with dimension ``r`` (module docstring; r_max
    None: R_MAX_DEFAULT, capped below L/2)."""
    if r_max is None:
        r_max = min(R_MAX_DEFAULT, float(np.nextafter(packing.L / 2, 0.0)))
    if method not in ("auto", "cells", "all"):
        raise ValueError(f"method = {method!r}: must be 'auto', 'cells' or 'all'")
    if isinstance(bins, bool) or not (isinstance(bins, (int, np.integer)) and bins >= 1):
        raise ValueError(f"bins = {bins!r}: must be an integer >= 1")
    if not (np.isfinite(r_max) and r_max > 0):
        raise ValueError(f"r_max = {r_max!r}: must be a finite number > 0")
    if not r_max < packing.L / 2:
        raise ValueError(f"r_max = {r_max}: must be < L/2 = {packing.L / 2:.6g} for a unique "
                         "minimum image (use a larger N or a smaller r_max)")
    counts = pair_counts(packing, int(bins), float(r_max), method)
    e = np.linspace(0.0, r_max, bins + 1)
    N, V = packing.N, packing.volume
    ideal = 0.5 * N * (N - 1) * (4.0 * np.pi / 3.0) * np.diff(e**3) / V
    a = packing.alpha
    ds = xr.Dataset(
        {"gr": ("r", counts / ideal, {"units": "1", "long_name": "pair distribution function g(r)"}),
         "gr_counts": ("r", counts, {"units": "1", "long_name": "pairs i < j per bin"})},
        coords={"r": ("r", 0.5 * (e[:-1] + e[1:]), {"units": "ell_c", "long_name": "pair distance (bin centre)"}),
                "r_lower": ("r", e[:-1], {"units": "ell_c", "long_name": "lower bin edge"}),
                "r_upper": ("r", e[1:], {"units": "ell_c", "long_name": "upper bin edge"})})
    ds.attrs.update(r_repulsive=1.0 - 2.0 * a, r_stabilising=1.0 - a, r_cutoff=1.0,
                    gr_normalisation="ideal gas of N points in the box: g -> 1")
    return ds
