"""Leapfrog integration of the SLLOD equations (seed Eqs. S1–S2) with Lees–Edwards boundaries.

Velocities v are peculiar and live at half steps. One step, with F = F(x_n, v_{n-1/2}):

    v_{n+1/2} = v_{n-1/2} + dt [F/m - gdot v_y e_x - edot v]
    x_{n+1}   = x_n + dt [v_{n+1/2} + gdot y e_x + edot x]
    gamma    += gdot dt,   L *= 1 + edot dt

F_ij = [f(r) - eta v_n Theta(d - r)] n_ij (seed Eq. S5), with v_n the normal component of the
lab-frame relative velocity v_i - v_j + gdot y_ij e_x + edot r_ij. The shear rate is
gdot(t) = gdot0 cos(omega t) (constant when omega = 0); with ``barostat`` the box rate follows the
pressure error, edot = clip((p - p_target)/A, +-edot_max): the box shrinks while p < p_target
(the stable sign; the seed prints the opposite, which runs away).

``kernel(cohesive, damped, sheared, rated)`` returns a Numba function specialised to the effects a
run uses: the attractive branch, damping, the Lees–Edwards/SLLOD shear terms and the box-rate
terms are compiled out when not requested (closure constants are compile-time constants in Numba).
The general kernel, ``kernel(True, True, True, True)``, computes the same physics for any run.

The kernels are compiled with ``KERNEL_FASTMATH`` (fused multiply-adds, reassociation, reciprocal
and approximate-function flags, but not the no-NaN/no-infinity flags, so that the finiteness
checks stay) and index the neighbour list with unsigned integers, which spares Numba's
negative-index wrap-around on every gather: together the bench kernel went from 502 to 399 us per
step (N = 4000, alpha = 1e-3; docs/benchmarks.md, profile). Results change at round-off (the
per-particle forces still agree with LAMMPS to 3e-15 at alpha = 0, docs/benchmarks.md) and stay
bitwise reproducible for the same compiled kernel. They also index flat views of the (N, 3)
arrays, x[i, c] as xf[3 i + c] with unsigned offsets: a 2-d index multiplies by each array's
row stride, a run-time value to Numba, once per array and particle, where the flat index takes
one multiply by the constant 3 for all of them. The arithmetic and its order are unchanged, so
the results are bitwise the same (``benchmarks/ab_engine.py``, which also times the two).

Without shear the kernels leave the positions unwrapped between list rebuilds (they drift less
than half the skin out of the box) and take the minimum image only of a row's boundary pairs,
those that needed it at the build (``neighbours.split_rows``, the ``mid`` array); an interior
pair's raw difference stays its minimum image until the rebuild, which wraps the positions
(``Simulation.rebuild``). About 10 % of the pairs are boundary pairs at N = 4000, and the bench
kernel runs 7-13 % more atom-steps per second than with the minimum image of every pair
(docs/benchmarks.md). The Lees–Edwards kernels wrap at every step and take it for every pair.
A row's interior and boundary pairs are two loops, the first without the minimum image and
without a per-pair test of which part the pair is in.

Only the box-rate (barostat) kernels sum the virial: the others have no use for the pressure,
and the sum was a chain through every pair (LLVM kept it in memory), one fused multiply-add
after another. Without it, a non-finite force is caught where it first shows, as a NaN or
infinite step in the drift loop (status NONFINITE). And the unsheared, unrated kernels kick and
drift in one loop over the flat arrays, which LLVM vectorises, summing the squared moves su on
the way. su bounds every particle's step squared, and a running bound on the displacements
grows by sqrt(su) per step (triangle inequality); the exact largest step and displacement,
a pass over the particles each, are taken only when a bound reaches its limit (half the
skin for a step, the list's skin for the drift). The kernel therefore stops (UNSTABLE,
REBUILD) at the same step as with the exact maxima at every step, and in a slowly moving gas
or packing it takes them every few tens of steps instead of every step. These changes
(2026-12-17) leave the arithmetic of each pair and particle as written. The cohesive unrated
kernels, which run the bench and the phi protocol at alpha > 0, give bitwise the same results
as before them; the repulsive damped and the box-rate kernels differ at round-off, since the
fast-math flags let LLVM schedule the pair's arithmetic differently once the virial's use of
it is gone. The bench kernel runs about 15 % faster and a dilute gas 1.5x
(``benchmarks/ab_engine.py``, docs/benchmarks.md). Since 2026-12-20 the damping takes the
normal relative velocity (v_i - v_j) . r_ij as v_i . r_ij - v_j . r_ij (plus the flow's
terms), which needs fewer instructions and live registers in the pair loop: every damped
kernel changed at round-off; the bench kernel (alpha = 1e-3) ran 4-6 % faster in three A/B
runs, at alpha = 0 0-7 % (docs/benchmarks.md).

The unsheared, unrated kernels also come padded (``kernel(..., padded=True)``): the same
steps on (N, 4) arrays whose fourth column is zero, with each pair's operations written for
all four lanes alike ((v_i - v_j) . r_ij as a difference first), and compiled with LLVM's
superword-level-parallelism (SLP) vectoriser, which Numba leaves off by default: a pair's
separation, its squared length, the damping's relative velocity and the scatter to j become
one AVX2 vector operation each instead of three scalar ones. ``Simulation._call`` runs them
for the MD calls on the sub-list (a packing), on padded copies of x, v and F. The padding
adds 0 to every sum, but r^2 and the damping sum their terms in another order, so results
differ from the (N, 3) kernels at round-off (tests/test_dynamics.py); the bench kernel ran
about 9 % faster at alpha = 1e-3 and 17 % at alpha = 0 (paired medians of an interleaved A/B,
``benchmarks/ab_engine.py``, docs/benchmarks.md). The (N, 3) layout stays for
everything else: with SLP the padded layout is what makes the vectors, and without it the
padded kernel is slower than the (N, 3) one (docs/benchmarks.md). The padded kernels also
take 1/r^2 beside the square root, a division of r^2 rather than of r, and 1/r as r (1/r^2):
the damping's term over r, -eta v_n / r = -eta (v_ij . r_ij) / r^2, then waits for neither
the square root nor a division after it, so each pair's chain of dependent operations is a
division shorter. The bench kernel ran faster in every interleaved A/B, by 6-9 % in the two
recorded ones, which the harness does not resolve better than about 10 % (docs/benchmarks.md);
results change at round-off.

Two loops skip work that cannot change anything: the pair loop passes over a particle whose row
of the half list is empty (its force is what the rows of other particles scatter to it; in a
dilute gas most rows are empty), and the drift loop of the Lees–Edwards kernels wraps each
particle into the box right after moving it (``box.wrap_one``) instead of a second pass over all
particles. In a gas at phi = 0.05 they took the kernel from 50 to 38 us per step
(docs/benchmarks.md, profile).

The convergence check ("at rest": max |F_i| < ftol and kinetic energy per particle < ketol) weighs
each particle's kinetic energy by ``kemask``: the caller excludes the rattlers of a solid
(``observables.Contacts``), which fly freely inside their cages and carry no force (see
``Simulation.relax``).
"""

