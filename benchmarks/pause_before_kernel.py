"""Does a short sleep before a long kernel call make it faster? (``engine.simulation.PAUSE_S``)

    python benchmarks/pause_before_kernel.py --json results/bench/pause_before_kernel.json

On the project's VM a long kernel call that starts straight after the protocol's Python work
(rescale, measurements) was seen to run slower for its whole length than one that starts after
the thread slept for a millisecond or more. ``Simulation.advance`` therefore sleeps PAUSE_S
before each kernel call of at least PAUSE_ATOM_STEPS atom-steps. This script measures what that
buys: seed-protocol states (dphi = 1e-4, T_R = 100, converged mode; ``protocol_end_to_end.
run_state``) from the bench configuration (N = 4000, phi = 0.66, alpha = 1e-3), with the pause
(PAUSE_S as shipped) and without (PAUSE_S = 0), alternately, ``--rounds`` times ``--states``
states each, all from the same starting packing. Reported: CPU time of the relaxation per
MD+FIRE step (thread CPU time: the sleep itself costs no CPU), and the wall time per state.

    python benchmarks/pause_before_kernel.py --start compression:0.05 --json ...gas.json

starts instead from the state ``protocol_end_to_end.py`` keeps at the start of that window
(its ladder; run that script first), e.g. the moving gas at phi = 0.05, where a kernel call runs
only until the next list rebuild (a few hundred steps, ~10 ms).
"""

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
import protocol_end_to_end as P  # noqa: E402


def states(pk, spec, n, pause, branch="compression", phi0=None):
    from engine import simulation
    from engine.simulation import Simulation
    simulation.PAUSE_S = pause
    sim = Simulation(pk, eta=spec.engine.eta, dt=spec.engine.dt, skin=spec.engine.skin)
    sgn = 1.0 if branch == "compression" else -1.0
    phi0 = pk.phi if phi0 is None else phi0
    rows = [P.run_state(sim, spec, round(phi0 + sgn * 1e-4 * (k + 1), 10), branch)
            for k in range(n)]
    return [{k: r[k] for k in ("phi", "wall", "relax_cpu", "steps")} for r in rows]


def run(N=4000, alpha=0.001, rounds=4, n_states=4, start=None):
    from engine import simulation
    shipped = simulation.PAUSE_S
    if start is None:
        pk, where = C.bench_configuration(N, 0.66, alpha), ("compression", None)
    else:
        branch, phi0 = start.split(":")
        where = (branch, float(phi0))
        pk = P.ladder_state(N, alpha, 2e-3, *where)
    spec = P.make_spec(N, alpha, "converged", dphi=1e-4)
    states(pk, spec, 1, shipped, *where)  # compile / load the kernels
    res = {"pause": [], "no_pause": []}
    with C.Load() as ld:
        for _ in range(rounds):
            res["pause"] += states(pk, spec, n_states, shipped, *where)
            res["no_pause"] += states(pk, spec, n_states, 0.0, *where)
    simulation.PAUSE_S = shipped
    out = {"machine": C.machine(), "provenance": C.provenance(), "N": N, "alpha": alpha,
           "pause_s": shipped, "pause_atom_steps": simulation.PAUSE_ATOM_STEPS,
           "start": start or "bench configuration, phi = 0.66",
           "rounds": rounds, "states_per_round": n_states, "states": res, **ld.record}
    for k, rows in res.items():
        per_step = [r["relax_cpu"] / r["steps"] * 1e6 for r in rows]
        out[k + "_summary"] = {"relax_cpu_us_per_step_median": float(np.median(per_step)),
                               "relax_cpu_us_per_step_range": [min(per_step), max(per_step)],
                               "wall_s_per_state_median": float(np.median([r["wall"]
                                                                           for r in rows]))}
    return out


def summary(out):
    a, b = out["pause_summary"], out["no_pause_summary"]
    return (f"N={out['N']} alpha={out['alpha']}: relaxation CPU per step, median (range): "
            f"with the {out['pause_s'] * 1e3:.0f} ms pause {a['relax_cpu_us_per_step_median']:.0f} "
            f"µs ({a['relax_cpu_us_per_step_range'][0]:.0f}–"
            f"{a['relax_cpu_us_per_step_range'][1]:.0f}), without "
            f"{b['relax_cpu_us_per_step_median']:.0f} µs ({b['relax_cpu_us_per_step_range'][0]:.0f}"
            f"–{b['relax_cpu_us_per_step_range'][1]:.0f}); wall per state "
            f"{a['wall_s_per_state_median']:.2f} s against {b['wall_s_per_state_median']:.2f} s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=4000)
    ap.add_argument("--alpha", type=float, default=0.001)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--states", type=int, default=4)
    ap.add_argument("--start", help="branch:phi0 of a protocol_end_to_end ladder state "
                    "(default: the bench configuration at phi = 0.66)")
    ap.add_argument("--json", help="also write the result here")
    ns = ap.parse_args(argv)
    out = run(ns.N, ns.alpha, ns.rounds, ns.states, ns.start)
    print(C.dump(out, ns.json))
    print(summary(out), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
