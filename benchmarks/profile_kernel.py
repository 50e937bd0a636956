"""Where the time of a step and of a protocol state goes (issue 10, "Profile").

    python benchmarks/profile_kernel.py               # N = 4000, phi = 0.66, alpha 0 and 1e-3
    python benchmarks/profile_kernel.py --pyspy       # plus py-spy profiles of a bench run and
                                                      # of protocol windows (Python-level split)

Numba kernels cannot be profiled line by line, so the step is split into its phases by timing
copies of the kernel's loops (``_zero``, ``_pairs``, ``_pairs_geometry``, ``_integrate``), each
over the same number of repetitions as the full kernel, on the same configuration and neighbour
list. Their sum is compared with the full kernel. The same split is made for a dilute gas
(``gas_configuration``). The copies are the unsheared, unrated kernel's loops as of commit
ab74467 (2-d indices, one loop per row with the virial sum, a drift loop that wraps each
particle); the kernel has changed since (flat indices in 7a26110; no virial, split rows and
a vectorised drift in 6dce949 and e5bb400), so the phases price that older kernel, while
"full kernel" and ``Simulation.advance`` time the current one (docs/benchmarks.md).

Also timed: the full kernel called directly vs ``Simulation.advance`` (the Python wrapper with
its energy-drift monitor), the fixed cost of one kernel call (dispatch, N = 2), a Verlet-list
rebuild (``neighbours.build``) in units of steps, the per-state measurements
(``protocols.measure_state``, ``contacts``, ``Simulation.energy``, the linear-response G), and
the kernel rate with the particles relabelled in cell order (a locality experiment).
Times are best of ``--repeats`` of the thread's CPU time (the machine is shared; see
``_common``), with the wall time and load beside them.
"""

import argparse
import collections
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

from engine.box import min_image_wrapped, wrap_one  # noqa: E402
from engine.integrate import KERNEL_FASTMATH  # noqa: E402

FM = set(KERNEL_FASTMATH)  # the engine kernels' flags (engine/integrate.py)


# --- phase copies of the unsheared, unrated kernel (engine/integrate.py) -------------------------

@njit(cache=True)
def _zero(F, reps):
    s = 0.0
    for k in range(reps):
        F[k % F.shape[0], 0] = 1.0  # keep LLVM from hoisting the repeated zeroing
        F[:, :] = 0.0
        s += F[(7 * k) % F.shape[0], 1]
    return s


@njit(cache=True, error_model="numpy", fastmath=FM)
def _pairs_variant(x, v, F, start, nbr, L, alpha, eta, reps, min_image, virial_on, newton):
    """``_pairs`` for alpha > 0 with parts switched off, to price them (timing only: without
    the minimum image, pairs across the boundary get wrong forces). ``newton`` False expects a
    full list (each pair twice) and writes only F[i]."""
    N = x.shape[0]
    d = 1.0 - alpha
    sig = 1.0 - 2.0 * alpha
    virial = 0.0
    for _ in range(reps):
        for i in range(N):
            xi0 = x[i, 0]
            xi1 = x[i, 1]
            xi2 = x[i, 2]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for k in range(np.uint64(start[i]), np.uint64(start[i + 1])):
                j = np.uint64(nbr[k])
                dx = xi0 - x[j, 0]
                dy = xi1 - x[j, 1]
                dz = xi2 - x[j, 2]
                if min_image:
                    dx, dy, dz = min_image_wrapped(dx, dy, dz, L)
                r2 = dx * dx + dy * dy + dz * dz
                if r2 >= 1.0:
                    continue
                r = np.sqrt(r2)
                inv_r = 1.0 / r
                f = sig - r if r < d else r - 1.0
                if virial_on:
                    virial += f * r
                if r < d:
                    rvx = v[i, 0] - v[j, 0]
                    rvy = v[i, 1] - v[j, 1]
                    rvz = v[i, 2] - v[j, 2]
                    fd = -eta * (rvx * dx + rvy * dy + rvz * dz) * inv_r
                    if virial_on:
                        virial += fd * r
                    f += fd
                f *= inv_r
                fx += f * dx
                fy += f * dy
                fz += f * dz
                if newton:
                    F[j, 0] -= f * dx
                    F[j, 1] -= f * dy
                    F[j, 2] -= f * dz
            F[i, 0] += fx
            F[i, 1] += fy
            F[i, 2] += fz
    return virial