from contextlib import contextmanager

import numpy as np
from numba import njit, types

from .box import le_offset, min_image, min_image_wrapped, wrap_one

# status codes returned by a kernel call (FREE: no pair interacts; never with check_every < 0;
# UNSTABLE: a particle moved more than half the skin in one step — the list could miss a
# contact and leapfrog is past its stability limit — raised before anything becomes NaN)
DONE, REBUILD, CONVERGED, FREE, NONFINITE, UNSTABLE = 0, 1, 2, 3, 4, 5

# layout of the float64 ``box`` array shared with the kernels (mutated in place)
B_L, B_GAMMA, B_T, B_L0, B_GAMMA0 = 0, 1, 2, 3, 4
# layout of the float64 ``par`` array (read only)
# (P_SKIN: the Verlet list's skin, which bounds a step, UNSTABLE; P_LSKIN: the skin of the list
# the kernel is handed, whose drift bound ends the call, REBUILD: the same list or a sub-list
# of it, ``Simulation.advance``)
(P_ALPHA, P_ETA, P_DT, P_GDOT, P_OMEGA, P_PTARGET, P_A, P_EDOTMAX, P_FTOL, P_KETOL, P_SKIN,
 P_RLIST, P_PTOL, P_LSKIN) = range(14)
NPAR = 14
# layout of the float64 ``out`` array (written by the kernel; O_VIRIAL and O_PRESSURE by the
# box-rate kernels only; O_DRIFT from the last exact displacement maximum, module docstring)
O_MAXF2, O_KE, O_VIRIAL, O_PRESSURE, O_NINTER, O_EDOT, O_DRIFT, O_MAXV2 = range(8)
NOUT = 8
# unsigned offsets of the flat (3 N) views the kernels index (module docstring); Numba freezes
# these globals as uint64 constants (a signed 1 added to a uint64 index would give a float)
ONE, TWO, THREE = np.uint64(1), np.uint64(2), np.uint64(3)
# LLVM fast-math flags of the hot kernels: no 'nnan'/'ninf', which would fold isfinite to True
KERNEL_FASTMATH = frozenset({"contract", "reassoc", "arcp", "afn", "nsz"})
# the unsheared, unrated kernels' bound on the largest displacement grows by this factor per
# step on top of the step itself, so that round-off cannot take it below the exact maximum
BOUND_SLACK = 1.0 + 1e-9

