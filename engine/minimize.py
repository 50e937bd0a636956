"""FIRE energy minimisation (Bitzek et al., PRL 97, 170201 (2006); Guénolé et al. 2020's FIRE 2.0
variant with the half-step back-up) to mechanical equilibrium at fixed box.

Damped DEM dynamics (seed Eq. S5) relaxes a mode of stiffness lambda at a rate ~ eta lambda,
because the contact damping acts on normal relative velocities, which the soft modes near
jamming barely have; FIRE relaxes it at a rate ~ sqrt(lambda), orders of magnitude faster near
jamming. The converged relaxation mode uses FIRE to finish what the seed's dynamics started
(``Simulation.relax``); the path to the minimum is then not the damped trajectory, but the
minimum reached is the one the trajectory was descending into, to within the force tolerance.

``fire_steps`` works on (N, 3) arrays; ``padded_fire_steps()`` is the same FIRE on (N, 4)
arrays whose fourth column is zero, its elastic forces compiled with LLVM's SLP vectoriser
as ``engine.integrate``'s padded MD kernels are (a pair's separation, r^2 and the scatter to j
as AVX2 vector operations); ``Simulation.minimize`` runs it on padded copies of the arrays.
Its FIRE updates visit the three components of each particle only, so they cost what those of
``fire_steps`` cost. The padded forces sum r^2 in another order, so its path differs from
``fire_steps``'s at round-off (tests/test_minimize.py). Both force loops keep a row's interior
pairs in a loop without a branch (with shear every pair goes to the second loop): the branch
on the shear, taken per pair, kept the vectoriser from packing a pair's operations; moved out,
the (N, 3) forces also ran faster, with bitwise the same forces (docs/benchmarks.md).
"""

import functools

import numpy as np
from numba import njit, types

from .box import le_offset, min_image, min_image_wrapped
from .integrate import _F1, _F2, _I1, KERNEL_FASTMATH, ONE, THREE, TWO, _slp_vectorize

FOUR = np.uint64(4)

FIRE_DONE, FIRE_CONVERGED, FIRE_REBUILD, FIRE_NONFINITE = 0, 1, 2, 3


@njit(inline="always")
def _forces(x, start, nbr, mid, L, gamma, alpha, F, W, padded):
    """``elastic_forces`` on (N, W) arrays: W = 3, or W = 4 with the fourth column zero
    (``padded``, a constant at each call site, so that the other branch compiles away; the
    padded layout's pair operations are written for four lanes alike, for LLVM's SLP
    vectoriser, as in ``engine.integrate``'s padded kernels)."""
    off = le_offset(L, gamma)
    sheared = off != 0.0
    d = 1.0 - alpha
    sig = 1.0 - 2.0 * alpha
    N = x.shape[0]
    xf = x.reshape(x.size)  # flat views, as engine.integrate's kernels
    Ff = F.reshape(F.size)
    Ff[:] = 0.0
    for i in range(N):
        bi = W * np.uint64(i)
        xi0, xi1, xi2 = xf[bi], xf[bi + ONE], xf[bi + TWO]
        xi3 = xf[bi + THREE] if padded else 0.0
        fx = 0.0
        fy = 0.0
        fz = 0.0
        fw = 0.0
        # the row's interior pairs [k0, kb), then its boundary pairs [kb, k1), as in
        # engine.integrate's kernels; with shear all of them in the second loop, so that the
        # first has no branch between a pair's loads and its arithmetic (which the SLP
        # vectoriser needs to pack them)
        k0, k1 = np.uint64(start[i]), np.uint64(start[i + 1])
        kb = k0 if sheared else np.uint64(mid[i])
        for seg in range(2):
            for k in range(k0 if seg == 0 else kb, kb if seg == 0 else k1):
                bj = W * np.uint64(nbr[k])  # unsigned indices, as engine.integrate's kernels
                dx = xi0 - xf[bj]
                dy = xi1 - xf[bj + ONE]
                dz = xi2 - xf[bj + TWO]
                if seg == 1:
                    if sheared:
                        dx, dy, dz = min_image(dx, dy, dz, L, off)
                    else:  # a boundary pair
                        dx, dy, dz = min_image_wrapped(dx, dy, dz, L)
                if padded:
                    dw = xi3 - xf[bj + THREE]
                    r2 = (dx * dx + dy * dy) + (dz * dz + dw * dw)
                else:
                    dw = 0.0
                    r2 = dx * dx + dy * dy + dz * dz
                if r2 >= 1.0:
                    continue
                r = np.sqrt(r2)
                f = (sig - r if r < d else r - 1.0) / r
                fx += f * dx
                fy += f * dy
                fz += f * dz
                Ff[bj] -= f * dx
                Ff[bj + ONE] -= f * dy
                Ff[bj + TWO] -= f * dz
                if padded:
                    fw += f * dw
                    Ff[bj + THREE] -= f * dw
        Ff[bi] += fx
        Ff[bi + ONE] += fy
        Ff[bi + TWO] += fz
        if padded:
            Ff[bi + THREE] += fw
    m = 0.0
    for i in range(N):
        bi = W * np.uint64(i)
        f2 = Ff[bi] ** 2 + Ff[bi + ONE] ** 2 + Ff[bi + TWO] ** 2
        if f2 > m:
            m = f2
        elif not f2 <= m:  # a NaN: return it, so that the caller sees it (a running maximum
            return f2      # would let the next finite particle overwrite it)
    return m


