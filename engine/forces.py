"""The piecewise-linear cohesive force law (seed Eq. 1) in units k = ell_c = 1.

| range                 | f(r)              | U(r)                       | s = -f'/k |
|-----------------------|-------------------|----------------------------|-----------|
| r < 1 - alpha         | (1 - 2 alpha) - r | ((1-2alpha) - r)^2/2 - a^2 | +1        |
| 1 - alpha <= r < 1    | -(1 - r)          | -(1 - r)^2 / 2             | -1        |
| r >= 1                | 0                 | 0                          |  0        |

f > 0 is repulsive, f = -dU/dr, U(1) = 0; f and U are continuous, f' jumps at 1 - alpha and 1.
The particle diameter is d = 1 - alpha and damping acts only for r < d (seed Eq. S5).
The scalar kernels (``force``, ``energy``, ``sign``) are Numba functions usable inside other
kernels; the public functions vectorise them over numpy arrays.
"""

import numpy as np
from numba import njit, vectorize


@njit(cache=True, inline="always")
def force(r, alpha):
    """f(r), seed Eq. (1)."""
    if r < 1.0 - alpha:
        return (1.0 - 2.0 * alpha) - r
    if r < 1.0:
        return r - 1.0
    return 0.0


@njit(cache=True, inline="always")
def energy(r, alpha):
    """U(r) with f = -dU/dr and U(ell_c) = 0."""
    if r < 1.0 - alpha:
        h = (1.0 - 2.0 * alpha) - r
        return 0.5 * h * h - alpha * alpha
    if r < 1.0:
        return -0.5 * (1.0 - r) ** 2
    return 0.0


@njit(cache=True, inline="always")
def sign(r, alpha):
    """s(r) = -f'(r)/k: +1 repulsive or stabilising, -1 locally destabilising, 0 beyond ell_c."""
    if r < 1.0 - alpha:
        return 1.0
    if r < 1.0:
        return -1.0
    return 0.0


@vectorize(["float64(float64, float64)"], cache=True)
def _force_v(r, alpha):
    return force(r, alpha)


@vectorize(["float64(float64, float64)"], cache=True)
def _energy_v(r, alpha):
    return energy(r, alpha)


@vectorize(["float64(float64, float64)"], cache=True)
def _sign_v(r, alpha):
    return sign(r, alpha)


def check_alpha(alpha):
    """Validate the attraction strength: a real number in [0, 0.5)."""
    # (a real number: Python's, numpy's (0-d too), Fraction, Decimal; not a bool or a string)
    if isinstance(alpha, (str, bytes, bool, np.bool_)) or np.ndim(alpha) != 0:
        raise ValueError(f"alpha = {alpha!r}: alpha must be a finite number in [0, 0.5)")
    try:
        a = float(alpha)
    except (TypeError, ValueError):
        raise ValueError(f"alpha = {alpha!r}: alpha must be a finite number in [0, 0.5)") from None
    if not np.isfinite(a) or not 0.0 <= a < 0.5:
        raise ValueError(f"alpha = {alpha!r}: alpha must be a finite number in [0, 0.5)")
    return a


def _apply(kernel, r, alpha):
    a = check_alpha(alpha)
    try:
        r = np.asarray(r, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"r = {r!r}: distances must be finite numbers >= 0") from None
    if r.size and not (np.all(np.isfinite(r)) and r.min() >= 0.0):
        bad = r[~(np.isfinite(r) & (r >= 0.0))].flat[0]
        raise ValueError(f"r: distances must be finite numbers >= 0, got {float(bad)!r}")
    out = kernel(r, a)
    return float(out) if np.ndim(out) == 0 else out


def pair_force(r, alpha):
    """Pair force f(r) for distances r (array-like), seed Eq. (1); positive is repulsive."""
    return _apply(_force_v, r, alpha)


def pair_energy(r, alpha):
    """Pair energy U(r), the antiderivative of -f with U(ell_c) = 0."""
    return _apply(_energy_v, r, alpha)


def stiffness_sign(r, alpha):
    """Local stiffness sign s(r) = -f'(r)/k of the Hessian (seed Eq. M)."""
    return _apply(_sign_v, r, alpha)


def diameter(alpha):
    """Particle diameter d = (1 - alpha) ell_c."""
    return 1.0 - check_alpha(alpha)


def to_koeze(alpha):
    """Map alpha to the Koeze convention: (sigma, a) with sigma = (1-2 alpha) ell_c, a = alpha/(1-2 alpha).

    Only lengths and the force law are mapped (seed Supplemental, the force written with sigma
    and a). Observables defined with another length follow from it: a packing fraction on
    diameter sigma is phi (sigma/d)^3 = phi ((1 - 2 alpha)/(1 - alpha))^3 of this phi (on
    d = (1 - alpha) ell_c), and a stress p in units of E = k/ell_c is (1 - 2 alpha) p in
    units of k/sigma. Which diameter a study's phi uses is that study's convention: check before comparing."""
    a = check_alpha(alpha)
    return 1.0 - 2.0 * a, a / (1.0 - 2.0 * a)


def from_koeze(sigma, a):
    """Inverse of ``to_koeze``: (ell_c, alpha) from the Koeze (sigma, a), ell_c = (1 + 2a) sigma."""
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma = {sigma!r}: sigma must be a finite number > 0")
    if not (np.isfinite(a) and a >= 0):
        raise ValueError(f"a = {a!r}: a must be a finite number >= 0")
    return (1.0 + 2.0 * a) * sigma, a / (1.0 + 2.0 * a)