_cache = {}


def kernel(cohesive, damped, sheared, rated, padded=False):
    """The step kernel specialised to the given effects (see module docstring); ``padded``:
    the variant for (N, 4) arrays whose fourth column is zero, compiled with LLVM's SLP
    vectoriser (unsheared, unrated kernels only; module docstring, PADDED_SIGNATURE)."""
    if padded and (sheared or rated):
        raise ValueError("padded: only the unsheared, unrated kernels have a padded variant")
    key = (bool(cohesive), bool(damped), bool(sheared), bool(rated), bool(padded))
    if key not in _cache:
        _cache[key] = _make(*key)
    return _cache[key]


@contextmanager
def _slp_vectorize():
    """Compile with LLVM's superword-level-parallelism vectoriser, which Numba leaves off by
    default (``NUMBA_SLP_VECTORIZE``); under Numba's compiler lock, so that no other thread
    compiles while the setting is changed, and restored afterwards."""
    from numba.core import config
    from numba.core.compiler_lock import global_compiler_lock
    with global_compiler_lock:
        before = config.SLP_VECTORIZE
        config.SLP_VECTORIZE = 1
        try:
            yield
        finally:
            config.SLP_VECTORIZE = before


_F2, _F1, _I1 = types.float64[:, ::1], types.float64[::1], types.int64[::1]
# the one signature of a padded kernel, compiled eagerly (the vectoriser's setting must hold
# while it compiles; a call with other types raises instead of compiling a slower variant)
PADDED_SIGNATURE = (_F2, _F2, _F2, _F2, _I1, _I1, _I1, _F1, _F1, types.int64, types.int64,
                    _F1, _F1)