@njit(cache=True, error_model="numpy", nogil=True, fastmath=set(KERNEL_FASTMATH))
def elastic_forces(x, start, nbr, mid, L, gamma, alpha, F):
    """Net elastic forces (seed Eq. 1, no damping) from a half Verlet list; returns max |F_i|^2.

    Positions as the MD kernels keep them: without shear, unwrapped since the list was built
    (by less than half the skin), so that only each row's boundary pairs, from ``mid[i]`` on
    (``neighbours.split_rows``), take the minimum image, one conditional shift per axis; with
    shear, wrapped, and every pair takes the Lees–Edwards minimum image.
    """
    return _forces(x, start, nbr, mid, L, gamma, alpha, F, THREE, False)


def _make_fire_steps(padded):
    lanes = 4 if padded else 3
    W = FOUR if padded else THREE
    options = dict(cache=True, error_model="numpy", nogil=True)

    def fire_steps(x, v, F, disp, start, nbr, mid, L, gamma, alpha, state, ftol, skin, nsteps,
                   time_max):
        """Up to ``nsteps`` FIRE steps, stopping once the FIRE time ``state[4]`` reaches
        ``time_max``. ``state`` = [dt, dt_max, a, n_positive, time] is updated.

        Returns (steps, status). Positions move by dt v; ``disp`` accumulates the moves for the
        Verlet-list drift bound (rebuild requested when 2 max|disp| >= skin).
        """
        N = x.shape[0]
        xf = x.reshape(lanes * N)  # flat views (see elastic_forces)
        vf = v.reshape(lanes * N)
        Ff = F.reshape(lanes * N)
        df = disp.reshape(lanes * N)
        dt, dt_max, a, npos = state[0], state[1], state[2], state[3]
        maxd2 = 0.0
        for i in range(N):
            b = W * np.uint64(i)
            u2 = df[b] ** 2 + df[b + ONE] ** 2 + df[b + TWO] ** 2
            if u2 > maxd2:
                maxd2 = u2
        for n in range(nsteps):
            if padded:  # (compiled by padded_fire_steps, with the vectoriser)
                m = _elastic_forces_padded(x, start, nbr, mid, L, gamma, alpha, F)
            else:
                m = elastic_forces(x, start, nbr, mid, L, gamma, alpha, F)
            if not np.isfinite(m):
                return n, FIRE_NONFINITE
            if m < ftol * ftol:
                v[:, :] = 0.0
                state[0], state[2], state[3] = dt, a, npos
                return n, FIRE_CONVERGED
            P = 0.0
            for i in range(N):
                b = W * np.uint64(i)
                P += Ff[b] * vf[b] + Ff[b + ONE] * vf[b + ONE] + Ff[b + TWO] * vf[b + TWO]
            if P > 0.0:
                npos += 1
                if npos > 5:
                    dt = min(dt * 1.1, dt_max)
                    a *= 0.99
            else:
                npos = 0
                dt = max(0.5 * dt, 1e-3 * dt_max)
                a = 0.1
                for i in range(N):  # FIRE 2.0: step back half a step, stop
                    b = W * np.uint64(i)
                    for q in range(b, b + THREE):  # (the padding, if any, stays zero)
                        xf[q] -= 0.5 * dt * vf[q]
                        df[q] -= 0.5 * dt * vf[q]
                        vf[q] = 0.0
            vv = 0.0
            ff = 0.0
            for i in range(N):  # semi-implicit Euler velocity update, then the FIRE mixing
                b = W * np.uint64(i)
                for q in range(b, b + THREE):
                    vf[q] += dt * Ff[q]
                    vv += vf[q] * vf[q]
                    ff += Ff[q] * Ff[q]
            mix = a * np.sqrt(vv / ff) if ff > 0 else 0.0
            for i in range(N):  # the mixing and the position update in one pass
                b = W * np.uint64(i)
                for q in range(b, b + THREE):
                    vf[q] = (1.0 - a) * vf[q] + mix * Ff[q]
                    u = dt * vf[q]
                    xf[q] += u
                    df[q] += u
                u2 = df[b] ** 2 + df[b + ONE] ** 2 + df[b + TWO] ** 2
                if u2 > maxd2:
                    maxd2 = u2
            state[4] += dt
            if state[4] >= time_max:
                state[0], state[2], state[3] = dt, a, npos
                return n + 1, FIRE_DONE
            if 2.0 * np.sqrt(maxd2) >= skin:
                state[0], state[2], state[3] = dt, a, npos
                return n + 1, FIRE_REBUILD
        state[0], state[2], state[3] = dt, a, npos
        return nsteps, FIRE_DONE

    if padded:
        return njit(PADDED_FIRE_SIGNATURE, **options)(fire_steps)
    return njit(**options)(fire_steps)


