"""Bond-orientational order: Steinhardt's global Q_l (Steinhardt, Nelson & Ronchetti, PRB 28, 784
(1983)), a diagnostic of crystallisation that the seed does not use.

    Q_l = sqrt( 4 pi / (2 l + 1)  sum_{m=-l..l} |<Y_lm(r_ij / r_ij)>|^2 ),

the average over the bonds of every particle to its ``k`` nearest neighbours (minimum image).
A bond's Y_lm changes by (-1)^l when it is reversed, so for the even l taken here it does not
matter that a pair counted from both ends enters twice (for odd l such pairs cancel).
Reference values with the 12 nearest neighbours: FCC Q_6 = 0.5745, Q_4 = 0.1909; with the 6
of a simple cubic lattice Q_6 = 0.3536, Q_4 = 0.7638 (tests/test_order.py checks them against
``lattice_packing``). A disordered packing has Q_6 of a few hundredths, falling as about
1/sqrt(N k / 2) for uncorrelated bonds (mutual neighbours count twice).

Monodisperse spheres order when a compression gives them time to (the dense fluid above phi
~0.49 is metastable against the crystal), so Q_6 tells a more ordered packing from a denser
random one (docs/benchmarks.md, the T_R scan).
"""

import numpy as np

from .packing import takes_packing


@takes_packing
def bond_order(packing, l=6, k=12):
    """Global Q_l over each particle's ``k`` nearest-neighbour bonds (module docstring).

    Unsheared boxes only (a Lees–Edwards strain raises ValueError): the neighbours come from
    scipy's periodic k-d tree, which sees each particle once, so the k nearest must lie
    within L/2 (a box too small for k raises ValueError rather than miss a periodic image).
    """
    from scipy.spatial import cKDTree
    from scipy.special import sph_harm_y
    if not (isinstance(l, (int, np.integer)) and not isinstance(l, bool) and 0 <= l <= 12
            and l % 2 == 0):
        raise ValueError(f"l = {l!r}: must be an even integer in [0, 12]")
    N = packing.N
    if not (isinstance(k, (int, np.integer)) and not isinstance(k, bool) and 1 <= k < N):
        raise ValueError(f"k = {k!r}: must be an integer in [1, N - 1] = [1, {N - 1}]")
    if packing.strain != 0.0:
        raise ValueError(f"packing.strain = {packing.strain}: bond_order needs an unsheared box")
    L = packing.L
    x = np.mod(packing.positions, L)
    x[x >= L] = 0.0  # (np.mod can round a tiny negative coordinate up to L itself)
    dist, nb = cKDTree(x, boxsize=L).query(x, k + 1)  # (the first is the particle itself)
    if dist[:, -1].max() >= 0.5 * L:
        raise ValueError(f"k = {k}: the {k} nearest neighbours reach {dist[:, -1].max():.3g} >= "
                         f"L/2 = {0.5 * L:.3g}, where periodic images would be missed; take a "
                         "smaller k or a larger box")
    d = x[nb[:, 1:]] - x[:, None, :]
    d -= L * np.round(d / L)  # minimum image
    r = np.linalg.norm(d, axis=2)
    theta = np.arccos(np.clip(d[..., 2] / r, -1.0, 1.0))
    phi = np.arctan2(d[..., 1], d[..., 0])
    m = np.arange(-l, l + 1)[:, None, None]
    qlm = sph_harm_y(l, m, theta[None], phi[None]).mean(axis=(1, 2))
    return float(np.sqrt(4.0 * np.pi / (2 * l + 1) * np.sum(np.abs(qlm) ** 2)))
