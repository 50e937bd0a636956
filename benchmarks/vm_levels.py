"""What the VM's slow level slows down: the engine's MD steps against plain loops, alternately.

    python benchmarks/vm_levels.py --rounds 40 --json results/bench/vm_levels.json
    python benchmarks/report.py vm_levels
    python benchmarks/vm_levels.py --rounds 1500 --scale 0.125 --json results/bench/vm_levels_s26.json

(``--scale``: every job's work times this, rounded to whole steps or passes, for short rounds
that fit inside the slow spells; at 0.125 the chains make 6 passes instead of 50.)

On the project's VMs the same kernel call on the same arrays runs at one of two levels, up to
~1.9x apart, switching within seconds (docs/benchmarks.md, top). This script asks which code
the slow level hits. Each round times, one after the other, on one thread (CPU time of the
thread, so that a sleep or a preemption is not counted):

- ``md_N4000``: ``Simulation.advance(2000)`` on the bench configuration (``jamsweep bench``'s:
  N = 4000, phi = 0.66, alpha = 1e-3, eta = 1, dt = 0.05), whose arrays outgrow the 512 KB L2
  of the EPYC VM's core (since 2026-12-22 one Simulation advanced on from round to round;
  before, a new one from the configuration each round, its neighbour list's build included);
- ``md_N1000``: the same at N = 1000 (8000 steps, the same atom-steps), whose arrays fit in L2;
- ``gather``: a flat loop that gathers a random element, takes 1/sqrt of it and adds it back
  (as the pair loop gathers x_j, takes 1/r and scatters to F_j, but one load and one store per
  iteration and no nested loop);
- ``fma``: four independent chains of fused multiply-adds (the core's arithmetic alone);
- ``chain_far`` and ``chain_near``: the same work, for each of 16000 gathered elements a chain
  of 12 dependent links y <- 1/sqrt(y/2 + 1) + 1/2 (a multiply-add, a square root, a division
  and an add, as in a pair's chain), added back into the element. ``chain_far`` runs one
  element's chain after another: the chains are independent, but the core overlaps them only
  as far as its out-of-order window reaches down the instruction stream, some 50 instructions
  per chain (on the EPYC VM it runs at about 0.7 of ``chain_near``'s rate at the fast level).
  ``chain_near`` interleaves four elements' chains link by link, so the independent work lies
  a few instructions apart. A slow level that shrank the window (as a busy SMT sibling does on
  cores that split it between two threads) would slow ``chain_far`` more than ``chain_near``;
  one that slowed the square root and division units, or the clock, would slow both alike.

The rounds are split at the median of ``md_N4000``'s time (the first ``--N``'s) into the
engine's fast and slow halves, and every job's median time is given per half with their ratio:
a job that the slow level does not touch has a ratio near 1 whichever level the engine met.
report.py also sets the rounds where ``md_N4000`` ran below the issue's 30 M atom-steps/s
against the others, job by job.
"""

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

ALPHA, PHI, ATOM_STEPS = 0.001, 0.66, 8_000_000
GATHER_N, GATHER_REPS = 16000, 1000
FMA_ITERS = 25_000_000
CHAIN_REPS = 50
NS = (4000, 1000)  # the engine's N; the first is the reference whose level splits the rounds


@njit(cache=True, fastmath=True)
def gather(x, idx, out, reps):
    """out[j] += 1/sqrt(x[j] + 1) for j = idx[i], ``reps`` passes."""
    for _ in range(reps):
        for i in range(idx.size):
            j = idx[i]
            out[j] += 1.0 / np.sqrt(x[j] + 1.0)


@njit(cache=True)
def fma(n):
    """Four independent chains a <- 0.999999 a + 1e-7, ``n`` steps each."""
    a, b, c, d = 1.0, 1.1, 1.2, 1.3
    for _ in range(n):
        a = a * 0.999999 + 1e-7
        b = b * 0.999999 + 1e-7
        c = c * 0.999999 + 1e-7
        d = d * 0.999999 + 1e-7
    return a + b + c + d


CHAIN_DEPTH = 12  # the links of each element's chain (chain_far, chain_near)


