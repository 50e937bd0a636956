"""Does a short sleep before a long kernel call make it faster? (``engine.simulation.PAUSE_S``)

    python benchmarks/pause_before_kernel.py --json results/bench/pause_before_kernel.json

On the project's VM a long kernel call that starts straight after the protocol's Python work
(rescale, measurements) was seen to run slower for its whole length than one that starts after
the thread slept for a millisecond or more. ``Simulation.advance`` therefore sleeps PAUSE_S
before its first kernel call of at least PAUSE_ATOM_STEPS atom-steps (until 2026-12-20 before
each such call). This script measures what that buys: seed-protocol states (dphi = 1e-4,
T_R = 100, converged mode; ``protocol_end_to_end.run_state``) from the bench configuration
(N = 4000, phi = 0.66, alpha = 1e-3), ``--rounds`` times ``--states`` states each, all from the
same starting packing, for three variants in turn: the pause as shipped (``pause``), a pause
before every long kernel call (``every_call``, the rule before 2026-12-20) and none
(``no_pause``, PAUSE_S = 0). Reported: CPU time of the relaxation per MD+FIRE step (thread CPU
time: the sleep itself costs no CPU), the wall time per state and the pauses per state.

    python benchmarks/pause_before_kernel.py --start compression:0.05 --json ...gas.json

starts instead from the state ``protocol_end_to_end.py`` keeps at the start of that window
(its ladder, built first if missing), e.g. the moving gas at phi = 0.05, where a kernel call
runs only until the next list rebuild (a few hundred steps, ~10 ms).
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


def states(pk, spec, n, variant, branch="compression", phi0=None):
    from engine import simulation
    from engine.simulation import Simulation

    class EveryCall(Simulation):
        def _call(self, *args, **kw):
            self._pause_due = True  # the rule before 2026-12-20: pause before every long call
            return super()._call(*args, **kw)

    shipped, pause_before, pauses = simulation.PAUSE_S, simulation.pause_before, []

    def counted(atom_steps):
        slept = pause_before(atom_steps)
        if slept:
            pauses.append(atom_steps)
        return slept
    simulation.pause_before = counted
    simulation.PAUSE_S = 0.0 if variant == "no_pause" else shipped
    try:
        cls = EveryCall if variant == "every_call" else Simulation
        sim = cls(pk, eta=spec.engine.eta, dt=spec.engine.dt, skin=spec.engine.skin)
        sgn = 1.0 if branch == "compression" else -1.0
        phi0 = pk.phi if phi0 is None else phi0
        rows = []
        for k in range(n):
            before = len(pauses)
            r = P.run_state(sim, spec, round(phi0 + sgn * 1e-4 * (k + 1), 10), branch)
            rows.append({**{q: r[q] for q in ("phi", "wall", "relax_cpu", "steps")},
                         "pauses": len(pauses) - before})
    finally:
        simulation.PAUSE_S, simulation.pause_before = shipped, pause_before
    return rows


VARIANTS = ("pause", "every_call", "no_pause")


def run(N=4000, alpha=0.001, rounds=4, n_states=4, start=None):
    from engine import simulation
    if start is None:
        pk, where = C.bench_configuration(N, 0.66, alpha), ("compression", None)
    else:
        branch, phi0 = start.split(":")
        where = (branch, float(phi0))
        P.ladder(N, alpha, [where[1]] if branch == "compression" else [],
                 [where[1]] if branch == "decompression" else [], 2e-3,
                 log=lambda m: print(m, file=sys.stderr))
        pk = P.ladder_state(N, alpha, 2e-3, *where)
    spec = P.make_spec(N, alpha, "converged", dphi=1e-4)
    states(pk, spec, 1, "pause", *where)  # compile / load the kernels
    res = {k: [] for k in VARIANTS}
    with C.Load() as ld:
        for _ in range(rounds):
            for k in VARIANTS:
                res[k] += states(pk, spec, n_states, k, *where)
    out = {"machine": C.machine(), "provenance": C.provenance(), "N": N, "alpha": alpha,
           "pause_s": simulation.PAUSE_S, "pause_atom_steps": simulation.PAUSE_ATOM_STEPS,
           "start": start or "bench configuration, phi = 0.66",
           "rounds": rounds, "states_per_round": n_states, "states": res, **ld.record}
    for k, rows in res.items():
        per_step = [r["relax_cpu"] / r["steps"] * 1e6 for r in rows]
        out[k + "_summary"] = {"relax_cpu_us_per_step_median": float(np.median(per_step)),
                               "relax_cpu_us_per_step_range": [min(per_step), max(per_step)],
                               "wall_s_per_state_median": float(np.median([r["wall"]
                                                                           for r in rows])),
                               "pauses_per_state_mean": float(np.mean([r["pauses"]
                                                                       for r in rows]))}
    return out


def summary(out):
    lines = [f"N={out['N']} alpha={out['alpha']}, from {out['start']}:"]
    for k in VARIANTS:
        a = out[k + "_summary"]
        lo, hi = a["relax_cpu_us_per_step_range"]
        lines.append(f"  {k}: relaxation CPU per step {a['relax_cpu_us_per_step_median']:.0f} µs "
                     f"({lo:.0f}–{hi:.0f}), wall per state {a['wall_s_per_state_median']:.3f} s, "
                     f"{a['pauses_per_state_mean']:.1f} pauses per state")
    return "\n".join(lines)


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
