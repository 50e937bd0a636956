"""Issue 2's kernel target against the issue's own reference, timed side by side on one core.

    python benchmarks/target.py --rounds 20 --json results/bench/target_s21_1.json
    python benchmarks/report.py target_s21_1      # one run; target_s21: the series' runs pooled

Issue 2 asks of the engine at least 30 M atom-steps/s on one core (N = 4000, phi = 0.66,
alpha = 1e-3, eta = 1, dt = 0.05: ``jamsweep bench``'s case) and quotes, "measured on this
machine class for the same model", LAMMPS's GRANULAR hooke model with velocity damping, the
alpha = 0 model, at 5.0 M (DESIGN.md: ``pair_style granular``): the target is six times that
reference. On the project's VMs both codes run at the host's changing level
(docs/benchmarks.md, "What the VM's slow level slows"), so an absolute figure measures the
level as well as the code. This script times both, in alternation, and gives each round's
own ratio. The two timings of a round are a few seconds apart, and the level can change
within that: the report prints how the two codes' rates correlate from round to round. By
default they are of unequal length (the engine's about 0.2 s, LAMMPS's about 1.5 s), so a dip
shorter than LAMMPS's window takes most of an engine timing and little of a LAMMPS one;
``--engine-repeats 7`` times the engine's steps seven times over per round, summed, for
windows of about the same length.

- ``engine``: ``Simulation.advance(steps)`` on the bench configuration at alpha = 1e-3 (the
  target's case), as ``lammps_compare.py`` times it;
- ``gran/hooke``: LAMMPS ``pair_style gran/hooke`` on the bench configuration at alpha = 0
  (the reference's model; ``lammps_compare.py`` derives the mapping and checks the forces
  against the engine's to 3e-15). ``pair_style granular``, whose figure the reference is,
  runs only 2-3 M on this VM with PyPI's LAMMPS, while ``harmonic/cut`` runs faster than
  DESIGN.md's 13 M: the reference figures do not map onto this build by one factor.
  ``gran/hooke``, the faster implementation of the same model (about 5 M in the median at
  this VM's fast level, with dips below; 3.7-4.9 M in comparisons at its slow one), is the
  stricter reference for the ratio.

A round times the two codes one after the other, the engine first in odd rounds and LAMMPS
first in even ones, so that neither always meets the level left behind by the other. Each
timing is the thread's CPU time (a preemption or a sleep does not count) next to the wall time
(the headline figure of ``jamsweep bench``). ``report.target_table`` gives each code's rate and
each round's own ratio engine / LAMMPS, with their medians and ranges, and counts the rounds
in which the engine reached 30 M and those in which the ratio reached six.
"""

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
import lammps_compare as LC  # noqa: E402
import report  # noqa: E402

N, PHI, ALPHA, REFERENCE = 4000, 0.66, 0.001, "gran/hooke"
TARGET, TARGET_RATIO = 30e6, 6.0  # the target: 30 M, six times LAMMPS's 5.0 M


def measure(rounds, steps, n=N, time_engine=LC.time_engine, time_lammps=LC.time_lammps,
            engine_repeats=1):
    """``rounds`` rounds of (engine at ALPHA, LAMMPS REFERENCE at alpha = 0), order alternating;
    each round's {code: {"wall": s, "cpu": s}} and the atom-steps each LAMMPS timing covers
    (an engine timing: ``engine_repeats`` times as many, the same ``steps`` from the same
    start timed that many times over and summed, so that its window is as long as LAMMPS's)."""
    engine_pk = C.bench_configuration(n, PHI, ALPHA)
    lammps_pk = C.bench_configuration(n, PHI, 0.0)
    time_engine(engine_pk, 10)  # compile, or load the cached kernel

    def engine():
        wall = cpu = 0.0
        for _ in range(engine_repeats):
            (w, c), info = time_engine(engine_pk, steps)
            if info["steps"] != steps or info["skipped"]:  # every step integrated, none skipped
                raise RuntimeError(f"the engine integrated {info['steps']} of {steps} steps "
                                   f"and skipped {info['skipped']}: not the bench's work")
            wall, cpu = wall + w, cpu + c
        return wall, cpu

    jobs = {"engine": engine,
            REFERENCE: lambda: time_lammps(lammps_pk, steps, REFERENCE, breakdown=False)[0]}
    out = []
    for k in range(rounds):
        order = ("engine", REFERENCE) if k % 2 == 0 else (REFERENCE, "engine")
        row = {}
        for name in order:
            wall, cpu = jobs[name]()
            row[name] = {"wall": wall, "cpu": cpu}
        row["first"] = order[0]
        out.append(row)
    return out, n * steps


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--N", type=int, default=N)
    ap.add_argument("--engine-repeats", type=int, default=1,
                    help="time the engine's steps this many times over per round, summed: 7 "
                         "makes its window about as long as LAMMPS's (default 1, about a "
                         "seventh of it)")
    ap.add_argument("--json", help="also write the result here")
    ns = ap.parse_args(argv)
    ok, detail = C.lammps_status()
    if not ok:
        print(detail, file=sys.stderr)
        return 1
    with C.Load() as ld:
        rounds, atom_steps = measure(ns.rounds, ns.steps, ns.N,
                                     engine_repeats=ns.engine_repeats)
    out = {"machine": C.machine(), "provenance": C.provenance(), "lammps": detail,
           "N": ns.N, "phi": PHI, "alpha": ALPHA, "reference": REFERENCE, "steps": ns.steps,
           "atom_steps": atom_steps, "engine_repeats": ns.engine_repeats,
           "target": TARGET, "target_ratio": TARGET_RATIO,
           "rounds": rounds, **ld.record}
    print(C.dump(out, ns.json))
    print(report.target_table([ns.json or "this run"], [out]), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