@njit(cache=True)
def chain_far(x, idx, out, reps):
    """For j = idx[i], one after another: CHAIN_DEPTH links y <- 1/sqrt(y/2 + 1) + 1/2 from
    y = x[j], then out[j] += y; ``reps`` passes."""
    for _ in range(reps):
        for i in range(idx.size):
            j = idx[i]
            y = x[j]
            for _k in range(CHAIN_DEPTH):
                y = 1.0 / np.sqrt(y * 0.5 + 1.0) + 0.5
            out[j] += y


@njit(cache=True)
def chain_near(x, idx, out, reps):
    """``chain_far``'s work with four elements' chains interleaved link by link (idx.size a
    multiple of 4)."""
    if idx.size % 4:
        raise ValueError("chain_near: idx.size must be a multiple of 4")
    for _ in range(reps):
        for i in range(0, idx.size, 4):
            j0, j1, j2, j3 = idx[i], idx[i + 1], idx[i + 2], idx[i + 3]
            y0, y1, y2, y3 = x[j0], x[j1], x[j2], x[j3]
            for _k in range(CHAIN_DEPTH):
                y0 = 1.0 / np.sqrt(y0 * 0.5 + 1.0) + 0.5
                y1 = 1.0 / np.sqrt(y1 * 0.5 + 1.0) + 0.5
                y2 = 1.0 / np.sqrt(y2 * 0.5 + 1.0) + 0.5
                y3 = 1.0 / np.sqrt(y3 * 0.5 + 1.0) + 0.5
            out[j0] += y0
            out[j1] += y1
            out[j2] += y2
            out[j3] += y3


def jobs(Ns=NS, scale=1.0):
    """name -> (zero-argument callable, atom-steps or None) of the jobs timed each round, each
    ``scale`` times its work."""
    from engine.simulation import Simulation
    def n(work):
        return max(1, round(scale * work))
    out = {}
    for N in Ns:
        sim = Simulation(C.bench_configuration(N, PHI, ALPHA), eta=1.0, dt=0.05)
        sim.advance(10)  # compile / load the cached kernel
        steps = n(ATOM_STEPS // N)
        out[f"md_N{N}"] = ((lambda sim=sim, steps=steps: sim.advance(steps)), N * steps)
    rng = np.random.default_rng(1)
    x, idx = rng.random(GATHER_N), rng.integers(0, GATHER_N, GATHER_N)
    acc = np.zeros(GATHER_N)
    gather(x, idx, acc, 1)
    fma(10)
    gather_reps, fma_iters, chain_reps = n(GATHER_REPS), n(FMA_ITERS), n(CHAIN_REPS)
    out["gather"] = (lambda: gather(x, idx, acc, gather_reps), None)
    out["fma"] = (lambda: fma(fma_iters), None)
    for f in (chain_far, chain_near):
        f(x, idx, acc, 1)
        out[f.__name__] = ((lambda f=f: f(x, idx, acc, chain_reps)), None)
    return out


def measure(rounds, Ns=NS, scale=1.0):
    js = jobs(Ns, scale)
    times = {k: [] for k in js}
    with C.Load() as ld:
        for _ in range(rounds):
            for k, (fn, _) in js.items():
                t = time.thread_time()
                fn()
                times[k].append(time.thread_time() - t)
    return {"rounds": rounds, "scale": scale, "alpha": ALPHA, "phi": PHI,
            "reference": f"md_N{Ns[0]}",
            **ld.record, "cpu_s": times, "atom_steps": {k: a for k, (_, a) in js.items() if a}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--N", type=int, nargs="+", default=list(NS),
                    help="the engine's N, the first the reference whose level splits the rounds")
    ap.add_argument("--scale", type=float, default=1.0,
                    help="every job's work times this (rounds shorter than the slow spells)")
    ap.add_argument("--json", type=Path, default=None)
    ns = ap.parse_args(argv)
    if not ns.scale > 0:
        ap.error(f"--scale must be > 0, got {ns.scale}")
    out = {"machine": C.machine(), "provenance": C.provenance(),
           **measure(ns.rounds, tuple(ns.N), ns.scale)}
    C.dump(out, ns.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
