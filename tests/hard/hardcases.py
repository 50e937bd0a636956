"""Shared constructions for the hard-case suite: packings at the edge of jamming, an independent
Lees–Edwards image sum, two-particle and dyadic-lattice packings.

Everything here uses only the public engine API (Packing, relax, pressure, ...) and numpy, so that
each test compares the engine against a second, independent route.
"""

import functools

import numpy as np

import engine
from engine.forces import pair_force as _pair_force


# --- the edge of jamming --------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def edge_of_jamming(N=64, seed=3, p_targets=(1e-6, 1e-7, 2e-8), phi_start=0.66):
    """Relaxed repulsive packings with pressures just above the targets, by decompression.

    Start from a random packing compressed to ``phi_start`` and relaxed; then decompress by affine
    rescale steps, each relaxed with ``engine.relax`` at a force tolerance of 1e-4 p (relative to
    the contact forces, which scale as p). The next phi is a secant step on p(phi) aiming at a
    tenth of the current pressure (never below the next target); a step that unjams the packing
    (p below the window, or no convergence) is retried from the last jammed state at half the
    pressure drop. Returns {target: packing} with target <= p <= 10 target for every target.
    """
    pk = engine.random_packing(N, 0.3, seed, 0.0).rescaled(phi_start)
    hi = engine.relax(pk, force_tol=1e-12, time_max=1e4)
    p_hi = engine.pressure(hi)
    targets = sorted(p_targets, reverse=True)
    found = {}
    slope, fac = 0.5, 10.0
    for _ in range(80):
        if len(found) == len(targets):
            break
        goal = next(t for t in targets if t not in found)
        p_next = max(p_hi / fac, 2.0 * goal)
        phi = hi.phi - (p_hi - p_next) / slope
        try:
            c = engine.relax(hi.rescaled(phi), force_tol=1e-4 * p_next,
                             time_max=5e3)
            p = engine.pressure(c)
        except engine.EngineError:
            p = None
        if p is None or p < goal:
            fac = np.sqrt(fac)
            continue
        slope = (p_hi - p) / (hi.phi - phi)
        hi, p_hi, fac = c, p, 10.0
        for t in targets:
            if t not in found and t <= p <= 10 * t:
                found[t] = c
    missing = [t for t in targets if t not in found]
    if missing:
        raise RuntimeError(f"edge_of_jamming: no packing found for p = {missing}")
    return found


# --- Lees–Edwards by explicit images ----------------------------------------------------------

def image_sum_forces(packing, cutoff=1.0):
    """Net elastic forces from an explicit sum over periodic images, without any reduction.

    Image (nx, ny, nz) of particle j sits at x_j + (nx L + ny gamma L, ny L, nz L) with the *total*
    strain gamma (not reduced modulo 1): the definition of Lees–Edwards boundaries. For each
    (ny, nz) the nx that can bring the image within the cutoff are enumerated directly.
    Independent of engine.box (no floor-based minimum image). O(N^2); for small N only.
    Returns (forces (N, 3), stress tensor (3, 3), number of interacting pairs).
    """
    x, L, g, a = packing.positions, packing.L, packing.strain, packing.alpha
    N = x.shape[0]
    F = np.zeros((N, 3))
    T = np.zeros((3, 3))
    npairs = 0
    for i in range(N):
        for j in range(i + 1, N):
            d0 = x[i] - x[j]
            for ny in (-1, 0, 1):
                for nz in (-1, 0, 1):
                    sx = d0[0] - ny * g * L      # x separation before the nx shift
                    c = sx / L
                    for nx in range(int(np.floor(-c)) - 1, int(np.ceil(-c)) + 2):
                        d = np.array([sx + nx * L, d0[1] - ny * L, d0[2] - nz * L])
                        r = float(np.sqrt(d @ d))
                        if r < cutoff:
                            f = float(_pair_force(r, a))
                            npairs += 1
                            fij = (f / r) * d
                            F[i] += fij
                            F[j] -= fij
                            T += np.outer(d, fij)
    return F, T / L**3, npairs


# --- small packings ---------------------------------------------------------------------------

def pair_packing(r, alpha=0.0, L=5.0, direction=(1.0, 0.0, 0.0), origin=(0.0, 0.0, 0.0)):
    """Two particles at distance exactly r along ``direction`` (unit vector) in a box of side L."""
    n = np.asarray(direction, float)
    n = n / np.linalg.norm(n)
    x0 = np.asarray(origin, float)
    return engine.Packing(np.array([x0, x0 + r * n]), L, alpha)


def simple_cubic(spacing, n, alpha):
    """A simple-cubic crystal of n^3 particles with exact (dyadic) positions i * spacing."""
    g = np.arange(n) * spacing
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return engine.Packing(x, n * spacing, alpha)


def rel(a, b):
    """Relative difference |a - b| / max(|a|, |b|) (0 when both vanish)."""
    s = max(abs(a), abs(b))
    return 0.0 if s == 0 else abs(a - b) / s
