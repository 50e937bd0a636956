"""Relaxation modes against each other over whole phi protocols: cost, and whether what the study
measures moves (issue 10, item 2; docs/benchmarks.md "Relaxation modes over whole protocols").

    python benchmarks/relax_modes.py --alpha 0 --json results/bench/relax_modes_a0.0.json
    python benchmarks/relax_modes.py --alpha 0.001 --json results/bench/relax_modes_a0.001.json
    python benchmarks/report.py relax_modes relax_modes1           # the tables
    python benchmarks/relax_modes.py --variant converged --variant fire_first --seeds 3 \
        --json results/bench/fire_first.json
    python benchmarks/relax_modes.py --alpha 0 --seeds 3 --variant seed --variant seed1000 \
        --json results/bench/relax_modes_seed_a0.0.json                   # ~25 min
    python benchmarks/relax_modes.py --N 4000 --alpha 0 --seeds 1 --variant converged \
        --variant converged5000 --json results/bench/relax_modes_tmax_N4000_a0.0.json
    python benchmarks/relax_modes.py --alpha 0 --variant fixed100 --variant fixed300 \
        --variant fixed1000 --variant fixed3000 --json results/bench/relax_modes_TR_a0.0.json
    python benchmarks/relax_modes.py --alpha 0.001 --seeds 1       # a quick look

The first two took 10 and 23 min here (N = 256, five seeds, the four default variants, whose
``converged`` has the time_max of 1000 that the sweeps shipped then); the third is the
FIRE-first comparison of 2026-12-15 (then benchmarks/fire_first.py).

A per-state comparison (docs/accuracy.md, relax knob) shows that the relaxations end in other
minima at some states: FIRE at once (``relax.fire_first``) and, where the damped dynamics is
still rearranging after T_R, the shipped converged mode's FIRE finish too. This script asks
whether it matters for what the study measures. Each (alpha, seed) runs the same phi protocol
(the quick-paper one: 0.30 -> 0.68 -> 0.50, dphi = 1e-3 unless the variant says otherwise,
linear-response G at every state) once
per variant, from the same random packing, and records the CPU time, the relaxation steps,
phi_{p=0} on each branch (``hysteresis.phi_p0``), the p and G loop areas and p, G and Z at
phi = PHI_AT on compression, and how many of the states with a non-rattler network ended
converged (``jammed_converged``, of ``jammed_states``). The variants (``VARIANTS``):

- ``converged``: the shipped relaxation (sweeps/quick-paper.toml) until 2026-12-21: damped
  dynamics for at most T_R = 100, then FIRE to force_tol = 1e-9, up to 1000 in all;
- ``converged5000``: the same with up to 5000 in all, the shipped time_max since then;
- ``fire_first``: the same with FIRE at once after each small step;
- ``fixed100``: the seed's, damped dynamics for T_R = 100 (seed SM);
- ``fixed1000``: T_R = 1000, the seed's check that a longer T_R changes nothing;
- ``fixed300``, ``fixed3000``: T_R = 300 and 3000, to see how phi_{p=0} goes with T_R;
- ``seed``: the seed's own step and time, dphi = 1e-4 and T_R = 100: the compression rate
  dphi / T_R of ``fixed1000`` with the T_R of ``fixed100``;
- ``seed1000``: the seed's dphi with T_R = 1000, the seed's own check (10x the ``seed`` cost).

The summary gives, per quantity, each variant's mean and seed-to-seed sd, and the mean paired
shift of each variant from the first one with its standard error over seeds (sd / sqrt(n)) and
the half-width of its 95 % confidence interval (paired t-test, n - 1 degrees of freedom). With
several quantities, variants and alphas, one shift in twenty outside its interval is what
chance gives; a real effect shows on more than one quantity or alpha.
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

PHI_AT = 0.66  # the compression state whose p, G and Z are compared (deep in the jammed branch)
QUANTITIES = ("phi_p0_compression", "phi_p0_decompression", "loop_p", "loop_G",
              f"p_{PHI_AT}", f"G_{PHI_AT}", f"Z_{PHI_AT}", "Q6_0.6", f"Q6_{PHI_AT}",
              "jammed_states", "jammed_converged")  # (Q6: tr_switch.py's records)
CONVERGED = {"mode": "converged", "time": 100.0, "time_max": 1000.0, "force_tol": 1e-9}
DPHI = 1e-3  # the quick-paper step
UNJAMMED_PHI = 0.01  # decompression stops this far past the loss of rigidity (10 quick-paper steps)
# name -> the run's relax block, and its dphi where it is not DPHI
VARIANTS = {
    "converged": {"relax": CONVERGED},
    "converged5000": {"relax": {**CONVERGED, "time_max": 5000.0}},
    "fire_first": {"relax": {**CONVERGED, "fire_first": True}},
    "fixed100": {"relax": {"mode": "fixed", "time": 100.0}},
    "fixed300": {"relax": {"mode": "fixed", "time": 300.0}},
    "fixed1000": {"relax": {"mode": "fixed", "time": 1000.0}},
    "fixed3000": {"relax": {"mode": "fixed", "time": 3000.0}},
    "seed": {"relax": {"mode": "fixed", "time": 100.0}, "dphi": 1e-4},
    "seed1000": {"relax": {"mode": "fixed", "time": 1000.0}, "dphi": 1e-4},
}
DEFAULT = ("converged", "fixed100", "fixed1000", "seed")


def spec(N, alpha, seed, variant):
    import engine
    v = VARIANTS[variant]
    dphi = v.get("dphi", DPHI)
    return engine.RunSpec.model_validate({
        "N": N, "alpha": alpha, "seed": seed,
        "phi": {"phi_initial": 0.30, "phi_max": 0.68, "phi_min": 0.50,
                "dphi": dphi, "stop_after_unjammed": round(UNJAMMED_PHI / dphi)},
        "relax": v["relax"],
        "measure": {"G": {"method": "linear_response", "every": 1}}})


def at_phi(ds, var, phi=PHI_AT, branch="compression"):
    """var at the compression state nearest phi (NaN if that state has none)."""
    from workflow.analysis.hysteresis import branch_view
    sub = branch_view(ds, branch)
    k = int(np.argmin(np.abs(sub["phi"].values - phi)))
    return float(sub[var].values[k])


def one_run(s):
    import engine
    from workflow.analysis.hysteresis import loop_summary
    t = time.process_time()
    ds = engine.run(s)
    rec = {"cpu_s": time.process_time() - t, "states": int(ds.sizes["state"]),
           "steps": int(ds.relax_steps.sum()),
           "converged_fraction": float(ds.converged.values.mean())}
    jammed = ds.Z.values > 0  # (a non-rattler network: the states a converged mode must finish)
    rec["jammed_states"] = int(jammed.sum())
    rec["jammed_converged"] = int(ds.converged.values[jammed].sum())
    rec.update(loop_summary(ds, s.p_tol))
    rec.update({f"{v}_{PHI_AT}": at_phi(ds, v) for v in ("p", "G", "Z")})
    return rec


def summarise(runs):
    """Per quantity (those the records share): each variant's mean and seed-to-seed sd, and
    its mean paired shift from the first variant with the standard error over seeds, each over
    the seeds with a finite value (``n`` of them; the shift over those of both). ``runs``:
    one {variant: record} per seed (the layout of fire_first.json of 2026-12-15 too)."""
    from scipy.stats import t as t_dist
    names = list(runs[0])
    keys = [q for q in QUANTITIES + ("cpu_s", "steps") if all(q in r[names[0]] for r in runs)]
    out = {}
    for q in keys:
        vals = {n: np.array([r[n][q] for r in runs], float) for n in names}
        row = {}
        for n, a in vals.items():
            # (a seed without a value is left out, and "n" says how many count: for phi_p0
            # NaN means not jammed by the last state, so that mean is biased low)
            ok = np.isfinite(a)
            row[n] = {"mean": float(a[ok].mean()) if ok.any() else float("nan"),
                      "sd": float(a[ok].std(ddof=1)) if ok.sum() > 1 else float("nan"),
                      "n": int(ok.sum())}
            if n != names[0]:
                d = a - vals[names[0]]
                d = d[np.isfinite(d)]
                row[n]["shift"] = float(d.mean()) if d.size else float("nan")
                se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
                row[n]["shift_se"] = se
                # the half-width of the shift's 95 % confidence interval (paired t, n - 1 dof)
                row[n]["shift_ci95"] = (float(t_dist.ppf(0.975, d.size - 1) * se) if d.size > 1
                                        else float("nan"))
        out[q] = row
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=256)
    ap.add_argument("--alpha", type=float, action="append", help="default: 0 and 1e-3")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 1..n")
    ap.add_argument("--variant", action="append", choices=list(VARIANTS),
                    help=f"the first is the reference; default: {' '.join(DEFAULT)}")
    ap.add_argument("--json", help="default results/bench/relax_modes.json")
    ns = ap.parse_args(argv)
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    alphas = ns.alpha or [0.0, 0.001]
    variants = ns.variant or list(DEFAULT)
    if len(set(variants)) != len(variants) or len(variants) < 2:
        ap.error("--variant: at least two, each once")
    out = {"machine": C.machine(), "provenance": C.provenance(), "command": " ".join(sys.argv),
           "N": ns.N, "variants": {v: VARIANTS[v] for v in variants}, "alpha": {}}
    with C.Load() as ld:
        for alpha in alphas:
            runs = []
            for seed in range(1, ns.seeds + 1):
                r = {}
                for name in variants:
                    r[name] = one_run(spec(ns.N, alpha, seed, name))
                    log(f"alpha={alpha:g} seed={seed} {name:10s}: CPU {r[name]['cpu_s']:.1f} s, "
                        f"steps {r[name]['steps']}, phi_p0 {r[name]['phi_p0_compression']:.4f} / "
                        f"{r[name]['phi_p0_decompression']:.4f}, loops p "
                        f"{r[name]['loop_p']:.3g} G {r[name]['loop_G']:.3g}")
                runs.append(r)
            out["alpha"][str(alpha)] = {"runs": runs, "summary": summarise(runs)}
    out.update(ld.record)
    path = Path(ns.json) if ns.json else C.OUT / "relax_modes.json"
    C.dump(out, path)
    log(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