def full_list(start, nbr):
    """The full CSR list (each pair under both particles) of a half list."""
    N = start.size - 1
    i = np.repeat(np.arange(N), np.diff(start))
    a = np.concatenate([i, nbr])
    b = np.concatenate([nbr, i])
    order = np.lexsort((b, a))
    a, b = a[order], b[order]
    fstart = np.zeros(N + 1, np.int64)
    np.add.at(fstart, a + 1, 1)
    return np.cumsum(fstart), b.astype(np.int64)


def _make_pairs(branch_free):
    """The pair loop, specialised at compile time (closure constant, as ``engine.integrate``).

    ``branch_free`` False: the kernel's loop (minimum image of the boundary pairs only, by one
    conditional shift, ``neighbours.split_rows``; a branch at the cutoff, force law, damping,
    both sides). True: an experiment (commit 42993e5, reverted):
    ``rint`` minimum image, every listed pair evaluated and pairs beyond the cutoff zeroed by a
    select instead of the branch.
    """
    @njit(cache=True, error_model="numpy", fastmath=FM)
    def pairs(x, v, F, start, nbr, mid, L, alpha, eta, cohesive, damped, reps):
        N = x.shape[0]
        d = 1.0 - alpha
        sig = 1.0 - 2.0 * alpha
        invL = 1.0 / L
        cut2 = 1.0 if cohesive else d * d
        virial = 0.0
        for _ in range(reps):
            for i in range(N):
                k0 = np.uint64(start[i])
                k1 = np.uint64(start[i + 1])
                if k0 == k1:
                    continue
                kb = np.uint64(mid[i])
                xi0 = x[i, 0]
                xi1 = x[i, 1]
                xi2 = x[i, 2]
                fx = 0.0
                fy = 0.0
                fz = 0.0
                for k in range(k0, k1):
                    j = np.uint64(nbr[k])
                    dx = xi0 - x[j, 0]
                    dy = xi1 - x[j, 1]
                    dz = xi2 - x[j, 2]
                    if branch_free:
                        dx -= L * np.rint(dx * invL)
                        dy -= L * np.rint(dy * invL)
                        dz -= L * np.rint(dz * invL)
                    elif k >= kb:  # boundary pairs only, as the kernel
                        dx, dy, dz = min_image_wrapped(dx, dy, dz, L)
                    r2 = dx * dx + dy * dy + dz * dz
                    inside = r2 < cut2
                    if not branch_free and not inside:
                        continue
                    r = np.sqrt(r2)
                    inv_r = 1.0 / r
                    if cohesive:
                        f = sig - r if r < d else r - 1.0
                    else:
                        f = sig - r
                    if branch_free:
                        if damped:
                            rvx = v[i, 0] - v[j, 0]
                            rvy = v[i, 1] - v[j, 1]
                            rvz = v[i, 2] - v[j, 2]
                            fd = -eta * (rvx * dx + rvy * dy + rvz * dz) * inv_r
                            if cohesive:
                                fd = fd if r < d else 0.0
                            f += fd
                        f = f if inside else 0.0
                        virial += f * r
                    else:
                        virial += f * r
                        if damped and r < d:
                            rvx = v[i, 0] - v[j, 0]
                            rvy = v[i, 1] - v[j, 1]
                            rvz = v[i, 2] - v[j, 2]
                            fd = -eta * (rvx * dx + rvy * dy + rvz * dz) * inv_r
                            virial += fd * r
                            f += fd
                    f *= inv_r
                    fx += f * dx
                    fy += f * dy
                    fz += f * dz
                    F[j, 0] -= f * dx
                    F[j, 1] -= f * dy
                    F[j, 2] -= f * dz
                F[i, 0] += fx
                F[i, 1] += fy
                F[i, 2] += fz
        return virial

    return pairs


_pairs = _make_pairs(False)
_pairs_branch_free = _make_pairs(True)