def _make(cohesive, damped, sheared, rated, padded):
    lanes = 4 if padded else 3  # components per particle in the arrays
    W = np.uint64(lanes)
    options = dict(cache=True, error_model="numpy", nogil=True, fastmath=set(KERNEL_FASTMATH))

    def run_steps(x, v, F, disp, start, nbr, mid, box, par, nsteps, check_every, out, kemask):
        N = x.shape[0]
        # flat views of the (N, lanes) C arrays: x[i, c] is xf[lanes i + c] with a constant
        # stride, where a 2-d index multiplies by each array's run-time row stride (module
        # docstring)
        xf = x.reshape(lanes * N)
        vf = v.reshape(lanes * N)
        Ff = F.reshape(lanes * N)
        df = disp.reshape(lanes * N)
        alpha = par[P_ALPHA]
        eta = par[P_ETA]
        dt = par[P_DT]
        d = 1.0 - alpha
        sig = 1.0 - 2.0 * alpha
        skin = par[P_SKIN]
        list_skin = par[P_LSKIN]
        r_list = par[P_RLIST]
        ftol2 = par[P_FTOL] * par[P_FTOL]
        maxd2 = 0.0
        for i in range(N):
            b = W * np.uint64(i)
            u2 = df[b] ** 2 + df[b + ONE] ** 2 + df[b + TWO] ** 2
            if u2 > maxd2:
                maxd2 = u2
        dbound = np.sqrt(maxd2)  # (the unsheared, unrated drift loop's bound)
        for n in range(nsteps):
            L = box[B_L]
            off = le_offset(L, box[B_GAMMA]) if sheared else 0.0
            gdot = 0.0
            if sheared:
                gdot = par[P_GDOT]
                if par[P_OMEGA] != 0.0:
                    gdot *= np.cos(par[P_OMEGA] * box[B_T])
            Ff[:] = 0.0
            virial = 0.0
            ninter = 0
            # the barostat needs edot before the damping forces: use the last step's value
            edot = out[O_EDOT] if rated else 0.0
            for i in range(N):
                k0 = np.uint64(start[i])
                k1 = np.uint64(start[i + 1])
                if k0 == k1:
                    continue  # an empty row (most of them in a gas): F[i] gets only scatters
                # the row's interior pairs [k0, kb), then its boundary pairs [kb, k1)
                # (``neighbours.split_rows``); with shear one segment of all of them
                kb = k1 if sheared else np.uint64(mid[i])
                bi = W * np.uint64(i)
                xi0 = xf[bi]
                xi1 = xf[bi + ONE]
                xi2 = xf[bi + TWO]
                xi3 = xf[bi + THREE] if padded else 0.0  # (the padding: zero)
                fx = 0.0
                fy = 0.0
                fz = 0.0
                fw = 0.0
                for seg in range(1 if sheared else 2):
                    for k in range(k0 if seg == 0 else kb, kb if seg == 0 else k1):
                        bj = W * np.uint64(nbr[k])  # unsigned: no wrap-around check per gather
                        dx = xi0 - xf[bj]
                        dy = xi1 - xf[bj + ONE]
                        dz = xi2 - xf[bj + TWO]
                        if sheared:
                            dx, dy, dz = min_image(dx, dy, dz, L, off)
                        elif seg == 1:  # a boundary pair: one conditional shift per axis
                            dx, dy, dz = min_image_wrapped(dx, dy, dz, L)
                        # (an interior pair's raw difference is its minimum image until the rebuild)
                        if padded:  # four lanes alike, which the SLP vectoriser packs
                            dw = xi3 - xf[bj + THREE]
                            r2 = (dx * dx + dy * dy) + (dz * dz + dw * dw)
                        else:
                            r2 = dx * dx + dy * dy + dz * dz
                        if cohesive:
                            if r2 >= 1.0:
                                continue
                        else:
                            if r2 >= d * d:
                                continue
                        r = np.sqrt(r2)
                        if padded:  # 1/r^2 beside the square root, not after it (docstring)
                            inv_r2 = 1.0 / r2
                            inv_r = r * inv_r2
                        else:
                            inv_r = 1.0 / r
                        ninter += 1
                        if cohesive:
                            f = sig - r if r < d else r - 1.0
                        else:
                            f = sig - r
                        if rated:  # the barostat's pressure (module docstring)
                            virial += f * r
                        if padded:
                            f *= inv_r  # f(r) / r; the damping adds its own term over r
                        if damped:
                            if r < d:
                                # (v_i - v_j) . r_ij as v_i . r_ij - v_j . r_ij: fewer scalar
                                # instructions and live registers than the difference first;
                                # padded, the difference first, one vector subtraction
                                if padded:
                                    rvd = (((vf[bi] - vf[bj]) * dx
                                            + (vf[bi + ONE] - vf[bj + ONE]) * dy)
                                           + ((vf[bi + TWO] - vf[bj + TWO]) * dz
                                              + (vf[bi + THREE] - vf[bj + THREE]) * dw))
                                else:
                                    rvd = ((vf[bi] * dx + vf[bi + ONE] * dy + vf[bi + TWO] * dz)
                                           - (vf[bj] * dx + vf[bj + ONE] * dy + vf[bj + TWO] * dz))
                                if sheared:
                                    rvd += gdot * dy * dx
                                if rated:
                                    rvd += edot * r2
                                if padded:  # -eta v_n / r, with v_n = rvd / r
                                    f -= eta * rvd * inv_r2
                                else:
                                    fd = -eta * rvd * inv_r
                                    if rated:
                                        virial += fd * r
                                    f += fd
                        if not padded:
                            f *= inv_r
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
            out[O_NINTER] = ninter
            if rated:
                out[O_VIRIAL] = virial
                if not np.isfinite(virial):
                    return n, NONFINITE
            check = check_every > 0 and n % check_every == 0
            if check or rated or ninter == 0:
                ke2 = 0.0
                kew = 0.0
                maxf2 = 0.0
                maxv2 = 0.0
                for i in range(N):
                    b = W * np.uint64(i)
                    v2 = vf[b] ** 2 + vf[b + ONE] ** 2 + vf[b + TWO] ** 2
                    ke2 += v2
                    kew += kemask[i] * v2
                    if v2 > maxv2:
                        maxv2 = v2
                    f2 = Ff[b] ** 2 + Ff[b + ONE] ** 2 + Ff[b + TWO] ** 2
                    if f2 > maxf2:
                        maxf2 = f2
                if not (np.isfinite(ke2) and np.isfinite(maxf2)):
                    return n, NONFINITE
                out[O_KE] = 0.5 * ke2
                out[O_MAXF2] = maxf2
                out[O_MAXV2] = maxv2
                if rated:
                    out[O_PRESSURE] = (ke2 + virial) / (3.0 * L * L * L)
                if check and maxf2 < ftol2 and 0.5 * kew < par[P_KETOL] * N:
                    if not rated or abs(out[O_PRESSURE] - par[P_PTARGET]) < par[P_PTOL]:
                        return n, CONVERGED
                if ninter == 0 and not sheared and not rated and check_every >= 0:
                    return n, FREE
            if rated:
                edot = (out[O_PRESSURE] - par[P_PTARGET]) / par[P_A]
                em = par[P_EDOTMAX]
                if edot > em:
                    edot = em
                elif edot < -em:
                    edot = -em
                out[O_EDOT] = edot
            # the box after the step, into which the drift loop wraps each particle it moves
            L_new = L * (1.0 + edot * dt) if rated else L
            gamma_new = box[B_GAMMA] + gdot * dt
            off_new = le_offset(L_new, gamma_new) if sheared else 0.0
            maxstep2 = 0.0
            nan = False  # a NaN step: non-finite forces (the unrated kernels sum no virial;
            # the unsheared, unrated drift loop sees it in su)
            if not sheared and not rated:
                # the kick and drift as one loop over the flat arrays, which LLVM vectorises,
                # with su, the sum of the squared moves: it bounds every particle's step
                # squared, and dbound + sqrt(su) every displacement. The exact maxima (by
                # the general loop's arithmetic) are taken only when a bound reaches its
                # limit, so the kernel decides as the general loop does (module docstring)
                su = 0.0
                for q in range(lanes * N):
                    vq = vf[q] + dt * Ff[q]
                    vf[q] = vq
                    uq = dt * vq
                    df[q] += uq
                    xf[q] += uq
                    su += uq * uq
                if not np.isfinite(su):
                    return n + 1, NONFINITE
                if su > 0.25 * skin * skin:
                    for i in range(N):
                        b = W * np.uint64(i)
                        ux = dt * vf[b]
                        uy = dt * vf[b + ONE]
                        uz = dt * vf[b + TWO]
                        step2 = ux * ux + uy * uy + uz * uz
                        if step2 > maxstep2:
                            maxstep2 = step2
                dbound = (dbound + np.sqrt(su)) * BOUND_SLACK
            else:
                for i in range(N):
                    b = W * np.uint64(i)
                    vx = vf[b] + dt * Ff[b]
                    vy = vf[b + ONE] + dt * Ff[b + ONE]
                    vz = vf[b + TWO] + dt * Ff[b + TWO]
                    if sheared:
                        vx -= dt * gdot * vf[b + ONE]
                    if rated:
                        vx -= dt * edot * vf[b]
                        vy -= dt * edot * vf[b + ONE]
                        vz -= dt * edot * vf[b + TWO]
                    vf[b] = vx
                    vf[b + ONE] = vy
                    vf[b + TWO] = vz
                    ux = dt * vx
                    uy = dt * vy
                    uz = dt * vz
                    step2 = ux * ux + uy * uy + uz * uz
                    if step2 > maxstep2:
                        maxstep2 = step2
                    elif not step2 <= maxstep2:
                        nan = True
                    df[b] += ux
                    df[b + ONE] += uy
                    df[b + TWO] += uz
                    u2 = df[b] ** 2 + df[b + ONE] ** 2 + df[b + TWO] ** 2
                    if u2 > maxd2:
                        maxd2 = u2
                    if sheared:
                        ux += dt * gdot * xf[b + ONE]
                    if rated:
                        ux += dt * edot * xf[b]
                        uy += dt * edot * xf[b + ONE]
                        uz += dt * edot * xf[b + TWO]
                    xf[b] += ux
                    xf[b + ONE] += uy
                    xf[b + TWO] += uz
                    if sheared:  # unsheared positions stay unwrapped until the rebuild (above)
                        wrap_one(x, i, L_new, off_new)
            if nan or not np.isfinite(maxstep2):
                return n + 1, NONFINITE
            if maxstep2 > 0.25 * skin * skin:
                return n + 1, UNSTABLE
            box[B_L] = L_new
            box[B_GAMMA] = gamma_new
            box[B_T] += dt
            lam = box[B_L] / box[B_L0]
            box_drift = (abs(lam - 1.0) + lam * abs(box[B_GAMMA] - box[B_GAMMA0])) * r_list
            if not sheared and not rated and 2.0 * dbound + box_drift >= list_skin:
                for i in range(N):  # the running maximum, as the general loop keeps it
                    b = W * np.uint64(i)
                    u2 = df[b] ** 2 + df[b + ONE] ** 2 + df[b + TWO] ** 2
                    if u2 > maxd2:
                        maxd2 = u2
                dbound = np.sqrt(maxd2)
            drift = 2.0 * np.sqrt(maxd2) + box_drift
            out[O_DRIFT] = drift
            if drift >= list_skin:
                return n + 1, REBUILD
        return nsteps, DONE

    if not padded:
        return njit(**options)(run_steps)
    with _slp_vectorize():
        return njit(PADDED_SIGNATURE, **options)(run_steps)


