"""What the VM's slow level slows down: the engine's MD steps against plain loops, alternately.

    python benchmarks/vm_levels.py --rounds 40 --json results/bench/vm_levels.json
    python benchmarks/report.py vm_levels

On the project's VMs the same kernel call on the same arrays runs at one of two levels, up to
~1.9x apart, switching within seconds (docs/benchmarks.md, top). This script asks which code
the slow level hits. Each round times, one after the other, on one thread (CPU time of the
thread, so that a sleep or a preemption is not counted):

- ``md_N4000``: ``Simulation.advance(2000)`` on the bench configuration (``jamsweep bench``'s:
  N = 4000, phi = 0.66, alpha = 1e-3, eta = 1, dt = 0.05), whose arrays outgrow the 512 KB L2
  of the EPYC VM's core;
- ``md_N1000``: the same at N = 1000 (8000 steps, the same atom-steps), whose arrays fit in L2;
- ``gather``: a flat loop that gathers a random element, takes 1/sqrt of it and adds it back
  (as the pair loop gathers x_j, takes 1/r and scatters to F_j, but one load and one store per
  iteration and no nested loop);
- ``fma``: four independent chains of fused multiply-adds (the core's arithmetic alone).

The rounds are split at the median of ``md_N4000``'s time (the first ``--N``'s) into the
engine's fast and slow halves, and every job's median time is given per half with their ratio:
a job that the slow level does not touch has a ratio near 1 whichever level the engine met.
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


def jobs(Ns=NS):
    """name -> (zero-argument callable, atom-steps or None) of the jobs timed each round."""
    from engine.simulation import Simulation
    out = {}
    for N in Ns:
        pk = C.bench_configuration(N, PHI, ALPHA)
        steps = ATOM_STEPS // N
        Simulation(pk, eta=1.0, dt=0.05).advance(10)  # compile / load the cached kernel
        out[f"md_N{N}"] = ((lambda pk=pk, steps=steps:
                            Simulation(pk, eta=1.0, dt=0.05).advance(steps)), N * steps)
    rng = np.random.default_rng(1)
    x, idx = rng.random(GATHER_N), rng.integers(0, GATHER_N, GATHER_N)
    acc = np.zeros(GATHER_N)
    gather(x, idx, acc, 1)
    fma(10)
    out["gather"] = (lambda: gather(x, idx, acc, GATHER_REPS), None)
    out["fma"] = (lambda: fma(FMA_ITERS), None)
    return out


def measure(rounds, Ns=NS):
    js = jobs(Ns)
    times = {k: [] for k in js}
    with C.Load() as ld:
        for _ in range(rounds):
            for k, (fn, _) in js.items():
                t = time.thread_time()
                fn()
                times[k].append(time.thread_time() - t)
    return {"rounds": rounds, "alpha": ALPHA, "phi": PHI, "reference": f"md_N{Ns[0]}",
            **ld.record, "cpu_s": times, "atom_steps": {k: a for k, (_, a) in js.items() if a}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--N", type=int, nargs="+", default=list(NS),
                    help="the engine's N, the first the reference whose level splits the rounds")
    ap.add_argument("--json", type=Path, default=None)
    ns = ap.parse_args(argv)
    out = {"machine": C.machine(), "provenance": C.provenance(),
           **measure(ns.rounds, tuple(ns.N))}
    C.dump(out, ns.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