@njit(cache=True, fastmath=FM)
def _pairs_geometry(x, start, nbr, L, reps):
    """Only the list traversal and the distances (no force, no scatter): the memory cost."""
    N = x.shape[0]
    n_in = 0
    for _ in range(reps):
        for i in range(N):
            xi0 = x[i, 0]
            xi1 = x[i, 1]
            xi2 = x[i, 2]
            for k in range(np.uint64(start[i]), np.uint64(start[i + 1])):
                j = np.uint64(nbr[k])
                dx, dy, dz = min_image_wrapped(xi0 - x[j, 0], xi1 - x[j, 1], xi2 - x[j, 2], L)
                if dx * dx + dy * dy + dz * dz < 1.0:
                    n_in += 1
    return n_in


@njit(cache=True, fastmath=FM)
def _integrate(x, v, F, disp, dt, L, reps):
    """Leapfrog kick and drift with the displacement bookkeeping and the wrap, F fixed."""
    N = x.shape[0]
    maxd2 = 0.0
    maxstep2 = 0.0
    for _ in range(reps):
        for i in range(N):
            vx = v[i, 0] + dt * F[i, 0]
            vy = v[i, 1] + dt * F[i, 1]
            vz = v[i, 2] + dt * F[i, 2]
            v[i, 0] = vx
            v[i, 1] = vy
            v[i, 2] = vz
            ux = dt * vx
            uy = dt * vy
            uz = dt * vz
            step2 = ux * ux + uy * uy + uz * uz
            if step2 > maxstep2:
                maxstep2 = step2
            disp[i, 0] += ux
            disp[i, 1] += uy
            disp[i, 2] += uz
            u2 = disp[i, 0] ** 2 + disp[i, 1] ** 2 + disp[i, 2] ** 2
            if u2 > maxd2:
                maxd2 = u2
            x[i, 0] += ux
            x[i, 1] += uy
            x[i, 2] += uz
            wrap_one(x, i, L, 0.0)
    return maxd2 + maxstep2


# --- timing helpers ---------------------------------------------------------------------------

def gas_configuration(N, phi=0.05, alpha=0.001, v_rms=1e-4, seed=1):
    """A dilute gas: ``engine.random_packing`` at phi = 0.05 (no pair within d, 0.07 listed
    pairs per particle) with random velocities of rms ``v_rms`` per component, like the gas
    states of the seed's compression below phi ~ 0.15, where a state is T_R of moving gas.
    It is the lighter case: at alpha > 0 the protocol's own gas at the same phi has formed
    cohesive clusters (``protocol_end_to_end.py``'s ladder state at phi = 0.05) and lists
    several times more pairs per particle, so its MD steps cost more."""
    import engine
    pk = engine.random_packing(N, phi, seed, alpha)
    v = np.random.default_rng(seed).normal(0.0, v_rms, (N, 3))
    return engine.Packing(pk.positions, pk.L, alpha, 0.0, v - v.mean(axis=0))


def timed(fn, repeats):
    """(best CPU s, best wall s) of ``fn()`` over ``repeats`` calls."""
    cpu, wall = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.thread_time()
        fn()
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall)