@njit(cache=True, nogil=True)
def free_flight_steps(x, v, start, nbr, L, dt, budget, kmax):
    """Whole steps that can be skipped exactly: no listed pair reaches r = ell_c at any of them.

    With no interacting pair, F = 0 and leapfrog moves every particle by dt v per step, so k steps
    are x += k dt v. k is the largest number of steps for which every listed pair stays at
    r >= 1 at each step boundary and no particle moves more than ``budget`` (what is left of half
    the skin), capped at kmax. Returns k >= 0.
    """
    N = x.shape[0]
    tmin = kmax * dt
    vmax2 = 0.0
    for i in range(N):
        v2 = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
        if v2 > vmax2:
            vmax2 = v2
    if vmax2 == 0.0:
        return kmax
    t_skin = budget / np.sqrt(vmax2)
    if t_skin < tmin:
        tmin = t_skin
    for i in range(N):
        for kk in range(start[i], start[i + 1]):
            j = nbr[kk]
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            dx -= np.floor(dx / L + 0.5) * L
            dy -= np.floor(dy / L + 0.5) * L
            dz -= np.floor(dz / L + 0.5) * L
            wx = v[i, 0] - v[j, 0]
            wy = v[i, 1] - v[j, 1]
            wz = v[i, 2] - v[j, 2]
            a = wx * wx + wy * wy + wz * wz
            b = dx * wx + dy * wy + dz * wz
            c = dx * dx + dy * dy + dz * dz - 1.0
            if a == 0.0 or b >= 0.0:
                continue  # not approaching
            disc = b * b - a * c
            if disc < 0.0:
                continue  # misses
            t = (-b - np.sqrt(disc)) / a
            if t < tmin:
                tmin = t
    if tmin <= 0.0:
        return 0
    k = int(np.floor(tmin / dt * (1.0 - 1e-9)))
    if k > kmax:
        k = kmax
    return max(k, 0)
