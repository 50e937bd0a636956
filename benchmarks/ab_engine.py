"""The working tree's engine against the engine of an earlier commit, in one process (A/B).

    python benchmarks/ab_engine.py --against 55abc21 --json results/bench/ab_engine.json

On this project's VMs the same kernel runs at levels tens of per cent apart from one minute to
the next (docs/benchmarks.md, top), so a change of a few per cent can only be measured by timing
both versions alternately in one process. The engine package of ``--against`` is extracted with
``git archive`` into a temporary directory as the package ``engine_ref`` (its modules import
each other relatively, so the two engines do not mix; its kernels compile into that directory).
Cases, each from the same initial state in both engines:

- ``md``: the ``jamsweep bench`` configuration (N = 4000, phi = 0.66, alpha = 0.001),
  ``--steps`` steps of ``Simulation.advance`` at eta = 1, dt = 0.05 (forces with damping,
  leapfrog, list checks); ``md0``: the same at alpha = 0 (the repulsive kernel);
- ``gas``: a dilute gas (``profile_kernel.gas_configuration``: phi = 0.05, velocities of rms
  1e-4), the same steps;
- ``fire``: the bench configuration at rest, rescaled to phi + 1e-4 and relaxed by FIRE
  (``Simulation.minimize`` to max |F_i| < 1e-12, at most 300 tau of FIRE time).

Per case: thread CPU time per step of each engine, median and best of ``--repeats`` (the order
alternates from one repeat to the next), the median and range of the paired ratios
(reference / working tree: above 1 when the working tree is faster), and whether the two
engines end in bitwise the same state (positions and velocities).
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402


def reference_engine(commit, where):
    """Import the ``engine`` package of ``commit`` as ``engine_ref`` from directory ``where``."""
    tar = subprocess.run(["git", "-C", str(C.ROOT), "archive", commit, "engine"],
                         capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(where)], input=tar, check=True)
    (Path(where) / "engine").rename(Path(where) / "engine_ref")
    sys.path.insert(0, str(where))
    import engine_ref
    import engine_ref.simulation
    return engine_ref


def cases(steps):
    """{name: (packing, run(Simulation class, Packing class, packing) -> (steps, x, v))}."""
    import profile_kernel

    def as_(P, pk):
        return P(pk.positions.copy(), pk.L, pk.alpha, 0.0, pk.velocities.copy())

    def md(S, P, pk):
        s = S(as_(P, pk), eta=1.0, dt=0.05)
        done, _, _ = s.advance(steps)
        return done, s.x, s.v

    def fire(S, P, pk):
        s = S(as_(P, pk), eta=1.0, dt=0.05)
        s.rescale(s.phi + 1e-4)
        n, _, _ = s.minimize(1e-12, 300.0)
        return n, s.x, s.v

    bench = C.bench_configuration(4000, 0.66, 0.001)
    rest = bench.with_(velocities=np.zeros_like(bench.velocities))
    return {"md": (bench, md), "md0": (C.bench_configuration(4000, 0.66, 0.0), md),
            "gas": (profile_kernel.gas_configuration(4000), md), "fire": (rest, fire)}


def ab(engines, pk, fn, repeats):
    per_step = {name: [] for name in engines}
    ends = {}
    for name, eng in engines.items():  # compile, or load the cached kernels
        fn(eng.simulation.Simulation, eng.Packing, pk)
    for r in range(repeats):
        order = list(engines.items()) if r % 2 == 0 else list(engines.items())[::-1]
        for name, eng in order:
            time.sleep(0.01)
            c0 = time.thread_time()
            n, x, v = fn(eng.simulation.Simulation, eng.Packing, pk)
            per_step[name].append((time.thread_time() - c0) / max(n, 1))
            ends[name] = (n, x.copy(), v.copy())
    ratio = np.array(per_step["reference"]) / np.array(per_step["working tree"])
    (n0, x0, v0), (n1, x1, v1) = ends["reference"], ends["working tree"]
    return {**{f"{k}_us_per_step": {"median": 1e6 * float(np.median(t)), "best": 1e6 * min(t),
                                    "all": [round(1e6 * x, 1) for x in t]}
               for k, t in per_step.items()},
            "steps": n1, "ratio_median": float(np.median(ratio)),
            "ratio_range": [float(ratio.min()), float(ratio.max())],
            "bitwise_same_end": bool(n0 == n1 and np.array_equal(x0, x1) and np.array_equal(v0, v1))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", required=True, help="git commit of the reference engine")
    ap.add_argument("--case", action="append", choices=("md", "md0", "gas", "fire"))
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=12)
    ap.add_argument("--json", help="write the result here")
    ns = ap.parse_args(argv)
    import engine
    import engine.simulation
    out = {"machine": C.machine(), "provenance": C.provenance(), "against": ns.against,
           "results": {}}
    with tempfile.TemporaryDirectory() as td:
        engines = {"reference": reference_engine(ns.against, td), "working tree": engine}
        for name, (pk, fn) in cases(ns.steps).items():
            if ns.case and name not in ns.case:
                continue
            with C.Load() as ld:
                res = ab(engines, pk, fn, ns.repeats)
            out["results"][name] = {**res, **ld.record}
            print(f"{name}: reference {res['reference_us_per_step']['median']:.1f} µs/step, "
                  f"working tree {res['working tree_us_per_step']['median']:.1f} (medians); "
                  f"ratio {res['ratio_median']:.3f} ({res['ratio_range'][0]:.3f}–"
                  f"{res['ratio_range'][1]:.3f}); bitwise same end: {res['bitwise_same_end']}",
                  flush=True)
    text = C.dump(out, ns.json)
    if ns.json is None:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