def kernel_phases(pk, steps, repeats):
    """Per-step cost of each phase and of the full kernel (module docstring)."""
    from engine import integrate as ig
    from engine.simulation import Simulation
    sim = Simulation(pk, eta=1.0, dt=0.05)
    cohesive, damped = pk.alpha > 0, True
    run = ig.kernel(cohesive, damped, False, False)
    par = sim._par()
    N = pk.N
    x0, v0 = sim.x.copy(), sim.v.copy()

    def full():
        x, v, F, disp = x0.copy(), v0.copy(), np.zeros_like(x0), np.zeros_like(x0)
        box = sim.box.copy()
        n, status = run(x, v, F, disp, sim.start, sim.nbr, sim.mid, box, par, steps, 0,
                        sim.out, sim.kemask)
        assert n == steps, (n, status)

    def advance():
        s = Simulation(pk, eta=1.0, dt=0.05)
        s.advance(steps)

    F = np.zeros_like(x0)
    xs, vs, ds = x0.copy(), v0.copy(), np.zeros_like(x0)
    # warm up (compile or load from cache)
    _zero(F, 1)
    _pairs(x0, v0, F, sim.start, sim.nbr, sim.mid, sim.L, pk.alpha, 1.0, cohesive, damped, 1)
    _pairs_branch_free(x0, v0, F, sim.start, sim.nbr, sim.mid, sim.L, pk.alpha, 1.0, cohesive,
                       damped, 1)
    _pairs_geometry(x0, sim.start, sim.nbr, sim.L, 1)
    _integrate(xs, vs, F, ds, 0.05, sim.L, 1)
    full()
    F[:] = 0.0
    _pairs(x0, v0, F, sim.start, sim.nbr, sim.mid, sim.L, pk.alpha, 1.0, cohesive, damped, 1)
    Fstep = F.copy()
    res = {}
    with C.Load() as ld:
        res["full_kernel"] = timed(full, repeats)
        res["Simulation.advance"] = timed(advance, repeats)
        res["zero_F"] = timed(lambda: _zero(F, steps), repeats)
        res["pair_forces"] = timed(lambda: _pairs(x0, v0, F, sim.start, sim.nbr, sim.mid, sim.L,
                                                  pk.alpha, 1.0, cohesive, damped, steps),
                                   repeats)
        res["pair_forces, branch-free select (tried, reverted)"] = timed(
            lambda: _pairs_branch_free(x0, v0, F, sim.start, sim.nbr, sim.mid, sim.L, pk.alpha,
                                       1.0, cohesive, damped, steps), repeats)
        res["pair_list_traversal"] = timed(lambda: _pairs_geometry(x0, sim.start, sim.nbr,
                                                                   sim.L, steps), repeats)
        # the integration with a tiny force so that nothing drifts far over the repetitions
        Ftiny = 1e-9 * Fstep
        res["integrate"] = timed(lambda: _integrate(xs, np.zeros_like(v0), Ftiny, ds, 0.05,
                                                    sim.L, steps), repeats)
        if cohesive:
            a, L = pk.alpha, sim.L
            fs, fn = full_list(sim.start, sim.nbr)
            for name, args in (("variant: as kernel", (sim.start, sim.nbr, True, True, True)),
                               ("variant: no minimum image", (sim.start, sim.nbr, False, True,
                                                              True)),
                               ("variant: no virial sum", (sim.start, sim.nbr, True, False,
                                                           True)),
                               ("variant: full list, no scatter to j", (fs, fn, True, True,
                                                                        False))):
                st, nb, mi, vi, nw = args
                _pairs_variant(x0, v0, F, st, nb, L, a, 1.0, 1, mi, vi, nw)
                res[name] = timed(lambda: _pairs_variant(x0, v0, F, st, nb, L, a, 1.0, steps,
                                                         mi, vi, nw), repeats)
    per_step = {k: {"cpu_us": 1e6 * c / steps, "wall_us": 1e6 * w / steps}
                for k, (c, w) in res.items()}
    parts = ("zero_F", "pair_forces", "integrate")
    total = sum(per_step[k]["cpu_us"] for k in parts)
    full_us = per_step["full_kernel"]["cpu_us"]
    geo = per_step["pair_list_traversal"]["cpu_us"]
    nlist = int(sim.nbr.size)
    ninter = int(_pairs_geometry(x0, sim.start, sim.nbr, sim.L, 1))
    return {"N": N, "alpha": pk.alpha, "steps": steps, "repeats": repeats, **ld.record,
            "per_step": per_step,
            "fraction_of_full_kernel": {k: per_step[k]["cpu_us"] / full_us for k in parts},
            "sum_of_parts_over_full": total / full_us,
            "pair_list_traversal_over_pair_forces": geo / per_step["pair_forces"]["cpu_us"],
            "advance_overhead_fraction": per_step["Simulation.advance"]["cpu_us"] / full_us - 1,
            "atom_steps_per_cpu_s_kernel": N / (full_us * 1e-6),
            "atom_steps_per_cpu_s_advance": N / (per_step["Simulation.advance"]["cpu_us"] * 1e-6),
            "list_pairs_per_particle": nlist / N,
            "pairs_within_ell_c_per_particle": ninter / N,
            "ns_per_listed_pair_per_step": 1e3 * per_step["pair_forces"]["cpu_us"] / nlist}


