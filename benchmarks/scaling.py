"""Time per atom-step and memory against N (issue 10, item 3).

    python benchmarks/scaling.py                       # N = 500 ... 32000, alpha = 1e-3
    python benchmarks/scaling.py --N 500 --N 4000      # a subset

For every N, in a fresh one-thread process: the ``jamsweep bench`` configuration (random packing
rescaled to phi = 0.66, relaxed, velocities of rms 1e-4; cached under results/bench/configs),
``--steps`` steps of ``Simulation.advance``, best of ``--repeats`` (wall and thread CPU time);
a Verlet-list rebuild (``neighbours.build``); the per-state measurements
(``protocols.measure_state``) and, up to ``--G-max`` particles, the linear-response G.
Memory: the peak resident set size (``ru_maxrss``) after the imports, after building the
simulation, after the timed steps, after the measurements and after G, and the bytes of the
simulation's own arrays (positions, velocities, forces, displacements, Verlet list with
its interior/boundary split).
"""

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

NS = (500, 1000, 2000, 4000, 8000, 16000, 32000)


def _rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child(N, alpha, steps, repeats, G_max):
    rss = {"imports": None}
    from engine import neighbours, protocols
    from engine.simulation import Simulation
    rss["imports"] = _rss_mb()
    t_prep = time.perf_counter()
    pk = C.bench_configuration(N, 0.66, alpha)
    t_prep = time.perf_counter() - t_prep
    sim = Simulation(pk, eta=1.0, dt=0.05)
    sim.advance(10)
    rss["simulation"] = _rss_mb()
    arrays = sum(a.nbytes for a in (sim.x, sim.v, sim.F, sim.disp, sim.start, sim.nbr, sim.mid))
    wall, cpu, builds = [], [], []
    with C.Load() as ld:
        for _ in range(repeats):
            s = Simulation(pk, eta=1.0, dt=0.05)
            w0, c0 = time.perf_counter(), time.thread_time()
            done, skipped, _ = s.advance(steps)
            cpu.append(time.thread_time() - c0)
            wall.append(time.perf_counter() - w0)
            builds.append(s.n_builds - 1)
    rss["steps"] = _rss_mb()
    tb = []
    for _ in range(repeats):
        c0 = time.thread_time()
        neighbours.build(sim.x, sim.L, 0.0, sim.r_list)
        tb.append(time.thread_time() - c0)
    tm = []
    for _ in range(repeats):
        c0 = time.thread_time()
        protocols.measure_state(sim, 1.0)
        tm.append(time.thread_time() - c0)
    rss["measure_state"] = _rss_mb()
    out = {"N": N, "alpha": alpha, "steps": steps, "repeats": repeats, **ld.record,
           "prep_s": t_prep,
           "atom_steps_per_s": N * steps / min(wall),
           "atom_steps_per_cpu_s": N * steps / min(cpu),
           "ns_per_atom_step_cpu": 1e9 * min(cpu) / (N * steps),
           "ns_per_atom_step_wall": 1e9 * min(wall) / (N * steps),
           "rebuilds_per_run": builds,
           "list_pairs_per_particle": sim.nbr.size / N,
           # pairs that take the minimum image (neighbours.split_rows), the rest skip it
           "boundary_pair_fraction": 1.0 - float((sim.mid - sim.start[:-1]).sum()) / sim.nbr.size,
           "rebuild_ms_cpu": 1e3 * min(tb), "rebuild_ns_per_atom": 1e9 * min(tb) / N,
           "measure_state_ms_cpu": 1e3 * min(tm),
           "simulation_arrays_MB": arrays / 2**20,
           "bytes_per_particle_arrays": arrays / N}
    if N <= G_max:
        from engine.elasticity import shear_modulus_details
        c0 = time.thread_time()
        m = shear_modulus_details(sim.packing().with_(velocities=None), "linear_response",
                                  equilibrium_tol=None)
        out["G_linear_response_s_cpu"] = time.thread_time() - c0
        out["G_residual"] = m.residual
        rss["G"] = _rss_mb()
    out["peak_rss_MB"] = rss
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, action="append")
    ap.add_argument("--alpha", type=float, default=0.001)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--G-max", type=int, default=16000)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json")
    ns = ap.parse_args(argv)
    if ns.child:
        print(json.dumps(child(ns.N[0], ns.alpha, ns.steps, ns.repeats, ns.G_max)))
        return 0
    out = {"machine": C.machine(), "provenance": C.provenance(), "command": " ".join(sys.argv),
           "results": []}
    for N in ns.N or NS:
        steps = max(100, min(ns.steps, int(ns.steps * 4000 / N))) if N > 4000 else ns.steps
        p = subprocess.run([sys.executable, __file__, "--child", "--N", str(N), "--alpha",
                            str(ns.alpha), "--steps", str(steps), "--repeats", str(ns.repeats),
                            "--G-max", str(ns.G_max)], env=C.single_thread_env(),
                           capture_output=True, text=True)
        if p.returncode:
            out["results"].append({"N": N, "error": p.stderr[-2000:]})
            continue
        r = json.loads(p.stdout.strip().splitlines()[-1])
        out["results"].append(r)
        print(f"N = {N:6d}: {r['atom_steps_per_s'] / 1e6:6.2f} M atom-steps/s wall, "
              f"{r['atom_steps_per_cpu_s'] / 1e6:6.2f} M per CPU-s "
              f"({r['ns_per_atom_step_cpu']:.1f} ns/atom-step), rebuild "
              f"{r['rebuild_ns_per_atom']:.0f} ns/atom, peak RSS "
              f"{max(v for v in r['peak_rss_MB'].values()):.0f} MB  load {r['load_after']}",
              file=sys.stderr, flush=True)
    out["load_at_end"] = C.loadavg()
    print(C.dump(out, ns.json or C.OUT / "scaling.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
