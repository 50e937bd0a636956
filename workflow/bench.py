"""``jamsweep bench``: kernel throughput in atom-steps per second (issue: engine performance).

The configuration: N spheres compressed from a random packing at phi = 0.3 to the target phi
(0.66 by default) and relaxed to mechanical equilibrium (max |F_i| < 1e-6: 500 tau of the damped
dynamics, then FIRE, ``CONFIG_FORCE_TOL`` and ``CONFIG_TIME_MAX``), then small random velocities
so that the damping terms are exercised (relaxed again if they set off a rearrangement,
``CONFIG_PROBE_STEPS``); the timed part is ``Simulation.advance`` (forces,
damping, leapfrog, list checks and rebuilds) at eta = 1, dt = 0.05. One thread:
NUMBA_NUM_THREADS=1 (the kernels are serial; "all threads" runs one independent simulation
per core in separate processes and reports the aggregate). Output: JSON on stdout.

``--compare`` adds the side-by-side with LAMMPS on the same configuration and model
(``benchmarks/lammps_compare.py``: pair_style granular hooke with velocity damping, plus a
``table`` pair for the cohesive part when alpha > 0; a two-particle trajectory check and a
force/pressure check before the timings) under the key ``lammps_compare``, when ``lammps`` is
importable; otherwise it says how to install it (``pip install 'jamsweep[bench]'``).
"""

import json
import os
import platform
import subprocess
import sys
import time


# The configuration is a packing at rest before its velocities are drawn. Until 2026-12-17 FIRE
# had at most 5000 tau (``relax``'s default time_max, 10 T): enough at alpha = 0.001, but at
# alpha = 0 (N = 4000) it stopped at max |F_i| = 3e-4 and the timed steps were a rearrangement
# in progress (kinetic energy rising, four list rebuilds in 2000 steps instead of one), not the
# MD of a jammed packing; FIRE needs about 15000 tau there. The alpha = 0.001 configuration,
# which converged before 5000 tau, is the same bit for bit.
CONFIG_FORCE_TOL = 1e-6
CONFIG_TIME_MAX = 1e5
# ... and, since 2026-12-20, a packing the velocities do not set off: a minimum at rest can be
# so shallow that the kick of rms 1e-4 starts an avalanche. The damping's new round-off of
# b4136aa led the alpha = 0.001 relaxation (N = 4000) into such a minimum (U = 0.3775): its
# timed steps released potential energy, the kinetic energy rose fourfold and the list was
# rebuilt 5 times in 2000 steps instead of once; relaxed again after that, the packing sits at
# U = 0.3550 and the kick decays (docs/benchmarks.md, bench_configuration.py). So the
# velocities are tried for the bench's steps first; if the kinetic energy grew, the relaxation
# goes on from where the avalanche got to, at most CONFIG_ATTEMPTS times.
BENCH_STEPS = 2000  # the timed MD steps (``--quick``: QUICK_STEPS)
QUICK_STEPS = 500
CONFIG_PROBE_STEPS = BENCH_STEPS
CONFIG_ATTEMPTS = 5
CONFIG_V_RMS = 1e-4


def relaxed_configuration(N, phi, alpha, seed, time_max, probe=True):
    """(packing with the bench's velocities, ``Relaxation``, attempts): a random packing at
    phi = 0.3 rescaled to ``phi``, relaxed with FIRE time at most ``time_max`` (None:
    ``relax``'s default, the cap of the bench before 2026-12-17), then velocities of rms
    CONFIG_V_RMS; with ``probe``, relaxed again until those velocities do not set off a
    rearrangement (see CONFIG_PROBE_STEPS; attempts = the relaxations it took)."""
    import numpy as np
    import engine
    from engine.simulation import Simulation
    pk = engine.random_packing(N, 0.3, seed, alpha).rescaled(phi)
    v = CONFIG_V_RMS * np.random.default_rng(seed).standard_normal(pk.positions.shape)
    sim = Simulation(pk, eta=1.0, dt=0.05)
    for attempt in range(1, CONFIG_ATTEMPTS + 1):
        r = sim.relax(500.0, mode="converged", force_tol=CONFIG_FORCE_TOL, time_max=time_max)
        pk = sim.packing().with_(velocities=v)
        if not (probe and r.converged):
            return pk, r, attempt
        sim = Simulation(pk, eta=1.0, dt=0.05)
        sim.advance(CONFIG_PROBE_STEPS)
        if np.sum(sim.v**2) < np.sum(v**2):  # the kick decays: a jammed packing near rest
            return pk, r, attempt
    raise RuntimeError(f"bench configuration N={N} phi={phi} alpha={alpha}: the velocities of "
                       f"rms {CONFIG_V_RMS} still set off a rearrangement after "
                       f"{CONFIG_ATTEMPTS} relaxations")