def call_overhead(repeats=5, calls=2000):
    """Fixed cost of one kernel call and of one ``Simulation.advance`` call (N = 2, 1 step)."""
    import engine
    from engine import integrate as ig
    from engine.simulation import Simulation
    pk = engine.Packing(np.array([[1.0, 1.0, 1.0], [3.0, 3.0, 3.0]]), 10.0, 0.001, 0.0,
                        np.array([[1e-3, 0, 0], [-1e-3, 0, 0]]))
    sim = Simulation(pk)
    run = ig.kernel(True, True, False, False)
    par = sim._par()
    args = (sim.x, sim.v, sim.F, sim.disp, sim.start, sim.nbr, sim.mid, sim.box, par, 1, -1,
            sim.out, sim.kemask)
    run(*args)

    def kern():
        for _ in range(calls):
            run(*args)

    def adv():
        for _ in range(calls // 10):
            sim.advance(1)

    ck, _ = timed(kern, repeats)
    ca, _ = timed(adv, repeats)
    return {"kernel_call_us": 1e6 * ck / calls, "advance_call_us": 1e6 * ca / (calls // 10)}


def rebuild_cost(pk, repeats):
    from engine import neighbours
    from engine.simulation import Simulation
    sim = Simulation(pk)
    time.sleep(0.01)  # after a pause, as the kernels (engine.simulation.PAUSE_S)
    # a build is a few ms: many repeats, so that the best is not a slow interval of the VM
    c, w = timed(lambda: neighbours.build(sim.x, sim.L, 0.0, sim.r_list), max(repeats, 30))
    return {"rebuild_ms_cpu": 1e3 * c, "rebuild_ms_wall": 1e3 * w}


def fire_cost(pk, steps, repeats):
    """FIRE steps as ``Simulation.minimize`` runs them (``minimize.padded_fire_steps`` on the
    padded copies of the arrays, ``Simulation._padded``; elastic forces and the FIRE update) on
    the same configuration from rest, force_tol 0 so that none stops early: µs per step, best
    CPU. (On the whole Verlet list, not on ``minimize``'s sub-list.)"""
    from engine.minimize import padded_fire_steps
    from engine.simulation import FIRE_DT_MAX, Simulation
    fire_steps = padded_fire_steps()

    def go():
        sim = Simulation(pk.with_(velocities=None))
        x, v, F, disp = sim._padded()
        args = (sim.start, sim.nbr, sim.mid, float(sim.L), float(sim.gamma), float(sim.alpha))
        state = np.array([sim.dt, FIRE_DT_MAX, 0.1, 0.0, 0.0])
        fire_steps(x, v, F, disp, *args, state, 0.0, sim.skin, 5, 1e30)  # warmed
        t0 = time.thread_time()
        n, _ = fire_steps(x, v, F, disp, *args, state, 0.0, sim.skin, steps, 1e30)
        return (time.thread_time() - t0) / n

    best = min(go() for _ in range(repeats))
    return {"us_per_step": 1e6 * best, "ns_per_atom_step": 1e9 * best / pk.N}


def measurement_costs(pk, repeats):
    """Per-state measurement costs on a relaxed configuration (ms, best CPU)."""
    from engine import protocols
    from engine.observables import contacts, pairs_within_cutoff
    from engine.simulation import Simulation
    from engine.elasticity import shear_modulus_details
    sim = Simulation(pk.with_(velocities=None))
    out = {}
    out["measure_state"] = timed(lambda: protocols.measure_state(sim, 1.0), repeats)
    out["pairs_within_cutoff"] = timed(lambda: pairs_within_cutoff(sim.packing()), repeats)
    out["contacts"] = timed(lambda: contacts(sim.packing()), repeats)
    out["Simulation.contacts (from the Verlet list)"] = timed(sim.contacts, repeats)
    out["update_kemask"] = timed(sim.update_kemask, repeats)
    out["Simulation.energy (drift monitor)"] = timed(sim.energy, repeats)
    out["rebuild+forces_now"] = timed(lambda: (sim.rebuild(), sim._forces_now()), repeats)
    out["G linear_response"] = timed(
        lambda: shear_modulus_details(sim.packing(), "linear_response",
                                      equilibrium_tol=None), max(1, repeats // 2))
    return {k: {"ms_cpu": 1e3 * c, "ms_wall": 1e3 * w} for k, (c, w) in out.items()}


def skin_experiment(pk, steps, repeats, skins=(0.05, 0.1, 0.2, 0.3)):
    """Kernel rate and rebuilds vs the Verlet skin on this (nearly static) configuration."""
    from engine.simulation import Simulation
    out = {}
    for skin in skins:
        Simulation(pk, skin=skin).advance(10)
        sims = []

        def go():
            s = Simulation(pk, skin=skin)
            s.advance(steps)
            sims.append(s)
        c, w = timed(go, repeats)
        out[str(skin)] = {"atom_steps_per_cpu_s": pk.N * steps / c,
                          "atom_steps_per_s": pk.N * steps / w,
                          "list_pairs_per_particle": sims[-1].nbr.size / pk.N,
                          "rebuilds": sims[-1].n_builds - 1}
    return out


def cell_order(pk, h=1.2):
    """A permutation listing particles cell by cell (cells of side ~h, lexicographic)."""
    n = max(1, int(pk.L / h))
    c = np.minimum((pk.positions / pk.L * n).astype(int), n - 1)
    return np.lexsort((c[:, 2], c[:, 1], c[:, 0]))


def morton_order(pk, bits=10):
    n = 1 << bits
    c = np.minimum((pk.positions / pk.L * n).astype(np.uint64), n - 1)
    code = np.zeros(pk.N, np.uint64)
    for b in range(bits):
        for a in range(3):
            code |= ((c[:, a] >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + a)
    return np.argsort(code, kind="stable")


def ordering_experiment(pk, steps, repeats):
    from engine.simulation import Simulation
    out = {}
    for name, order in (("as_given", np.arange(pk.N)), ("cell_lexicographic", cell_order(pk)),
                        ("morton", morton_order(pk)),
                        ("random", np.random.default_rng(0).permutation(pk.N))):
        q = pk.relabelled(order)
        Simulation(q).advance(10)
        c, w = timed(lambda: Simulation(q).advance(steps), repeats)
        out[name] = {"atom_steps_per_cpu_s": pk.N * steps / c,
                     "atom_steps_per_s": pk.N * steps / w}
    return out


# --- py-spy -------------------------------------------------------------------------------------

def _fname(frame):
    """'func (path:line)' -> ('func (path)', 'func (path:line)')."""
    name, _, rest = frame.partition(" (")
    path = rest.rstrip(")")
    return f"{name} ({path.rsplit(':', 1)[0]})", f"{name} ({path})"


def pyspy(target_args, root=None, rate=200):
    """Run ``python target_args`` under py-spy (raw stacks); sample shares per function.

    With ``root`` (a function name) only the samples under it count, so that imports and set-up
    do not dilute the profile: ``inclusive`` (any frame of the function on the stack) and
    ``self_lines`` (the innermost Python line, i.e. where a Numba kernel was called from).
    """
    exe = Path(sys.prefix) / "bin" / "py-spy"
    if not exe.exists():
        return {"error": "py-spy not installed (pip install py-spy)"}
    with tempfile.TemporaryDirectory() as td:
        raw = Path(td) / "raw.txt"
        cmd = [str(exe), "record", "-r", str(rate), "-f", "raw", "-o", str(raw), "--",
               sys.executable, *target_args]
        p = subprocess.run(cmd, capture_output=True, text=True, env=C.single_thread_env())
        if not raw.exists():
            return {"error": p.stderr[-2000:]}
        lines = raw.read_text().splitlines()
    total = inside = 0
    incl = collections.Counter()
    leaf = collections.Counter()
    for line in lines:
        stack, _, n = line.rpartition(" ")
        n = int(n)
        total += n
        frames = [f for f in stack.split(";") if " (" in f]
        if root is not None:
            idx = [k for k, f in enumerate(frames) if f.startswith(root + " (")]
            if not idx:
                continue
            frames = frames[idx[0]:]
        inside += n
        for name in {_fname(f)[0] for f in frames}:
            incl[name] += n
        if frames:
            leaf[_fname(frames[-1])[1]] += n
    if inside == 0:
        return {"samples": total, "error": f"no samples under {root}"}
    return {"samples": total, "root": root, "root_samples": inside,
            "inclusive": [(k, round(v / inside, 4)) for k, v in incl.most_common(30)],
            "self_lines": [(k, round(v / inside, 4)) for k, v in leaf.most_common(20)]}


PYSPY_WINDOW = """
import sys
sys.path.insert(0, {here!r})
import _common as C
import protocol_end_to_end as P
pk = C.load_packing({path!r})
spec = P.make_spec(pk.N, pk.alpha, {mode!r})
P.window(pk, spec, {branch!r}, {phi0!r}, 0, {states})
"""

PYSPY_BENCH = """
import sys
sys.path.insert(0, {here!r})
import _common as C
from engine.simulation import Simulation
pk = C.load_packing({path!r})
Simulation(pk).advance(10)
for _ in range(3):
    Simulation(pk).advance({steps})
"""


def pyspy_profiles(N, alpha, states=6):
    import protocol_end_to_end as P
    here = str(Path(__file__).resolve().parent)
    out = {}
    C.bench_configuration(N, 0.66, alpha)
    bench_path = C.bench_config_path(N, 0.66, alpha)
    with tempfile.TemporaryDirectory() as td:
        script = Path(td) / "bench.py"
        script.write_text(PYSPY_BENCH.format(here=here, path=str(bench_path), steps=2000))
        out["bench_advance"] = pyspy([str(script)], root="Simulation.advance")
        lad = P.ladder_dir(N, alpha, 0.002)
        for branch, phi0, mode in (("compression", 0.30, "fixed"), ("compression", 0.64, "fixed"),
                                   ("compression", 0.64, "converged"),
                                   ("compression", 0.64, "converged:fire"),
                                   ("compression", 0.55, "converged"),
                                   ("compression", 0.55, "converged:fire")):
            path = lad / f"{branch}_{phi0:.4f}.npz"
            if not path.exists():
                out[f"window {branch} {phi0} {mode}"] = {"error": f"{path} missing: run "
                                                         "protocol_end_to_end.py first"}
                continue
            script = Path(td) / "win.py"
            script.write_text(PYSPY_WINDOW.format(here=here, path=str(path), mode=mode,
                                                  branch=branch, phi0=phi0, states=states))
            out[f"window {branch} {phi0} {mode}"] = pyspy([str(script)], root="window")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=4000)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--alpha", type=float, action="append")
    ap.add_argument("--pyspy", action="store_true")
    ap.add_argument("--pyspy-only", action="store_true")
    ap.add_argument("--json")
    ns = ap.parse_args(argv)
    alphas = tuple(ns.alpha or (0.0, 0.001))
    out = {"machine": C.machine(), "provenance": C.provenance(), "command": " ".join(sys.argv)}
    if not ns.pyspy_only:
        out["call_overhead"] = call_overhead()
        out["gas"] = kernel_phases(gas_configuration(ns.N), ns.steps, ns.repeats)
        for a in alphas:
            pk = C.bench_configuration(ns.N, 0.66, a)
            out[f"alpha={a}"] = {
                "phases": kernel_phases(pk, ns.steps, ns.repeats),
                "rebuild": rebuild_cost(pk, ns.repeats),
                "fire": fire_cost(pk, ns.steps, ns.repeats),
                "measurements": measurement_costs(pk, ns.repeats),
                "ordering": ordering_experiment(pk, ns.steps, max(3, ns.repeats // 2)),
                "skin": skin_experiment(pk, 2 * ns.steps, max(3, ns.repeats // 2)),
            }
    if ns.pyspy or ns.pyspy_only:
        out["pyspy"] = {}
        for a in alphas:
            out["pyspy"][f"alpha={a}"] = pyspy_profiles(ns.N, a)
            C.dump(out["pyspy"][f"alpha={a}"], C.OUT / f"pyspy_a{a}.json")
    out["load_at_end"] = C.loadavg()
    path = ns.json or C.OUT / f"profile_N{ns.N}.json"
    print(C.dump(out, path))
    return 0


if __name__ == "__main__":
    sys.exit(main())
