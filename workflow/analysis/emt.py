"""Effective medium theory (EMT) of the cohesive-jamming paper, and its main-text forms.

Two layers:

* the self-consistent EMT of the Supplemental Material ("Details of EMT"): :func:`solve_emt`
  solves Eqs. (g1)-(g3) for the effective stiffnesses and gives G from Eq. (G:MR);
  :func:`G_asymptotic` and :func:`e_critical` are its small-deltaZ limit;
* the main-text relations used on simulation data: :func:`p_c` (Eq. eq:pc), :func:`G0`
  (Eq. eq:G0), :func:`G_emt` (Eq. eq:G), :func:`excess_rigidity` (Eq. eq:general_scaling),
  :func:`fit_marginal` (Supplement, "Estimation of p_c and G_0") and :func:`collapse_quality`.

Units: spring stiffness k, stress scale E = k/l_c; the prestress e is dimensionless.

A note on the printed critical prestress.  Expanding Eqs. (g1)-(g3) with
k_par = a*dZ, e = eps*dZ**2 (k = 1) gives k_perp -> 6/Z0 and, from Eq. (g3) at order 1,

    (Z0 - 6)(1 - 2 Psi) a**2 - a + 72 eps / Z0 = 0,

so a = [1 + sqrt(1 - e/e_c)] / [2 (Z0 - 6)(1 - 2 Psi)] with
e_c = Z0 dZ**2 / [288 (Z0 - 6)(1 - 2 Psi)].  The Supplement prints 144 in place of 288; the
numerical solution of Eqs. (g1)-(g3) as printed confirms 288 (see tests/test_emt.py).  The
factor does not affect the paper's analysis, where only the ratio (e_c - e)/e_c =
(p_c - p)/p_c enters and Pi_0 is fitted.  :func:`e_critical` and :func:`G_asymptotic` take the
constant as ``factor``: :data:`EC_FACTOR_PAPER` (default, as printed) or
:data:`EC_FACTOR_G123` (consistent with :func:`solve_emt`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar

EC_FACTOR_PAPER = 144.0
"""Denominator constant of e_c as printed in the Supplemental Material."""
EC_FACTOR_G123 = 288.0
"""Denominator constant of e_c implied by Eqs. (g1)-(g3) as printed (what solve_emt reproduces)."""

_DISC_ROUNDOFF = 1e-13  # relative round-off of the g-quadratic's discriminant (``_branch``)
_D = 3  # dimension; the isostatic point of the EMT lattice is Z = 2d = 6 (Eq. g1)
_Z_ISO_EMT = 2.0 * _D


@dataclass(frozen=True)
class EMTSolution:
    """Solution of the EMT self-consistency equations (g1)-(g3) at one (Z, Z0, e, Psi).

    Attributes
    ----------
    Z, Z0, e, psi, k : float
        The inputs.
    exists : bool
        Whether a real solution on the physical (stable) branch exists.  False when
        e > e_c, when Z <= 6 (no rigid network), or when Psi is so large that even the
        unstressed network (e = 0) has no solution.
    e_c : float or None
        Critical prestress of Eqs. (g1)-(g3) at this Z, Z0, Psi (the largest e with a
        solution); None when no solution exists for any e.
    k_par, k_perp, g, G : float or None
        Effective longitudinal and transverse stiffnesses (units of k), the scalar Green
        function g (units of 1/k) and the shear modulus of Eq. (G:MR) (units of E).
        None when ``exists`` is False, never NaN.
    """

    Z: float
    Z0: float
    e: float
    psi: float
    k: float
    exists: bool
    e_c: float | None = None
    k_par: float | None = None
    k_perp: float | None = None
    g: float | None = None
    G: float | None = None


def _branch(kpar, z, u, psi):
    """(g, k_perp, e) on the physical branch as explicit functions of k_par (k = 1).

    Eq. (g3) is quadratic in g at fixed k_par; its physical root is the one that diverges
    as k_par -> 0 (g ~ 1/k_par near isostaticity).  Eq. (g1) gives e*k_perp = h/g with
    h = (k_par g - u)/2, u = 6/Z0, and then Eq. (g2) is linear in k_perp:
    k_perp = (z + h)/(1 + h).  NaN where the branch has no real root.
    """
    kpar = np.asarray(kpar, dtype=float)
    a = (kpar + 1.0) * kpar * (kpar - 1.0)
    b = 2.0 * kpar**2 - z * (1.0 - 2.0 * psi) * kpar - z
    c = kpar - z * (1.0 - 2.0 * psi)
    disc = b * b - 4.0 * a * c
    # for Psi = 0 disc is a perfect square, zero where the two factors of Eq. (g3) cross: a
    # round-off negative there is that zero, not the end of the branch
    disc = np.where((disc < 0.0) & (disc > -_DISC_ROUNDOFF * (b * b + np.abs(4.0 * a * c))),
                    0.0, disc)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = (b - np.sqrt(disc)) / (2.0 * a)
        h = 0.5 * (kpar * g - u)
        kperp = (z + h) / (1.0 + h)
        e = h / (g * kperp)
    bad = ~(np.isfinite(e) & (g > 0) & (kperp > 0))
    return g, kperp, np.where(bad, np.nan, e)


def _e_of(kpar, z, u, psi):
    return float(_branch(kpar, z, u, psi)[2])


def _k_par_unstressed(z, u, psi):
    """Physical k_par at e = 0 (k = 1), or None.

    At e = 0, Eq. (g2) gives k_perp = z and Eq. (g1) g = u/k_par; Eq. (g3) then becomes
    w**2 - z(1-2Psi) w + u(z-u) = 0 with w = (1-u) k_par.  The physical root is the one
    that vanishes at isostaticity (z = u): w = 2u(z-u) / [z(1-2Psi) + sqrt(disc)].
    """
    disc = (z * (1.0 - 2.0 * psi)) ** 2 - 4.0 * u * (z - u)
    s = z * (1.0 - 2.0 * psi)
    if disc < 0.0 or s + np.sqrt(disc) <= 0.0:
        return None
    return 2.0 * u * (z - u) / (s + np.sqrt(disc)) / (1.0 - u)


def _first_maximum(f, lo, hi, n=256):
    """(x, f(x)) at the first local maximum of f on the open interval (lo, hi), or None.

    A grid scan (NaN counts as -inf: the branch has ended) brackets the first local
    maximum, which bounded Brent minimisation then refines.  Between lo and that point f
    is increasing on the grid, so it brackets a unique root of a monotone segment.
    """
    x = np.linspace(lo, hi, n + 1)[1:-1]
    y = np.array([f(xi) for xi in x])
    y = np.where(np.isfinite(y), y, -np.inf)
    if not np.isfinite(y[0]):
        return None
    down = np.flatnonzero(np.diff(y) < 0)
    i = int(down[0]) if down.size else len(x) - 1
    a, b = (x[i - 1] if i > 0 else lo), (x[i + 1] if i < len(x) - 1 else hi)
    res = minimize_scalar(lambda t: -f(t), bounds=(a, b), method="bounded",
                          options={"xatol": 1e-14 * hi})
    if np.isfinite(res.fun) and -res.fun >= y[i]:
        return float(res.x), float(-res.fun)
    return float(x[i]), float(y[i])


def solve_emt(Z, Z0, e, psi=0.0, k=1.0, *, beta=1.0, E=1.0) -> EMTSolution:
    """Solve the EMT self-consistency equations (g1)-(g3) and evaluate Eq. (G:MR).

    Parameters
    ----------
    Z : float
        Coordination number of the random network, 6 < Z < min(Z0, 12) for a rigid
        solution (Z <= 6 gives ``exists=False``).
    Z0 : float
        Coordination number of the underlying lattice, Z0 > 6.
    e : float
        Prestress e (Eq. eq:MR), related to the pressure by p ~ 3 k phi e / (pi sigma).
        Negative e (tension) is allowed.
    psi : float, default 0
        Fraction Psi of locally destabilising contacts (s_ij = -1), 0 <= Psi <= 1.
    k : float, default 1
        Spring stiffness; k_par, k_perp scale with k and g with 1/k, G does not.
    beta : float, default 1
        Geometric constant of Eq. (G:MR).  beta = 1 reproduces the normalisation of the
        Supplement's asymptotic result: at e = 0, Psi = 0, Eqs. (g1)-(g3) give exactly
        k_par = k (Z-6)/(Z0-6), hence G = beta E dZ/(Z0-6), while the asymptotic formula
        gives E dZ (1 + 1)/[2 (Z0-6)] = E dZ/(Z0-6).  More generally the leading order
        G = beta E k_par/k matches G_asymptotic for every e < e_c and Psi iff beta = 1.
    E : float, default 1
        Stress scale E of Eq. (G:MR).

    Returns
    -------
    EMTSolution
        ``exists=False`` (and no numbers) when there is no real solution, e.g. e > e_c.

    Notes
    -----
    Reduction to one dimension (k = 1, z = Z/Z0, u = 6/Z0).  At fixed k_par the three
    equations are explicit: Eq. (g3) is a quadratic in g; Eq. (g1) gives e k_perp = h/g
    with h = (k_par g - u)/2; Eq. (g2), multiplied out as (k_perp - z) + e g k_perp
    (k_perp - 1) = 0, becomes (k_perp - z) + h (k_perp - 1) = 0, linear in k_perp.  So the
    prestress is an explicit function e(k_par) along the physical branch, and the problem
    is the scalar equation e(k_par) = e, solved with :func:`scipy.optimize.brentq`.

    Along the branch e(k_par) vanishes at the unstressed solution k_par^0 (closed form),
    rises to its maximum e_c at k_par^* < k_par^0 and falls back to 0 as k_par -> 0.  The
    root on (k_par^*, k_par^0] is the stable one (it continues the e = 0 solution; the
    other merges with it at e_c, the saddle-node where the square root of the asymptotic
    formula vanishes).  For e < 0 the root lies above k_par^0, up to the first minimum of
    e(k_par).  e_c is located by a grid scan refined with bounded Brent minimisation.

    The physical root of the g-quadratic is the one diverging as k_par -> 0; for Psi = 0 it
    is the factor k_par - z - k_par (k_par - 1) g = 0 of Eq. (g3) as long as Z < 12, where
    the two factors cross; hence the domain Z < 12 (far beyond the near-isostatic regime
    EMT is meant for).

    Under tension (e < 0) the branch meets the other factor, (k_par + 1) g = 1, at
    k_par = z/(2 - z). For Psi > 0 the two roots do not cross there (the discriminant stays
    positive): the branch turns onto the other root and e(k_par) reaches a minimum, a
    saddle-node beyond which no solution exists. For Psi = 0 exactly the roots touch, and the
    branch could also be continued on its own factor; the solver takes the limit Psi -> 0+
    instead (the root with the same sign of the square root throughout), so that the end of
    the tension branch is continuous in Psi (tests/test_emt.py) and the Psi = 0 answer is
    that of any network with an arbitrarily small fraction of destabilising contacts.
    """
    Z, Z0, e, psi, k = (float(v) for v in (Z, Z0, e, psi, k))
    if not all(np.isfinite(v) for v in (Z, Z0, e, psi, k, beta, E)):
        raise ValueError("solve_emt: all inputs must be finite")
    if Z0 <= _Z_ISO_EMT:
        raise ValueError(f"solve_emt: Z0 must exceed 6, got {Z0}")
    if Z >= min(Z0, 2 * _Z_ISO_EMT):
        raise ValueError(f"solve_emt: need Z < min(Z0, 12), got Z={Z}, Z0={Z0}")
    if not 0.0 <= psi <= 1.0:
        raise ValueError(f"solve_emt: psi must be in [0, 1], got {psi}")
    if k <= 0.0:
        raise ValueError(f"solve_emt: k must be positive, got {k}")
    inputs = dict(Z=Z, Z0=Z0, e=e, psi=psi, k=k)
    if Z <= _Z_ISO_EMT:
        return EMTSolution(**inputs, exists=False)

    z, u = Z / Z0, _Z_ISO_EMT / Z0
    k0 = _k_par_unstressed(z, u, psi)
    if k0 is None or not np.isfinite(_e_of(k0, z, u, psi)):
        return EMTSolution(**inputs, exists=False)
    f = lambda x: _e_of(x, z, u, psi)  # noqa: E731
    found = _first_maximum(f, 0.0, k0)
    if found is None:
        return EMTSolution(**inputs, exists=False)
    k_star, e_c = found
    if e > e_c:
        return EMTSolution(**inputs, exists=False, e_c=e_c)
    if e == 0.0:
        kpar = k0
    elif e > 0.0:
        kpar = brentq(lambda x: f(x) - e, k_star, k0, xtol=1e-300, rtol=4 * np.finfo(float).eps)
    else:
        found = _first_maximum(lambda x: -f(x), k0, 1.0)
        if found is None or e < -found[1]:
            return EMTSolution(**inputs, exists=False, e_c=e_c)
        kpar = brentq(lambda x: f(x) - e, k0, found[0], xtol=1e-300,
                      rtol=4 * np.finfo(float).eps)
    g, kperp, _ = (float(v) for v in _branch(kpar, z, u, psi))
    G = beta * E * (kpar - 2.0 * e * kperp)
    return EMTSolution(**inputs, exists=True, e_c=e_c, k_par=kpar * k, k_perp=kperp * k,
                       g=g / k, G=G)


def e_critical(dZ, Z0, psi=0.0, *, factor=EC_FACTOR_PAPER):
    """Critical prestress of the asymptotic EMT solution (Supplement, "Asymptotic analysis").

    e_c = Z0 dZ**2 / [factor (Z0 - 6)(1 - 2 Psi)], with ``factor`` = 144 as printed
    (:data:`EC_FACTOR_PAPER`) or 288 as implied by Eqs. (g1)-(g3) (:data:`EC_FACTOR_G123`,
    the limit of ``solve_emt(...).e_c``); see the module docstring.

    Parameters
    ----------
    dZ : float or array_like
        Z - Z_iso (Z_iso = 6).
    Z0 : float
        Lattice coordination number, > 6.
    psi : float, default 0
        Fraction of destabilising contacts, < 1/2.
    """
    _check_asymptotic(Z0, psi)
    dZ = np.asarray(dZ, dtype=float)
    return Z0 * dZ**2 / (factor * (Z0 - 6.0) * (1.0 - 2.0 * psi))


def G_asymptotic(dZ, Z0, e, psi=0.0, E=1.0, *, factor=EC_FACTOR_PAPER):
    """Leading-order EMT shear modulus for dZ -> 0 (Supplement, "Asymptotic analysis").

    G = E dZ [1 + sqrt((e_c - e)/e_c)] / [2 (Z0 - 6)(1 - 2 Psi)], e_c = :func:`e_critical`.

    Parameters
    ----------
    dZ : float or array_like
        Z - 6, > 0.
    Z0 : float
        Lattice coordination number, > 6.
    e : float or array_like
        Prestress, e <= e_c.
    psi : float, default 0
        Fraction of destabilising contacts, < 1/2.
    E : float, default 1
        Stress scale.
    factor : float, default :data:`EC_FACTOR_PAPER`
        Constant in e_c (see :func:`e_critical`).

    Raises
    ------
    ValueError
        If dZ <= 0 or e > e_c anywhere (no real solution; returning NaN would hide it).
    """
    dZ, e = np.broadcast_arrays(np.asarray(dZ, dtype=float), np.asarray(e, dtype=float))
    if np.any(~(dZ > 0)):
        raise ValueError("G_asymptotic: dZ must be positive")
    ec = e_critical(dZ, Z0, psi, factor=factor)
    if np.any(~(e <= ec)):
        raise ValueError("G_asymptotic: e > e_c, the EMT has no real solution there")
    G = E * dZ * (1.0 + np.sqrt((ec - e) / ec)) / (2.0 * (Z0 - 6.0) * (1.0 - 2.0 * psi))
    return G[()] if G.ndim == 0 else G


def _check_asymptotic(Z0, psi):
    if not Z0 > 6.0:
        raise ValueError(f"Z0 must exceed 6, got {Z0}")
    if not 0.0 <= psi < 0.5:
        raise ValueError(f"psi must be in [0, 1/2), got {psi}")


# --- main-text forms ------------------------------------------------------------------


def p_c(Z, Pi0, Z_iso=6.0):
    """Critical pressure p_c(Z) = Pi0 (Z - Z_iso)**2, Eq. (eq:pc).

    Meaningful for Z > Z_iso only (below isostaticity there is no rigid state at any p).
    """
    return Pi0 * (np.asarray(Z, dtype=float) - Z_iso) ** 2


def G0(Z, E0, Z_iso=6.0):
    """Bare shear modulus G_0(Z) = E0 (Z - Z_iso), Eq. (eq:G0)."""
    return E0 * (np.asarray(Z, dtype=float) - Z_iso)


def emt_stable(Z, p, Pi0, Z_iso=6.0):
    """EMT stability condition: Z > Z_iso and p <= p_c(Z) (main text after Eq. eq:pc).

    Returns a boolean array; False also where Z or p is NaN.
    """
    Z, p = np.asarray(Z, dtype=float), np.asarray(p, dtype=float)
    return (Z > Z_iso) & (p <= p_c(Z, Pi0, Z_iso))


def G_emt(Z, p, Pi0, E0, Z_iso=6.0):
    """EMT shear modulus G(Z, p) = G_0(Z) [1 + sqrt(1 - p/p_c(Z))], Eq. (eq:G).

    Parameters
    ----------
    Z, p : array_like
        Coordination number and pressure (broadcast together).
    Pi0, E0 : float
        Prefactors of Eqs. (eq:pc) and (eq:G0), e.g. from :func:`fit_marginal`.
    Z_iso : float, default 6

    Returns
    -------
    numpy.ma.MaskedArray
        G, masked where EMT has no real solution (p > p_c(Z), or Z <= Z_iso, or NaN input;
        see :func:`emt_stable`).  No NaN is produced; use ``.filled(np.nan)`` to plot.
    """
    Z, p = np.broadcast_arrays(np.asarray(Z, dtype=float), np.asarray(p, dtype=float))
    ok = emt_stable(Z, p, Pi0, Z_iso)
    G = np.zeros(Z.shape)
    G[ok] = G0(Z[ok], E0, Z_iso) * (1.0 + np.sqrt(1.0 - p[ok] / p_c(Z[ok], Pi0, Z_iso)))
    return np.ma.MaskedArray(G, mask=~ok)


def excess_rigidity(G, Z, p, Pi0, E0, Z_iso=6.0):
    """Coordinates of the generalised scaling plot, Eq. (eq:general_scaling).

    Returns
    -------
    x : ndarray
        Breakdown of marginal stability, (p_c(Z) - p)/p_c(Z).  x < 0 means p > p_c.
    y : ndarray
        Excess rigidity, (G - G_0(Z))/G_0(Z).  EMT predicts y = sqrt(x) for x >= 0 (p <= p_c;
        x > 1 is p < 0).

    Both are NaN where they are undefined: Z <= Z_iso (p_c = G_0 = 0) or an input is NaN
    (e.g. G not measured at that state, as in the run datasets).
    """
    G, Z, p = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (G, Z, p)))
    defined = Z > Z_iso
    x = np.full(Z.shape, np.nan)
    y = np.full(Z.shape, np.nan)
    pc, g0 = p_c(Z[defined], Pi0, Z_iso), G0(Z[defined], E0, Z_iso)
    x[defined] = (pc - p[defined]) / pc
    y[defined] = (G[defined] - g0) / g0
    return x, y


@dataclass(frozen=True)
class _Fit:
    slope: float
    se: float
    n: int


def _fit_through_origin(basis, data):
    """Least squares of data = c * basis; standard error from the residual variance."""
    c = np.dot(basis, data) / np.dot(basis, basis)
    n = basis.size
    s2 = np.sum((data - c * basis) ** 2) / (n - 1)
    return _Fit(float(c), float(np.sqrt(s2 / np.dot(basis, basis))), n)


def fit_marginal(Z, p, G, Z_iso=6.0, dZ_max=1.0):
    """Fit Pi0 and E0 from marginally stable (repulsive, compression) data.

    Supplement, "Estimation of p_c and G_0": under marginal stability p = Pi0 (Z - Z_iso)**2
    and G = E0 (Z - Z_iso).  Each relation is fitted by least squares through the origin
    on the states with 0 < Z - Z_iso < dZ_max and finite values (the seed used alpha = 0,
    compression, dZ_max = 1, and found Pi0/E = 0.0067, E0/E = 0.0435).  Selecting the
    repulsive compression states is the caller's job.

    Parameters
    ----------
    Z, p, G : array_like
        Same-shaped per-state data; G may be NaN where it was not measured.
    Z_iso : float, default 6
    dZ_max : float, default 1

    Returns
    -------
    Pi0, E0 : float
    info : dict
        ``Pi0_se``, ``E0_se`` (standard errors, residual variance with n - 1 degrees of
        freedom), ``n_p``, ``n_G`` (points used in each fit), ``Z_iso``, ``dZ_max``.

    Raises
    ------
    ValueError
        If either fit has fewer than 2 usable points.
    """
    Z, p, G = np.broadcast_arrays(*(np.asarray(v, dtype=float).ravel() for v in (Z, p, G)))
    dZ = Z - Z_iso
    window = np.isfinite(dZ) & (dZ > 0) & (dZ < dZ_max)
    fits = {}
    for name, data, basis in (("p", p, dZ**2), ("G", G, dZ)):
        use = window & np.isfinite(data)
        if use.sum() < 2:
            raise ValueError(
                f"fit_marginal: {use.sum()} usable points for {name} with 0 < Z - {Z_iso} "
                f"< {dZ_max} and finite {name}; need at least 2")
        fits[name] = _fit_through_origin(basis[use], data[use])
    info = dict(Pi0_se=fits["p"].se, E0_se=fits["G"].se, n_p=fits["p"].n, n_G=fits["G"].n,
                Z_iso=Z_iso, dZ_max=dZ_max)
    return fits["p"].slope, fits["G"].slope, info


def collapse_quality(x, y, x_max=1.0):
    """How well data follow the EMT scaling y = sqrt(x), Eq. (eq:general_scaling).

    EMT predicts y = sqrt(x) wherever p <= p_c, that is for every x >= 0: 0 <= x <= 1 is
    0 <= p <= p_c, and x > 1 is p < 0 (cohesive packings under tension). Near isostaticity
    (p_c, G_0 -> 0) x and y of a state with p < 0 grow without bound, and a few such points
    would decide an RMS over all x; so the default range is 0 <= x <= 1, and
    ``x_max=np.inf`` takes every EMT-stable point (the figures report both).

    Parameters
    ----------
    x, y : array_like
        Output of :func:`excess_rigidity`.
    x_max : float, default 1
        Upper end of the range of x used (``np.inf``: every x >= 0).

    Returns
    -------
    rms : float
        Root-mean-square of y - sqrt(x) over the points with 0 <= x <= x_max and finite y.
    n : int
        Number of points used.

    Raises
    ------
    ValueError
        If no point qualifies.
    """
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel())
    use = (x >= 0) & (x <= x_max) & np.isfinite(y)
    n = int(use.sum())
    if n == 0:
        raise ValueError(f"collapse_quality: no point with 0 <= x <= {x_max} and finite y")
    return float(np.sqrt(np.mean((y[use] - np.sqrt(x[use])) ** 2))), n