def _configuration(N, phi, alpha, seed=1):
    pk, r, _ = relaxed_configuration(N, phi, alpha, seed, CONFIG_TIME_MAX)
    if not r.converged:
        raise RuntimeError(f"bench configuration N={N} phi={phi} alpha={alpha}: not at rest after "
                           f"{r.time:.0f} tau (max |F_i| = {r.max_force:.2e})")
    return pk


def kernel_rate(N=4000, phi=0.66, alpha=0.001, steps=BENCH_STEPS, repeats=5):
    """Best-of-``repeats`` atom-steps per second of ``steps`` MD steps (every repeat's rate in
    ``all_atom_steps_per_s``: on a shared VM they spread by tens of per cent)."""
    from engine.simulation import Simulation
    pk = _configuration(N, phi, alpha)
    Simulation(pk, eta=1.0, dt=0.05).advance(10)  # compile / load the cached kernel
    rates = []
    for _ in range(repeats):
        sim = Simulation(pk, eta=1.0, dt=0.05)
        t0 = time.perf_counter()
        done, _, _ = sim.advance(steps)
        rates.append(N * done / (time.perf_counter() - t0))
    return {"N": N, "phi": phi, "alpha": alpha, "steps": steps, "atom_steps_per_s": max(rates),
            "all_atom_steps_per_s": [round(r) for r in rates], "rebuilds": sim.n_builds}


def _child(args):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-c", "import json,sys; from workflow.bench import kernel_rate; "
           "print(json.dumps(kernel_rate(**json.loads(sys.argv[1]))))", json.dumps(args)]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True)


def machine():
    info = {"python": platform.python_version(), "machine": platform.machine(),
            "cores": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numba
    from datetime import datetime, timezone
    from engine.driver import git_commit
    info["numba"] = numba.__version__
    info["git_commit"] = git_commit()[:7]
    info["date"] = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return info


def run_bench(quick=False, alphas=(0.001,)):
    N, steps = (500, QUICK_STEPS) if quick else (4000, BENCH_STEPS)
    out = {"machine": machine(), "results": []}
    for alpha in alphas:
        args = {"N": N, "phi": 0.66, "alpha": alpha, "steps": steps}
        one = json.loads(_child(args).communicate()[0])
        procs = [_child(args) for _ in range(os.cpu_count() or 1)]
        many = [json.loads(p.communicate()[0]) for p in procs]
        out["results"].append({**one, "threads": 1, "all_cores_aggregate":
                               sum(m["atom_steps_per_s"] for m in many),
                               "processes": len(many)})
    return out


def _benchmarks_dir():
    from pathlib import Path
    d = Path(__file__).resolve().parent.parent / "benchmarks"
    return d if (d / "lammps_compare.py").exists() else None


def compare(quick=False, alphas=(0.0, 0.001)):
    """The LAMMPS side-by-side (``benchmarks/lammps_compare.py``), or why it cannot run."""
    d = _benchmarks_dir()
    if d is None:
        return {"error": "benchmarks/lammps_compare.py not found: --compare needs a source "
                         "checkout of jamsweep (pip install -e '.[bench]')"}
    if str(d) not in sys.path:
        sys.path.insert(0, str(d))
    import lammps_compare
    import _common
    ok, detail = _common.lammps_status()
    if not ok:
        return {"error": detail}
    N, steps = (500, QUICK_STEPS) if quick else (4000, BENCH_STEPS)
    return lammps_compare.run_compare(N, 0.66, alphas, steps, repeats=3,
                                      ranks=0 if quick else 2, checks=True)


def main(args=None):
    import argparse
    ap = argparse.ArgumentParser(
        prog="jamsweep bench",
        description="Kernel throughput in atom-steps per second (N = 4000, phi = 0.66, eta = 1, "
                    "dt = 0.05; one thread and all cores), printed as JSON on stdout "
                    "(redirect it to keep it, e.g. > results/bench/bench.json).")
    ap.add_argument("--quick", action="store_true", help="N = 500, a few seconds")
    ap.add_argument("--alpha", type=float, action="append", help="alpha values (default 0.001)")
    ap.add_argument("--compare", action="store_true",
                    help="also time LAMMPS on the same configuration (needs jamsweep[bench])")
    ns = ap.parse_args(args)
    out = run_bench(ns.quick, tuple(ns.alpha or [0.001]))
    code = 0
    if ns.compare:
        out["lammps_compare"] = compare(ns.quick, tuple(ns.alpha or [0.0, 0.001]))
    print(json.dumps(out, indent=2, default=float))
    if ns.compare:
        cmp = out["lammps_compare"]
        if "error" in cmp:
            print(f"jamsweep bench --compare: {cmp['error']}", file=sys.stderr)
            code = 1
        else:
            import lammps_compare
            print(lammps_compare.summary(cmp), file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