# the padded variant's one signature, compiled eagerly (``integrate.PADDED_SIGNATURE``)
PADDED_FIRE_SIGNATURE = (_F2, _F2, _F2, _F2, _I1, _I1, _I1, types.float64, types.float64,
                         types.float64, _F1, types.float64, types.float64, types.int64,
                         types.float64)
PADDED_FORCES_SIGNATURE = (_F2, _I1, _I1, _I1, types.float64, types.float64, types.float64,
                           _F2)
fire_steps = _make_fire_steps(False)
_elastic_forces_padded = None  # (compiled by ``padded_fire_steps``)


def _elastic_forces_padded_py(x, start, nbr, mid, L, gamma, alpha, F):
    return _forces(x, start, nbr, mid, L, gamma, alpha, F, FOUR, True)


@functools.cache
def padded_fire_steps():
    """``fire_steps`` for (N, 4) arrays whose fourth column is zero (x, v, F, disp), compiled
    once: its elastic forces with the fast-math flags of ``engine.integrate``'s kernels and
    LLVM's SLP vectoriser, its FIRE updates as ``fire_steps``'s (module docstring)."""
    global _elastic_forces_padded  # (a global, which the padded fire_steps calls: a
    # dispatcher in a closure would give its cache a new key in every process)
    with _slp_vectorize():
        _elastic_forces_padded = njit(PADDED_FORCES_SIGNATURE, cache=True, error_model="numpy",
                                      nogil=True,
                                      fastmath=set(KERNEL_FASTMATH))(_elastic_forces_padded_py)
    return _make_fire_steps(True)
