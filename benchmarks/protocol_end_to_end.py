"""The seed's phi protocol end to end: fixed vs converged relaxation, measured in windows (issue 10).

    python benchmarks/protocol_end_to_end.py --alpha 0.0            # N = 4000, windows, ~1 h
    python benchmarks/protocol_end_to_end.py --alpha 0.001 --G 10   # plus linear-response G
    python benchmarks/protocol_end_to_end.py --quick                # N = 500, a few minutes
    python benchmarks/protocol_end_to_end.py --full --N 1000        # the whole protocol, for real

The protocol (``sweeps/paper.toml``): N = 4000, eta = 1, dt = 0.05, states at phi = 0.01 + k 1e-4
up to 0.68 (6701 states), then down by 1e-4 to phi_min = 0.50 (1800 states), T_R = 100 tau per
state. ``fixed``: every state runs T_R (the seed; the engine's exact free-flight shortcuts still
skip whole steps where no pair interacts). ``converged``: the same damped dynamics, stopped as
soon as the packing is at rest (max |F_i| < force_tol = 1e-10, kinetic energy per non-rattler
< force_tol^2), a moving gas runs T_R like the fixed mode, a solid (``Contacts.solid``) not at
rest after T_R is finished by FIRE (``Simulation.relax``). ``converged:fire`` (``relax.fire_first``): FIRE at
once after each small step from a minimum, a different protocol (other minima; docs/accuracy.md).
A fixed-mode run is hours of compute, so the script measures windows and extrapolates:

1. **Ladder** (not timed): from ``random_packing(N, 0.01)`` the same protocol with a coarse step
   ``--ladder-dphi`` (2e-3) in converged mode up to 0.68 and down to 0.50, keeping the state
   (positions, velocities, L) at the start of every window.
2. **Windows**: from each kept state, in each mode, ``--burn`` states at dphi = 1e-4 (not
   timed: they turn the coarse ladder's state into one of the fine protocol), then ``--states``
   timed states. Each state is exactly the driver's state body (``engine.driver.run``): rescale,
   ``Simulation.relax``, ``protocols.measure_state``; with ``--G k`` also
   ``mechanics.measure_G_at`` (linear response) at every timed state where the packing is rigid,
   timed separately, to estimate the cost of G every k states. Per state: wall and CPU time of
   each part, MD steps integrated and skipped, p, Z.
3. **Extrapolation**: per branch, the mean per-state cost of each window is assigned to the
   window's mid phi; the cost of every state of the real protocol (``protocols.plan``) is the
   linear interpolation in phi between window mids (constant beyond the outermost windows);
   the total is the sum. The same for the CPU time (what an idle core would take, up to cache
   contention) and for the G cost (interpolated the same way, times the fraction of states
   that get G, at states where the packing is rigid, else G = 0 costs nothing).
4. Agreement of the modes: p and Z of the two modes at the same phi within each window
   (both start from the same state; after the burn-in they have diverged by as much as their
   relaxations differ).

``--full`` instead runs ``engine.run`` on the whole protocol in the given modes (feasible at
N = 1000 or with a coarser ``--dphi``) and compares with the windows' extrapolation at the same
N, which validates the method.

``--residual decompression:0.55,...`` (needs the ladder) relaxes a few states of each named window in
the converged mode and reports where the residual force of the last sits: in the non-rattler
network or on rattlers (``residual_forces``).

Also printed: the cost of the protocol for a code without shortcuts that integrates every step
of T_R at the measured kernel rate (``no_shortcut_estimate``), and the same at LAMMPS's measured
rate if ``--lammps-rate`` is given (atom-steps/s), to show what users would otherwise pay.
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

COMPRESSION_WINDOWS = (0.01, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.55, 0.58, 0.60, 0.62, 0.63,
                       0.64, 0.65, 0.66, 0.67)
DECOMPRESSION_WINDOWS = (0.678, 0.67, 0.66, 0.64, 0.62, 0.60, 0.58, 0.55, 0.52)
QUICK_COMP = (0.01, 0.30, 0.55, 0.64, 0.67)
QUICK_DECOMP = (0.678, 0.60)


def make_spec(N, alpha, mode, dphi=1e-4, G="none", seed=1, force_tol=1e-10, G_every=1):
    """The protocol's RunSpec; ``mode`` "fixed[:<T_R>]" (default T_R = 100 tau, the seed's) or
    "converged[:<force_tol>][:fire]" (``fire``: relax.fire_first, FIRE at once after each
    step); either may end in ":skin=<s>" (engine.skin, the Verlet skin; default the
    engine's)."""
    from engine.spec import RunSpec
    mode, *opts = mode.split(":")
    fire = "fire" in opts
    skins = [float(o[5:]) for o in opts if o.startswith("skin=")]
    nums = [float(o) for o in opts if o != "fire" and not o.startswith("skin=")]
    time = nums[0] if nums and mode == "fixed" else 100.0
    if nums and mode == "converged":
        force_tol = nums[0]
    return RunSpec.model_validate({
        "N": N, "alpha": alpha, "seed": seed,
        "phi": {"phi_initial": 0.01, "phi_max": 0.68, "phi_min": 0.50, "dphi": dphi},
        "relax": {"mode": mode, "time": time, "force_tol": force_tol, "fire_first": fire},
        "measure": {"G": {"method": G, "every": G_every}},
        "engine": {"dt": 0.05, "eta": 1.0, **({"skin": skins[0]} if skins else {})}})


def _clock():
    return time.perf_counter(), time.process_time()


def _since(t):
    w, c = _clock()
    return w - t[0], c - t[1]


def run_state(sim, spec, phi, branch, G_spec=None):
    """One state of ``engine.driver.run`` (phi protocol), with each part timed."""
    from engine import mechanics, protocols
    t0 = _clock()
    sim.phi_label = phi
    sim.rescale(phi)
    t_rescale = _since(t0)
    t1 = _clock()
    rx = spec.relax
    relax = sim.relax(rx.time, mode=rx.mode, force_tol=rx.force_tol, ke_tol=rx.ke_tol,
                      time_max=rx.time_max, fire_first=rx.fire_first)
    t_relax = _since(t1)
    t2 = _clock()
    pk, c, row = protocols.measure_state(sim, spec.engine.eta)
    t_measure = _since(t2)
    t_total = _since(t0)
    rec = {"phi": phi, "branch": branch, "wall": t_total[0], "cpu": t_total[1],
           "rescale_wall": t_rescale[0], "relax_wall": t_relax[0], "relax_cpu": t_relax[1],
           "measure_wall": t_measure[0], "measure_cpu": t_measure[1],
           "steps": int(relax.steps), "skipped": int(relax.skipped), "time": relax.time,
           "converged": bool(relax.converged), "p": row["p"], "Z": row["Z"],
           "n_rattlers": row["n_rattlers"], "rigid": bool(c.rigid), "max_force": row["max_force"]}
    if G_spec is not None:
        t3 = _clock()
        G, info = mechanics.measure_G_at(pk, G_spec, 0, c)
        tg = _since(t3)
        rec.update(G=G, G_wall=tg[0], G_cpu=tg[1])
    return rec


def ladder_dir(N, alpha, dphi, seed=1):
    """Where ``ladder`` keeps its window states (``<branch>_<phi0>.npz``)."""
    return C.OUT / "protocol" / f"ladder_N{N}_a{alpha}_s{seed}_d{dphi}"


def ladder_state(N, alpha, dphi, branch, phi0, seed=1):
    """The ladder's state at the start of window (branch, phi0), as a ``Packing``."""
    return C.load_packing(ladder_dir(N, alpha, dphi, seed) / f"{branch}_{phi0:.4f}.npz")


def ladder(N, alpha, comp_windows, decomp_windows, dphi, seed=1, log=print):
    """Coarse converged-mode protocol; the (x, v, L) state at each window start (``Packing``),
    cached; it stops once every wanted state is saved."""
    import engine
    from engine.simulation import Simulation
    spec = make_spec(N, alpha, "converged", dphi=dphi, seed=seed)
    cache = ladder_dir(N, alpha, dphi, seed)
    wanted = [("compression", p) for p in comp_windows] + [("decompression", p)
                                                           for p in decomp_windows]
    paths = {w: cache / f"{w[0]}_{w[1]:.4f}.npz" for w in wanted}
    if all(p.exists() for p in paths.values()):
        return {w: C.load_packing(p) for w, p in paths.items()}
    sim = Simulation(engine.random_packing(N, 0.01, seed, alpha), eta=1.0, dt=0.05)
    up = np.round(np.arange(0.01, 0.68 + 1e-12, dphi), 10)
    if up[-1] < 0.68 - 1e-12:
        up = np.append(up, 0.68)
    down = np.round(0.68 - dphi * np.arange(1, int(round(0.18 / dphi)) + 1), 10)
    t0 = time.perf_counter()
    todo = sorted(comp_windows)
    for phi in up:
        run_state(sim, spec, float(phi), "compression")
        while todo and todo[0] <= phi + 1e-12:
            C.save_packing(sim.packing(), paths[("compression", todo.pop(0))])
        if not todo and not decomp_windows:
            break  # (every wanted state saved)
    todo = sorted(decomp_windows, reverse=True)
    for phi in down if todo else ():
        run_state(sim, spec, float(phi), "decompression")
        while todo and todo[0] >= phi - 1e-12:
            C.save_packing(sim.packing(), paths[("decompression", todo.pop(0))])
        if not todo:
            break
    log(f"ladder N={N} alpha={alpha}: {time.perf_counter() - t0:.0f} s")
    return {w: C.load_packing(p) for w, p in paths.items()}


def window(pk, spec, branch, phi0, burn, states, dphi=1e-4, G_spec=None, shortcuts=True,
           G_states=4):
    """``burn`` untimed then ``states`` timed states from packing ``pk`` at phi0 (G measured at
    the first ``G_states`` timed states)."""
    from engine.simulation import Simulation
    sim = Simulation(pk, eta=spec.engine.eta, dt=spec.engine.dt, skin=spec.engine.skin,
                     shortcuts=shortcuts)
    sgn = 1.0 if branch == "compression" else -1.0
    phis = [round(phi0 + sgn * dphi * (k + 1), 10) for k in range(burn + states)]
    rows = []
    for k, phi in enumerate(phis):
        rec = run_state(sim, spec, phi, branch,
                        G_spec if burn <= k < burn + G_states else None)
        if k >= burn:
            rows.append(rec)
    return rows


def summarise_window(rows):
    keys = ("wall", "cpu", "relax_wall", "relax_cpu", "measure_wall", "measure_cpu", "steps",
            "skipped")
    out = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    out["phi_mid"] = float(np.mean([r["phi"] for r in rows]))
    out["converged_fraction"] = float(np.mean([r["converged"] for r in rows]))
    out["rigid_fraction"] = float(np.mean([r["rigid"] for r in rows]))
    g = [r for r in rows if "G_cpu" in r and r["rigid"]]
    if g:
        out["G_wall"] = float(np.mean([r["G_wall"] for r in g]))
        out["G_cpu"] = float(np.mean([r["G_cpu"] for r in g]))
    return out


def extrapolate(windows, plan_phis, key):
    """Sum over the protocol's states of the per-state cost interpolated in phi (docstring)."""
    total = 0.0
    for branch, phis in plan_phis.items():
        w = sorted((s["phi_mid"], s.get(key, 0.0)) for (b, _), s in windows.items()
                   if b == branch and key in s)
        if not w:
            continue
        x, y = np.array(w).T
        total += float(np.sum(np.interp(phis, x, y)))
    return total


def plan_phis(dphi=1e-4, phi_min=0.50):
    from engine.protocols import phi_grid
    comp, decomp = phi_grid(0.01, 0.68, phi_min, dphi)
    return {"compression": comp, "decompression": decomp}


def rigid_fraction_curve(windows, plan):
    """Fraction of the protocol's states that are rigid (where G costs a solve)."""
    n = 0.0
    for branch, phis in plan.items():
        w = sorted((s["phi_mid"], s["rigid_fraction"]) for (b, _), s in windows.items()
                   if b == branch)
        x, y = np.array(w).T
        n += float(np.sum(np.interp(phis, x, y)))
    return n


def measure_windows(N, alpha, comp, decomp, burn, states, ladder_dphi, G_every, modes,
                    log=print):
    snaps = ladder(N, alpha, comp, decomp, ladder_dphi, log=log)
    G_spec = make_spec(N, alpha, "converged", G="linear_response") if G_every else None
    result = {m: {} for m in modes}
    agreement = []
    G_mode = next((m for m in modes if m.startswith("converged")), None)
    for (branch, phi0), pk in snaps.items():
        per_mode = {}
        for mode in modes:
            spec = make_spec(N, alpha, mode)
            with C.Load() as ld:
                rows = window(pk, spec, branch, phi0, burn, states,
                              G_spec=G_spec if mode == G_mode else None)
            s = summarise_window(rows)
            s.update(ld.record, rows=rows)
            result[mode][(branch, phi0)] = s
            per_mode[mode] = rows
            log(f"  N={N} a={alpha} {branch:13s} {phi0:.3f} {mode:9s}: "
                f"{s['wall']:.3f} s/state wall, {s['cpu']:.3f} CPU, steps {s['steps']:.0f}, "
                f"skipped {s['skipped']:.0f}, rigid {s['rigid_fraction']:.2f}"
                + (f", G {s['G_cpu']:.2f} s" if "G_cpu" in s else "") + f"  load {ld.after}")
        f = per_mode.get("fixed")
        for mode in modes:
            if f is None or mode == "fixed":
                continue
            c = per_mode[mode]
            dp = [abs(a["p"] - b["p"]) for a, b in zip(f, c)]
            rel = [abs(a["p"] - b["p"]) / max(abs(a["p"]), 1e-7) for a, b in zip(f, c)]
            dz = [abs(a["Z"] - b["Z"]) for a, b in zip(f, c)]
            agreement.append({"mode": mode, "branch": branch, "phi0": phi0,
                              "max_abs_dp": max(dp), "max_rel_dp": max(rel),
                              "max_abs_dZ": max(dz),
                              "max_force_fixed": max(a["max_force"] for a in f),
                              "max_force_mode": max(b["max_force"] for b in c),
                              "p_fixed_last": f[-1]["p"], "Z_fixed_last": f[-1]["Z"],
                              "p_mode_last": c[-1]["p"], "Z_mode_last": c[-1]["Z"]})
    return result, agreement


def full_runs(N, alpha, modes, dphi, G=None, log=print):
    """``engine.run`` on the whole protocol (the real driver), per mode: wall time and rows."""
    import engine
    out = {}
    for mode in modes:
        spec = make_spec(N, alpha, mode, dphi=dphi, G="linear_response" if G else "none",
                         G_every=G or 1)
        with C.Load() as ld:
            t = _clock()
            ds = engine.run(spec)
            w, c = _since(t)
        out[mode] = {"wall_s": w, "cpu_s": c, "states": int(ds.sizes["state"]), **ld.record,
                     "engine_total_wall_time": float(ds.attrs["total_wall_time"]),
                     "phi": ds.phi.values, "branch": ds.branch.values, "p": ds.p.values,
                     "Z": ds.Z.values, "state_wall": ds.wall_time.values,
                     "relax_steps": ds.relax_steps.values, "relax_skipped": ds.relax_skipped.values,
                     "converged": ds.converged.values, "max_force": ds.max_force.values,
                     "kinetic_energy": ds.kinetic_energy.values, "G": ds.G.values}
        if G:
            g = np.isfinite(ds.G.values)
            out[mode]["G_states"] = int(g.sum())
            out[mode]["G_nonzero_states"] = int((ds.G.values[g] != 0).sum())
        log(f"full run N={N} alpha={alpha} {mode}: {w:.0f} s wall, {c:.0f} s CPU, "
            f"{out[mode]['states']} states")
    if "fixed" in out:
        f = out["fixed"]
        out["agreement"] = {}
        for mode in modes:
            if mode == "fixed":
                continue
            c = out[mode]
            n = min(f["states"], c["states"])
            out["agreement"][mode] = {
                "max_abs_dp": float(np.max(np.abs(f["p"][:n] - c["p"][:n]))),
                "max_abs_dZ": float(np.max(np.abs(f["Z"][:n] - c["Z"][:n])))}
    for m in modes:
        for k in ("phi", "branch", "p", "Z", "state_wall", "relax_steps", "relax_skipped",
                  "converged", "max_force", "kinetic_energy", "G"):
            out[m][k] = np.asarray(out[m][k]).tolist()
    return out


def per_step_costs(N, alpha, ladder_dphi=2e-3, steps=400, lammps=True, log=print):
    """CPU time per MD step at every window's state: engine kernel (no shortcuts) and LAMMPS.

    From each ladder state, ``steps`` steps of ``Simulation(shortcuts=False).advance`` and of
    LAMMPS ``run`` (granular hooke + velocity damping, table for alpha > 0; see
    ``lammps_compare``), thread CPU time. Gives the cost of a code that integrates every step of
    T_R at every state, as LAMMPS would, interpolated in phi over the protocol like the windows.
    """
    import glob
    from engine.simulation import Simulation
    out = {}
    for path in sorted(glob.glob(str(ladder_dir(N, alpha, ladder_dphi) / "*.npz"))):
        name = Path(path).stem
        branch, phi0 = name.split("_")
        pk = C.load_packing(path)
        sim = Simulation(pk, shortcuts=False)
        sim.advance(5)
        t0 = time.thread_time()
        sim.advance(steps)
        rec = {"branch": branch, "phi_mid": float(phi0), "engine_step_cpu":
               (time.thread_time() - t0) / steps}
        if lammps:
            import lammps_compare as LC
            lm = LC.Lammps(pk, "granular")
            try:
                lm.run(0)
                lm.run(5, pre=False)
                t0 = time.thread_time()
                lm.run(steps, pre=False)
                rec["lammps_step_cpu"] = (time.thread_time() - t0) / steps
            finally:
                lm.close()
        out[(branch, float(phi0))] = rec
        log(f"  per-step {branch} {phi0}: engine {1e3 * rec['engine_step_cpu']:.3f} ms"
            + (f", LAMMPS {1e3 * rec['lammps_step_cpu']:.3f} ms" if lammps else ""))
    plan = plan_phis()
    steps_per_state = 2000
    res = {"engine_no_shortcuts_cpu_s": steps_per_state * extrapolate(out, plan,
                                                                       "engine_step_cpu")}
    if lammps:
        res["lammps_cpu_s"] = steps_per_state * extrapolate(out, plan, "lammps_step_cpu")
        res["lammps_over_engine_no_shortcuts"] = (res["lammps_cpu_s"]
                                                  / res["engine_no_shortcuts_cpu_s"])
    res["per_window"] = {f"{b}:{p}": r for (b, p), r in out.items()}
    return res


def equivalent_fixed_time(N, alpha, windows, force_tol=1e-10, ladder_dphi=2e-3, dphi=1e-4,
                          time_cap=2e4, log=print):
    """Damped-dynamics time for one protocol step to reach the converged mode's accuracy.

    From the ladder state of each window in ``windows`` ((branch, phi0) pairs): one step of
    dphi, then the seed's damped dynamics (no FIRE) until max |F_i| < force_tol and kinetic
    energy per non-rattler < force_tol^2, up to ``time_cap``. This is the T_R a fixed-mode run
    would need to be as accurate as the converged mode (docs/accuracy.md, relax knob: at
    alpha = 0 near jamming a fixed T_R reaches 1e-3 only at 3000 tau).
    """
    from engine.simulation import Simulation
    out = []
    for branch, phi0 in windows:
        sim = Simulation(ladder_state(N, alpha, ladder_dphi, branch, phi0))
        phi = phi0 + (dphi if branch == "compression" else -dphi)
        sim.rescale(phi)
        nmax = int(time_cap / sim.dt)
        t0 = time.process_time()
        done, skipped, conv = sim.advance(nmax, ftol=force_tol, ketol=force_tol**2,
                                          check_every=10, kemask_rattlers=True)
        cpu = time.process_time() - t0
        rec = {"branch": branch, "phi0": phi0, "converged": bool(conv),
               "time_needed": (done + skipped) * sim.dt, "cpu_s": cpu,
               "cpu_per_tau": cpu / max((done + skipped) * sim.dt, 1e-12)}
        out.append(rec)
        log(f"  equivalent T_R {branch} {phi0}: {rec['time_needed']:.0f} tau "
            f"({'converged' if conv else 'not converged'}), {cpu:.1f} s CPU")
    return out


def residual_forces(N, alpha, windows, states=3, force_tol=1e-10, ladder_dphi=2e-3, dphi=1e-4,
                    log=print):
    """Where the residual force of the converged mode's unconverged states sits.

    From the ladder state of each window in ``windows`` ((branch, phi0) pairs), ``states``
    states of the seed's protocol in the default converged mode (``run_state``); at the last,
    the net force |F_i| of every particle (``observables.net_forces``), split into rattlers and
    the non-rattler network (``engine.contacts``): how many exceed force_tol and a few larger
    thresholds, their median and maximum. It tells whether a state that reaches time_max
    unconverged is held back by a few loosely attached particles or by the whole network.
    Also the linear-response G of that state: its CPU time and which solver gave it
    (``Modulus.info``: CG's iterations and why it stopped).
    """
    import engine
    from engine.elasticity import shear_modulus_details
    from engine.observables import net_forces
    from engine.simulation import Simulation
    spec = make_spec(N, alpha, "converged", dphi=dphi, force_tol=force_tol)
    out = []
    for branch, phi0 in windows:
        sim = Simulation(ladder_state(N, alpha, ladder_dphi, branch, phi0), eta=1.0, dt=0.05)
        sgn = 1.0 if branch == "compression" else -1.0
        rows = [run_state(sim, spec, round(phi0 + sgn * dphi * (k + 1), 10), branch)
                for k in range(states)]
        pk = sim.packing()
        f = np.sqrt((net_forces(pk) ** 2).sum(axis=1))
        c = engine.contacts(pk)
        t0 = time.process_time()
        G = shear_modulus_details(pk, equilibrium_tol=None)
        rec = {"branch": branch, "phi0": phi0, "phi": rows[-1]["phi"], "Z": c.Z,
               "n_rattlers": int(c.n_rattlers), "steps": [r["steps"] for r in rows],
               "converged": [r["converged"] for r in rows], "time": rows[-1]["time"],
               "G": G.value, "G_cpu": time.process_time() - t0, "G_solve": G.info}
        for part, mask in (("network", ~c.rattler), ("rattlers", c.rattler)):
            fp = f[mask]
            rec[part] = {"n": int(mask.sum()),
                         "max": float(fp.max()) if fp.size else 0.0,
                         "median": float(np.median(fp)) if fp.size else 0.0,
                         "above": {f"{t:g}": int((fp > t).sum())
                                   for t in (force_tol, 1e-9, 1e-8, 1e-7)}}
        out.append(rec)
        log(f"  residual {branch} {rec['phi']}: Z {c.Z:.3f}, converged {rec['converged']}; "
            f"network max {rec['network']['max']:.2g} median {rec['network']['median']:.2g} "
            f"({rec['network']['above'][f'{force_tol:g}']}/{rec['network']['n']} above "
            f"{force_tol:g}); rattlers max {rec['rattlers']['max']:.2g}; G {G.value:.4g} in "
            f"{rec['G_cpu']:.2f} s CPU, {G.info}")
    return out


def _add_to_json(ns, N, key, measure, log):
    """Run ``measure(data)`` (the protocol JSON of this N and alpha) and store its result, with
    the load, machine and provenance, under ``key``."""
    import json
    path = Path(ns.json or C.OUT / f"protocol_N{N}_a{ns.alpha}.json")
    data = json.loads(path.read_text())
    with C.Load() as ld:
        res = measure(data)
    data[key] = {**res, **ld.record, "machine": C.machine(), "provenance": C.provenance()}
    C.dump(data, path)
    log(f"written {path}")
    return data[key]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=4000)
    ap.add_argument("--alpha", type=float, default=0.0)
    ap.add_argument("--quick", action="store_true", help="N = 500, five windows")
    ap.add_argument("--states", type=int, default=12, help="timed states per window")
    ap.add_argument("--burn", type=int, default=3, help="untimed states per window")
    ap.add_argument("--ladder-dphi", type=float, default=2e-3)
    ap.add_argument("--G", type=int, default=0, help="estimate linear-response G every G states")
    ap.add_argument("--modes", default="fixed,converged,converged:1e-6,converged:fire,"
                                       "converged:1e-6:fire",
                    help="comma-separated: fixed, converged[:<force_tol>][:fire]")
    ap.add_argument("--full", action="store_true", help="run the whole protocol for real")
    ap.add_argument("--dphi", type=float, default=1e-4, help="dphi of --full runs")
    ap.add_argument("--kernel-rate", type=float, default=None,
                    help="engine atom-steps/s for the no-shortcut estimate (default: measured)")
    ap.add_argument("--lammps-rate", type=float, default=None,
                    help="LAMMPS atom-steps/s for the what-users-would-pay estimate")
    ap.add_argument("--per-step", action="store_true",
                    help="only: per-step CPU cost of the engine without shortcuts and of LAMMPS "
                         "at every window state (needs the ladder), added to the windows' JSON")
    ap.add_argument("--equivalent", action="store_true",
                    help="only: damped-dynamics time a fixed-mode step needs to reach the "
                         "converged mode's force_tol, at the rigid windows (added to the JSON)")
    ap.add_argument("--residual", metavar="BRANCH:PHI,...",
                    help="only: where the residual force of the converged mode's states sits "
                         "(network or rattlers) at these windows (needs the ladder), added to "
                         "the JSON; e.g. decompression:0.55,compression:0.55")
    ap.add_argument("--json", help="write the result here (default results/bench/...)")
    ns = ap.parse_args(argv)
    modes = ns.modes.split(",")
    N = 500 if ns.quick else ns.N
    comp, decomp = (QUICK_COMP, QUICK_DECOMP) if ns.quick else (COMPRESSION_WINDOWS,
                                                                 DECOMPRESSION_WINDOWS)
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    if ns.equivalent:
        def equivalent(data):
            wins = [(b, float(p)) for b, p in (k.split(":") for k, s in
                                               data["windows"]["fixed"].items()
                                               if s["rigid_fraction"] > 0.5)]
            if len(wins) > 8:  # a spread-out subset: the cost is up to time_cap per state
                wins = [wins[k] for k in np.linspace(0, len(wins) - 1, 8).round().astype(int)]
            return {"force_tol": 1e-10,
                    "states": equivalent_fixed_time(N, ns.alpha, wins, ladder_dphi=ns.ladder_dphi,
                                                    log=log)}
        _add_to_json(ns, N, "equivalent_fixed", equivalent, log)
        return 0
    if ns.residual:
        wins = [(b, float(p)) for b, p in (w.split(":") for w in ns.residual.split(","))]
        _add_to_json(ns, N, "residual", lambda data: {"states": residual_forces(
            N, ns.alpha, wins, ladder_dphi=ns.ladder_dphi, log=log)}, log)
        return 0
    if ns.per_step:
        ok, detail = C.lammps_status()
        r = _add_to_json(ns, N, "per_step", lambda data: dict(
            per_step_costs(N, ns.alpha, ns.ladder_dphi, lammps=ok, log=log), lammps=detail), log)
        log(f"engine without shortcuts {r['engine_no_shortcuts_cpu_s'] / 3600:.2f} h CPU; "
            f"LAMMPS {r.get('lammps_cpu_s', float('nan')) / 3600:.2f} h CPU")
        return 0
    out = {"machine": C.machine(), "provenance": C.provenance(), "N": N, "alpha": ns.alpha,
           "command": " ".join(sys.argv)}
    if ns.full:
        out["full"] = full_runs(N, ns.alpha, modes, ns.dphi, ns.G or None, log=log)
    else:
        res, agreement = measure_windows(N, ns.alpha, comp, decomp, ns.burn, ns.states,
                                         ns.ladder_dphi, ns.G, modes, log=log)
        plan = plan_phis()
        n_states = sum(len(v) for v in plan.values())
        est = {}
        for mode, wins in res.items():
            est[mode] = {"wall_s": extrapolate(wins, plan, "wall"),
                         "cpu_s": extrapolate(wins, plan, "cpu"),
                         "relax_cpu_s": extrapolate(wins, plan, "relax_cpu"),
                         "measure_cpu_s": extrapolate(wins, plan, "measure_cpu"),
                         "md_steps": extrapolate(wins, plan, "steps"),
                         "skipped_steps": extrapolate(wins, plan, "skipped")}
            if ns.G and any("G_cpu" in w for w in wins.values()):
                # only rigid states cost a solve: weight by the rigid fraction per window
                for s in wins.values():
                    s["G_cpu_eff"] = s.get("G_cpu", 0.0) * s["rigid_fraction"]
                    s["G_wall_eff"] = s.get("G_wall", 0.0) * s["rigid_fraction"]
                est[mode]["G_every"] = ns.G
                est[mode]["G_cpu_s"] = extrapolate(wins, plan, "G_cpu_eff") / ns.G
                est[mode]["G_wall_s"] = extrapolate(wins, plan, "G_wall_eff") / ns.G
                est[mode]["rigid_states"] = rigid_fraction_curve(wins, plan)
                est[mode]["with_G_cpu_s"] = est[mode]["cpu_s"] + est[mode]["G_cpu_s"]
                est[mode]["with_G_wall_s"] = est[mode]["wall_s"] + est[mode]["G_wall_s"]
        for mode in modes:
            if mode != "fixed" and "fixed" in est:  # against the seed's T_R = 100
                est[mode]["speedup_over_fixed_wall"] = est["fixed"]["wall_s"] / est[mode]["wall_s"]
                est[mode]["speedup_over_fixed_cpu"] = est["fixed"]["cpu_s"] / est[mode]["cpu_s"]
        rate = ns.kernel_rate
        if rate is None:
            from lammps_compare import time_engine
            pk = C.bench_configuration(N, 0.66, ns.alpha)
            time_engine(pk, 10)
            rate = max(N * 1000 / time_engine(pk, 1000)[0][1] for _ in range(3))
        all_steps = n_states * 2000
        est["no_shortcut_estimate"] = {
            "states": n_states, "md_steps": all_steps, "kernel_atom_steps_per_cpu_s": rate,
            "cpu_s_kernel_only": all_steps * N / rate}
        if ns.lammps_rate:
            est["no_shortcut_estimate"]["lammps_atom_steps_per_s"] = ns.lammps_rate
            est["no_shortcut_estimate"]["lammps_s"] = all_steps * N / ns.lammps_rate
        out.update(windows={m: {f"{b}:{p}": s for (b, p), s in w.items()}
                            for m, w in res.items()},
                   agreement=agreement, estimate=est, protocol_states=n_states,
                   method={"burn": ns.burn, "states": ns.states, "ladder_dphi": ns.ladder_dphi,
                           "compression_windows": comp, "decompression_windows": decomp})
        for mode in modes:
            e = est[mode]
            log(f"{mode}: protocol estimate {e['wall_s'] / 3600:.2f} h wall, "
                f"{e['cpu_s'] / 3600:.2f} h CPU"
                + (f"; with G every {ns.G}: {e['with_G_cpu_s'] / 60:.1f} min CPU, "
                   f"{e['with_G_wall_s'] / 60:.1f} min wall" if "with_G_cpu_s" in e else ""))
    out["load_at_end"] = C.loadavg()
    tag = "_full" + (f"_G{ns.G}" if ns.G else "") + "_" + "-".join(modes) if ns.full else ""
    path = ns.json or C.OUT / f"protocol_N{N}_a{ns.alpha}{tag}.json"
    C.dump(out, path)
    log(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
