"""Converged relaxation with FIRE at once after each step (``relax.fire_first``) against the seed's
damped dynamics first: cost and where the protocol ends up (issue 10, item 2; docs/benchmarks.md).

    python benchmarks/fire_first.py                  # N = 256, alpha = 0 and 1e-3, seeds 1-3, ~8 min
    python benchmarks/fire_first.py --alpha 0.001 --seeds 1

FIRE-first relaxes a small step of a packing at a minimum in far fewer steps, but FIRE and the
damped dynamics may descend into different minima (``Simulation.relax``). A per-state comparison
(docs/accuracy.md, relax knob) shows that they do; this script asks whether it matters for what
the study measures. Each (alpha, seed) runs the same phi protocol (the quick-paper one: 0.30 ->
0.68 -> 0.50, dphi = 1e-3, converged to force_tol = 1e-9, linear-response G at every state) with
``fire_first`` off and on, from the same random packing, and records the CPU time, the MD and
FIRE steps, phi_{p=0} on each branch (``hysteresis.phi_p0``) and the p and G loop areas. The
summary compares the mean shift between the two variants with the seed-to-seed spread.
"""

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

QUANTITIES = ("phi_p0_compression", "phi_p0_decompression", "loop_p", "loop_G")


def spec(N, alpha, seed, fire_first, dphi=1e-3, force_tol=1e-9):
    import engine
    return engine.RunSpec.model_validate({
        "N": N, "alpha": alpha, "seed": seed,
        "phi": {"phi_initial": 0.30, "phi_max": 0.68, "phi_min": 0.50, "dphi": dphi,
                "stop_after_unjammed": 10},
        "relax": {"mode": "converged", "time": 100.0, "force_tol": force_tol,
                  "fire_first": fire_first},
        "measure": {"G": {"method": "linear_response", "every": 1}}})


def one_run(s):
    import engine
    from workflow.analysis.hysteresis import loop_summary
    t = time.process_time()
    ds = engine.run(s)
    rec = {"cpu_s": time.process_time() - t, "states": int(ds.sizes["state"]),
           "steps": int(ds.relax_steps.sum()),
           "converged_fraction": float(ds.converged.values.mean())}
    rec.update(loop_summary(ds, s.p_tol))
    return rec


def summarise(runs):
    """Per quantity: mean and seed-to-seed sd of each variant, and the mean paired shift."""
    out = {}
    for q in QUANTITIES + ("cpu_s", "steps"):
        a = np.array([r["damped_first"][q] for r in runs], float)
        b = np.array([r["fire_first"][q] for r in runs], float)
        out[q] = {"damped_first_mean": float(a.mean()), "fire_first_mean": float(b.mean()),
                  "damped_first_sd": float(a.std(ddof=1)) if a.size > 1 else float("nan"),
                  "fire_first_sd": float(b.std(ddof=1)) if b.size > 1 else float("nan"),
                  "shift_mean": float((b - a).mean()),
                  "shift_sd": float((b - a).std(ddof=1)) if a.size > 1 else float("nan")}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=256)
    ap.add_argument("--alpha", type=float, action="append", help="default: 0 and 1e-3")
    ap.add_argument("--seeds", type=int, default=3, help="seeds 1..n")
    ap.add_argument("--json", help="default results/bench/fire_first.json")
    ns = ap.parse_args(argv)
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    alphas = ns.alpha or [0.0, 0.001]
    out = {"machine": C.machine(), "provenance": C.provenance(), "command": " ".join(sys.argv),
           "N": ns.N, "alpha": {}}
    with C.Load() as ld:
        for alpha in alphas:
            runs = []
            for seed in range(1, ns.seeds + 1):
                r = {}
                for name, ff in (("damped_first", False), ("fire_first", True)):
                    r[name] = one_run(spec(ns.N, alpha, seed, ff))
                    log(f"alpha={alpha:g} seed={seed} {name:12s}: CPU {r[name]['cpu_s']:.1f} s, "
                        f"steps {r[name]['steps']}, phi_p0 {r[name]['phi_p0_compression']:.4f} / "
                        f"{r[name]['phi_p0_decompression']:.4f}, loops p "
                        f"{r[name]['loop_p']:.3g} G {r[name]['loop_G']:.3g}")
                runs.append(r)
            out["alpha"][str(alpha)] = {"runs": runs, "summary": summarise(runs)}
            for q, s in out["alpha"][str(alpha)]["summary"].items():
                log(f"  alpha={alpha:g} {q:22s} damped {s['damped_first_mean']:.5g} "
                    f"(sd {s['damped_first_sd']:.2g})  FIRE {s['fire_first_mean']:.5g} "
                    f"(sd {s['fire_first_sd']:.2g})  shift {s['shift_mean']:+.3g} "
                    f"(sd {s['shift_sd']:.2g})")
    out.update(ld.record)
    path = Path(ns.json) if ns.json else C.OUT / "fire_first.json"
    C.dump(out, path)
    log(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
