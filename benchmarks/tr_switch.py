"""Where along the compression a longer T_R moves the repulsive jamming point (docs/benchmarks.md,
"Relaxation modes over whole protocols", the T_R scan).

    python benchmarks/tr_switch.py --alpha 0 --json results/bench/tr_switch_a0.0.json
    python benchmarks/tr_switch.py --alpha 0 --T-long 3000 --switch 0.3 --switch 0.67 \
        --json results/bench/tr_switch3000_a0.0.json
    python benchmarks/report.py tr_switch0 tr_switch3000

``benchmarks/relax_modes.py`` finds that a fixed T_R = 1000 jams the alpha = 0 packings about
0.01 higher in phi than T_R = 100, at dphi = 1e-3 and 1e-4. This script compresses the same
random packings (the quick-paper grid: 0.30 by dphi = 1e-3, here only up to PHI_END) with the
seed's fixed relaxation, T_R = 100 below a switching packing fraction phi_s and T_R = 1000 from
phi_s on, and records phi_{p=0} on compression (``hysteresis.phi_p0``, the study's definition),
p and Z at PHI_AT, and Steinhardt's bond order Q_6 (``engine.bond_order``, 12 nearest
neighbours) at phi = 0.60 and PHI_AT: a crystallising packing jams denser. phi_s above
PHI_END is the fixed T_R = 100 throughout and phi_s = 0.30 the fixed T_R = 1000 throughout: the same steps by the same kernels as ``relax_modes.py``'s
``fixed100`` and ``fixed1000`` on compression (tests/test_benchmarks.py checks phi_{p=0} and p
and Z at PHI_AT against ``engine.run`` bitwise, on a small case that jams below PHI_AT). A
packing that has not jammed by PHI_END has phi_{p=0} NaN here, where relax_modes.py, which
compresses to 0.68, may find one. If the longer T_R matters only near jamming, phi_{p=0} jumps
from the one to the other as phi_s passes the jamming point; if it matters in the dense fluid
below, it moves already for phi_s well below it.

The states are stepped as ``engine.run`` steps the phi protocol (``Simulation.rescale``, then
``Simulation.relax`` in the fixed mode) and measured by ``protocols.measure_state``, which does
not change the trajectory; G is not measured.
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
from relax_modes import at_phi, summarise  # noqa: E402

PHI_START, DPHI, PHI_END, PHI_AT = 0.30, 1e-3, 0.66, 0.66
T_SHORT, T_LONG = 100.0, 1000.0
Q6_AT = (0.6, PHI_AT)  # where the bond order Q_6 (engine.bond_order) is recorded
SWITCH = (0.30, 0.50, 0.58, 0.61, 0.63, 0.67)  # phi_s; 0.67 > PHI_END: T_SHORT throughout


def compress(N, alpha, seed, phi_s, t_long=T_LONG):
    """One compression from PHI_START to PHI_END, T_SHORT below phi_s and ``t_long`` from it: phi_{p=0}, p and Z at PHI_AT, Q_6 at Q6_AT, CPU s, MD+FIRE steps."""
    import xarray as xr

    import engine
    from engine import protocols
    from engine.simulation import Simulation
    from workflow.analysis.hysteresis import phi_p0
    spec, long = (engine.RunSpec.model_validate({
        "N": N, "alpha": alpha, "seed": seed,
        "phi": {"phi_initial": PHI_START, "phi_max": PHI_END, "phi_min": PHI_START,
                "dphi": DPHI}, "relax": {"mode": "fixed", "time": T}}) for T in (T_SHORT, t_long))
    steps = [s for s in protocols.plan(spec) if s.branch == "compression"]
    t = time.process_time()
    sim = Simulation(engine.random_packing(N, PHI_START, seed, alpha), eta=spec.engine.eta,
                     dt=spec.engine.dt, skin=spec.engine.skin, run_id=f"tr_switch {phi_s}")
    rows = {"phi": [], "p": [], "n_contacts": [], "Z": []}
    q6 = {}
    n_steps = 0
    for step in steps:
        sim.phi_label = step.phi
        sim.rescale(step.phi)
        rx = (long if step.phi >= phi_s - 1e-12 else spec).relax  # (as engine.run calls it)
        relax = sim.relax(rx.time, mode=rx.mode, force_tol=rx.force_tol, ke_tol=rx.ke_tol,
                          time_max=rx.time_max, fire_first=rx.fire_first)
        n_steps += relax.steps
        pk, _, row = protocols.measure_state(sim, spec.engine.eta)
        q6.update((f"Q6_{at:g}", engine.bond_order(pk)) for at in Q6_AT
                  if abs(step.phi - at) < 1e-9)
        for k in rows:
            rows[k].append(step.phi if k == "phi" else row[k])
    cpu = time.process_time() - t
    n = len(steps)
    ds = xr.Dataset({k: ("state", np.asarray(v, float)) for k, v in rows.items() if k != "phi"},
                    coords={"state": np.arange(n), "phi": ("state", np.asarray(rows["phi"])),
                            "branch": ("state", np.array(["compression"] * n))})
    return {"phi_p0_compression": phi_p0(ds, "compression", spec.p_tol),
            f"p_{PHI_AT}": at_phi(ds, "p", PHI_AT), f"Z_{PHI_AT}": at_phi(ds, "Z", PHI_AT),
            **q6, "cpu_s": cpu, "steps": int(n_steps)}


def label(phi_s, t_long=T_LONG):
    """The variant's name in the JSON and the report: t_long from phi_s on."""
    return f"T_R {T_SHORT:g}" if phi_s > PHI_END else f"T_R {t_long:g} from {phi_s:g}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=256)
    ap.add_argument("--alpha", type=float, default=0.0)
    ap.add_argument("--seeds", type=int, default=5, help="seeds 1..n")
    ap.add_argument("--switch", type=float, action="append",
                    help=f"phi_s (repeatable); default {' '.join(map(str, SWITCH))}")
    ap.add_argument("--T-long", type=float, default=T_LONG, help=f"default {T_LONG:g}")
    ap.add_argument("--json", help="default results/bench/tr_switch.json")
    ns = ap.parse_args(argv)
    switch = sorted(ns.switch or SWITCH, reverse=True)  # (the reference first: latest switch)
    bad = [s for s in switch if not PHI_START <= s < 1.0]
    if bad:
        ap.error(f"--switch {bad[0]}: must be in [{PHI_START}, 1) (above {PHI_END}: never)")
    out = {"machine": C.machine(), "provenance": C.provenance(), "command": " ".join(sys.argv),
           "N": ns.N, "dphi": DPHI, "T_short": T_SHORT, "T_long": ns.T_long, "phi_at": PHI_AT,
           "switch": switch, "alpha": {}}
    runs = []
    with C.Load() as ld:
        for seed in range(1, ns.seeds + 1):
            r = {}
            for s in switch:
                x = r[label(s, ns.T_long)] = compress(ns.N, ns.alpha, seed, s, ns.T_long)
                print(f"seed={seed} {label(s, ns.T_long)}: phi_p0 {x['phi_p0_compression']:.4f}, p "
                      f"{x[f'p_{PHI_AT}']:.4g}, Z {x[f'Z_{PHI_AT}']:.3f}, Q6 {x[f'Q6_{PHI_AT}']:.3f}, "
                      f"CPU {x['cpu_s']:.1f} s",
                      file=sys.stderr, flush=True)
            runs.append(r)
    # (relax_modes.py's layout: report.py's relax_modes renders it, with the same summary)
    out["alpha"][str(ns.alpha)] = {"runs": runs, "summary": summarise(runs)}
    out.update(ld.record)
    path = Path(ns.json) if ns.json else C.OUT / "tr_switch.json"
    C.dump(out, path)
    print(f"written {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
