"""``jamsweep cost``: what accuracy costs in time, measured for every knob (issue 8).

::

    jamsweep cost [--quick] [--out DIR] [--results DIR] [--config sweeps/accuracy.toml]
                  [--workers N] [--fresh]

The study is driven by ``sweeps/accuracy.toml`` (its format is documented at the top of that
file): for each knob the settings, the reference they are compared with and the states they
are measured on. It writes ``<out>/accuracy.md`` (default ``results/accuracy``, outside the
source tree; ``--out docs`` regenerates the repository's docs/accuracy.md, the full study's
report), ``accuracy.csv`` (one
row per knob setting and case) and ``accuracy_pareto.png``/``.pdf`` (error against time,
log-log, one curve per knob). ``accuracy_table(quick=True, ...)`` returns the same rows as a
``pandas.DataFrame`` for notebooks.

Knobs, errors and references
----------------------------
- ``dt``: short phi-protocol runs (compression steps of ``dphi``, fixed T_R) from one prepared
  packing, repeated with each dt; relative error of p, G and Z at the same states (median over
  the states) against the smallest dt.
- ``relax``: one protocol state (the prepared packing compressed by ``dphi``) relaxed by fixed
  T_R or by the converged mode with each force_tol; relative error of p, G and Z against a
  relaxation to max |F_i| < ``reference`` (force criterion only). Every setting integrates the
  same deterministic trajectory, so the error is how far along it a setting stopped.
- ``dphi``: full phi-protocol runs; |phi_{p=0} - ref| on each branch and the relative error of
  the p(phi) and G(phi) loop areas against the smallest dphi (the analysis' ``phi_p0`` and
  ``loop_area``).
- ``G_method``: linear response (the reference: the exact quasistatic modulus of the
  configuration, from the Hessian; its own error is the LU-versus-CG difference), the
  oscillatory method against Omega, cycles and gamma0, and the quasistatic method against gamma0.
- ``N``: the seed-to-seed standard deviation of phi_{p=0} per branch and of G at p = p_star, i.e.
  the statistical error of one run (reference: N -> infinity, zero spread).
- ``vdos``: the exact dense eigensolve (no cheaper estimate is implemented in the engine): its
  time against N, and the binning error of the area S against its bin-free value S_modes.

Decisions
---------
- Time is measured per task with both the wall clock and the CPU time of the process
  (``time.process_time``; workers are single-threaded). The CPU time is the cost figure of the
  tables and the plot: the machine is shared, and the wall time of a task includes the time it
  waited for a core. Wall times are in the CSV and the detailed tables.
- The prepared packings ("far": random at phi = 0.30 rescaled to phi_far and relaxed; "near": the
  far one decompressed by secant steps in phi to p ~ p_near; both relaxed by the converged mode,
  damped dynamics then FIRE) and the relaxation reference (damped dynamics only: the minimum the
  seed's trajectory descends into) stop on the force criterion alone (ke_tol = 0.5, i.e. none).
  The kinetic criterion ke_tol = force_tol^2 of damped dynamics is not reachable in general: the
  pair damping conserves momentum, so the momentum a free rattler carries is balanced by a
  uniform drift of the contact network that no force damps (the relaxation notes measure it when
  a converged relaxation stops at time_max). The force on every particle includes the damping
  force, so max |F_i| < tol does hold the contact network at rest relative to itself.
- Each task (one knob setting on one case) is cached as JSON under
  ``<results>/<name>/tasks/``, keyed by a hash of everything that determines it; a rerun reuses
  them (``--fresh`` recomputes). The report says how many were reused.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import copy
import hashlib
import json
import math
import os
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

KNOBS = ("dt", "relax", "dphi", "G_method", "N", "vdos")
DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "sweeps" / "accuracy.toml"
SEED_OSC = {"omega": 1e-4, "gamma0": 1e-4, "cycles": 4}   # the seed's oscillatory protocol
KE_NONE = 0.5      # ke_tol that no packing at rest exceeds: the force criterion alone


# --- configuration ------------------------------------------------------------------------------

def _deep_update(base, new):
    for k, v in new.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _deep_update(base[k], v)
        else:
            base[k] = copy.deepcopy(v)
    return base


def load_config(config=None, quick=True, overrides=None):
    """The study's settings: ``config`` (a path or a parsed dict) with the ``quick`` overrides
    applied under ``quick``, then ``overrides`` (a nested dict, for tests). Each knob table gets
    the [common] keys it does not set itself."""
    if config is None:
        config = DEFAULT_CONFIG
    if isinstance(config, (str, os.PathLike)):
        with open(config, "rb") as f:
            raw = tomllib.load(f)
        source = str(config)
    else:
        raw, source = copy.deepcopy(config), "<dict>"
    overrides = copy.deepcopy(overrides or {})
    common = _deep_update(dict(raw.get("common", {})), overrides.pop("common", {}))
    missing = [k for k in ("N", "seed", "eta", "dt", "phi_far", "p_near", "prep_force_tol",
                           "prep_time_max", "cases") if k not in common]
    if missing:
        raise ValueError(f"{source}: [common] misses {', '.join(missing)}")
    cfg = {"name": raw.get("name", "accuracy"), "description": raw.get("description", ""),
           "source": source, "quick": bool(quick), "common": common}
    for knob in ("dt", "relax", "dphi", "G", "G_timing", "N", "vdos"):
        if knob not in raw:
            raise ValueError(f"{source}: [{knob}] missing")
        t = {k: v for k, v in raw[knob].items() if k != "quick"}
        if quick and "quick" in raw[knob]:
            t.update(raw[knob]["quick"])
        t.update(overrides.get(knob, {}))
        for k, v in common.items():
            t.setdefault(k, v)
        cfg[knob] = t
    return cfg


# --- timing and packings ------------------------------------------------------------------------

class Timer:
    """Wall and CPU time of a block (``with Timer() as t: ...; t.wall, t.cpu``)."""

    def __enter__(self):
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self._w
        self.cpu = time.process_time() - self._c
        return False


def _key(obj):
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _relaxed(pk, eta, dt, force_tol, time_max):
    """Relax at fixed box to max |F_i| < force_tol (force criterion only; module docstring):
    the converged mode, 100 tau of damped dynamics and FIRE for a solid."""
    from engine.errors import EngineError
    from engine.simulation import Simulation
    sim = Simulation(pk.with_(velocities=None), eta=eta, dt=dt)
    r = sim.relax(min(100.0, time_max), mode="converged", force_tol=force_tol, ke_tol=KE_NONE,
                  time_max=time_max)
    if not r.converged:
        raise EngineError(f"cost study: preparation not relaxed after {time_max} tau (max force "
                          f"{r.max_force:.3g} > {force_tol:g})", phi=round(pk.phi, 6))
    return sim.packing().with_(velocities=None)


def packing_spec(N, alpha, seed, state, c):
    return {"N": int(N), "alpha": float(alpha), "seed": int(seed), "state": state,
            "phi_far": c["phi_far"], "p_near": c["p_near"] if state == "near" else None,
            "tol": c["prep_force_tol"], "tmax": c["prep_time_max"], "eta": c["eta"], "dt": c["dt"]}


def prepare_packing(ps, cache=None):
    """The prepared packing of a ``packing_spec`` (module docstring), with its pressure."""
    import engine
    from engine.errors import EngineError
    args = (ps["eta"], ps["dt"], ps["tol"], ps["tmax"])
    if ps["state"] == "far":
        return _relaxed(engine.random_packing(ps["N"], 0.30, ps["seed"], ps["alpha"])
                        .rescaled(ps["phi_far"]), *args)
    far = load_packing(cache, dict(ps, state="far", p_near=None)) if cache else \
        prepare_packing(dict(ps, state="far", p_near=None))
    target = ps["p_near"]
    pts = [(far.phi, engine.pressure(far))]
    base, phi = far, far.phi - 0.01
    for _ in range(12):
        q = _relaxed(base.rescaled(phi), *args)
        p = engine.pressure(q)
        if 0.5 * target <= p <= 2.0 * target and engine.contacts(q).rigid:
            return q
        pts.append((phi, p))
        if p > target:
            base = q          # start the next step from the closest packing above the target
        above = min(f for f, pp in pts if pp > target)
        below = [f for f, pp in pts if pp <= target]
        (f0, p0), (f1, p1) = pts[-2], pts[-1]
        new = f1 + (target - p1) * (f1 - f0) / (p1 - p0) if p1 != p0 else f1 - 1e-3
        if below and not max(below) < new < above:
            new = 0.5 * (max(below) + above)       # bisection inside the bracket
        elif not below and not new < above:
            new = above - 1e-3
        phi = new
    raise EngineError(f"cost study: no relaxed packing with p within a factor 2 of {target:g} "
                      f"(N = {ps['N']}, alpha = {ps['alpha']}, seed = {ps['seed']})")


def _packing_path(cache, ps):
    name = f"N{ps['N']}-a{ps['alpha']:g}-s{ps['seed']}-{ps['state']}-{_key(ps)}.npz"
    return Path(cache) / "packings" / name


def load_packing(cache, ps):
    """The cached prepared packing (prepared and written on first use)."""
    import engine
    path = _packing_path(cache, ps)
    if path.exists():
        with np.load(path) as z:
            return engine.Packing(z["positions"], float(z["L"]), float(z["alpha"]))
    pk = prepare_packing(ps, cache)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}.npz")
    np.savez(tmp, positions=pk.positions, L=pk.L, alpha=pk.alpha)
    os.replace(tmp, path)
    return pk


def _measure(sim):
    """p, G (linear response, as engine.run measures it), Z and the residual force of a state."""
    from engine import protocols
    from engine.elasticity import shear_modulus_details
    pk, c, row = protocols.measure_state(sim, sim.eta)
    G = shear_modulus_details(pk, equilibrium_tol=None).value if c.rigid else 0.0
    return {"p": row["p"], "G": float(G), "Z": row["Z"], "max_force": row["max_force"],
            "kinetic_energy": row["kinetic_energy"], "phi": float(sim.phi)}


def _drift(sim):
    """Kinetic energy per non-rattler particle, and the part of it that is a uniform drift."""
    import engine
    c = engine.contacts(sim.packing())
    if not c.rigid:
        return float("nan"), float("nan")
    v = sim.v[~c.rattler]
    vcm = v.mean(axis=0)
    return float(0.5 * np.einsum("ij,ij->", v, v) / len(v)), float(0.5 * vcm @ vcm)


# --- tasks: one knob setting on one case; each returns raw measurements (JSON-ready) ------------

def task_prepare(ps, cache):
    import engine
    with Timer() as t:
        pk = load_packing(cache, ps)
    return {"phi": pk.phi, "p": engine.pressure(pk), "wall": t.wall, "cpu": t.cpu}


def task_dt(ps, cache, dt, dphi, states, relax_time, eta):
    """Short phi protocol from the prepared packing with time step ``dt`` (fixed T_R)."""
    from engine.simulation import Simulation
    pk = load_packing(cache, ps)
    phis = [pk.phi + dphi * k for k in range(1, states + 1)] + [pk.phi + dphi * (states - 1)]
    out = {k: [] for k in ("phi", "p", "G", "Z", "max_force")}
    steps = 0
    with Timer() as t:
        sim = Simulation(pk, eta=eta, dt=dt)
        for phi in phis:
            sim.rescale(phi)
            r = sim.relax(relax_time, mode="fixed")
            steps += r.steps
            m = _measure(sim)
            for k in out:
                out[k].append(m[k])
    return {**out, "wall": t.wall / len(phis), "cpu": t.cpu / len(phis), "cpu_total": t.cpu,
            "steps": steps / len(phis), "states": len(phis)}


def task_relax(ps, cache, mode, dphi, eta, dt, time=None, force_tol=None, time_max=None,
               ke_tol=None):
    """One protocol state (compression by dphi) relaxed by one setting, then measured."""
    from engine.errors import EngineError
    from engine.simulation import Simulation
    pk = load_packing(cache, ps)
    sim = Simulation(pk, eta=eta, dt=dt)
    with Timer() as t:
        sim.rescale(pk.phi + dphi)
        if mode == "fixed":
            r = sim.relax(time, mode="fixed")
        else:  # the reference is the seed's damped dynamics alone (damped for its whole
            # time); "converged_fire" the converged mode with FIRE at once (relax.fire_first)
            r = sim.relax(time, mode="converged", force_tol=force_tol, ke_tol=ke_tol,
                          time_max=time_max, fire_first=mode == "converged_fire")
        m = _measure(sim)
    if mode == "reference" and not r.converged:
        raise EngineError(f"cost study: relaxation reference not converged after {time_max} tau "
                          f"(max force {r.max_force:.3g})", phi=round(sim.phi, 6))
    ke_nr, ke_drift = _drift(sim)
    return {**m, "wall": t.wall, "cpu": t.cpu, "steps": r.steps, "relax_time": r.time,
            "converged": bool(r.converged), "ke_nonrattler": ke_nr, "ke_drift": ke_drift,
            **_stability(sim)}


def _stability(sim):
    """Is the state a minimum? The stressed Hessian's (rattlers out; engine.spectra) number of
    negative eigenvalues and its lowest positive one (not part of the timed relaxation)."""
    from engine import spectra
    omega, _, n_neg = spectra.classify(spectra.eigenvalues(sim.packing()))
    return {"n_negative": n_neg, "lambda_min": float(omega.min() ** 2) if omega.size else
            float("nan")}


def task_run(spec_flat, results):
    """One engine.run (dphi and N knobs): phi_{p=0} per branch, loop areas, G at fixed p."""
    import engine
    from workflow.analysis.hysteresis import loop_summary
    spec = engine.RunSpec.from_flat(spec_flat)
    with Timer() as t:
        ds = engine.run(spec)
    if results is not None:
        path = Path(results) / "runs" / f"{spec.run_id}.nc"
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
        ds.to_netcdf(tmp)
        os.replace(tmp, path)
    out = {"run_id": spec.run_id, "wall": t.wall, "cpu": t.cpu, "states": int(ds.sizes["state"]),
           "steps": int(ds["relax_steps"].sum()), "N": spec.N}
    out.update(loop_summary(ds, spec.p_tol))
    comp = ds.isel(state=np.flatnonzero(ds["branch"].values == "compression"))
    out["comp_phi"] = comp["phi"].values.tolist()
    out["comp_p"] = comp["p"].values.tolist()
    out["comp_G"] = comp["G"].values.tolist()
    out["comp_Z"] = comp["Z"].values.tolist()
    return out


def task_G(ps, cache, method, params, eta, dt):
    """G of the prepared packing by one method and parameter set."""
    from engine.elasticity import shear_modulus_details
    pk = load_packing(cache, ps)
    if method == "linear_response":
        rec = {}
        for solver in ("direct", "cg"):
            with Timer() as t:
                m = shear_modulus_details(pk, solver=solver)
            rec[solver] = {"G": m.value, "residual": m.residual, "wall": t.wall, "cpu": t.cpu}
        return {"G": rec["direct"]["G"], "G_cg": rec["cg"]["G"],
                "residual": rec["direct"]["residual"], "wall": rec["direct"]["wall"],
                "cpu": rec["direct"]["cpu"], "wall_cg": rec["cg"]["wall"],
                "cpu_cg": rec["cg"]["cpu"],
                "cpu_total": rec["direct"]["cpu"] + rec["cg"]["cpu"], "steps": 0}
    opts = dict(params, eta=eta, dt=dt)
    with Timer() as t:
        m = shear_modulus_details(pk, method, equilibrium_tol=None, **opts)
    steps = m.info.get("steps", 0) if method == "oscillatory" else 0
    return {"G": m.value, "residual": m.residual, "wall": t.wall, "cpu": t.cpu, "steps": steps}


def task_G_timing(ps, cache, method, eta, dt, osc_steps=None, seed_protocol=False,
                  qs_gamma0=1e-4, qs_force_tol=1e-10):
    """Time per state of one G method at one N (issue 3)."""
    import engine
    from engine.elasticity import shear_modulus_details
    pk = load_packing(cache, ps)
    seed_steps = int(SEED_OSC["cycles"] * round(2 * math.pi / (SEED_OSC["omega"] * dt)))
    out = {"N": pk.N, "p": engine.pressure(pk), "phi": pk.phi}
    if method == "linear_response":
        with Timer() as t:
            m = shear_modulus_details(pk)
        out.update(G=m.value, wall=t.wall, cpu=t.cpu, steps=0, measured=True)
    elif method == "quasistatic":
        with Timer() as t:
            m = shear_modulus_details(pk, "quasistatic", equilibrium_tol=None, gamma0=qs_gamma0,
                                      force_tol=qs_force_tol, eta=eta, dt=dt)
        out.update(G=m.value, wall=t.wall, cpu=t.cpu, steps=0, measured=True,
                   residual=m.residual)
    elif seed_protocol:
        with Timer() as t:
            m = shear_modulus_details(pk, "oscillatory", equilibrium_tol=None, eta=eta, dt=dt,
                                      **SEED_OSC)
        out.update(G=m.value, wall=t.wall, cpu=t.cpu, steps=m.info["steps"], measured=True)
    else:
        omega = 2 * math.pi / (osc_steps * dt)   # one cycle of osc_steps steps
        with Timer() as t:
            m = shear_modulus_details(pk, "oscillatory", equilibrium_tol=None, eta=eta, dt=dt,
                                      omega=omega, gamma0=SEED_OSC["gamma0"], cycles=1)
        f = seed_steps / m.info["steps"]
        out.update(G=float("nan"), wall=t.wall * f, cpu=t.cpu * f, steps=seed_steps,
                   measured=False, measured_steps=m.info["steps"], measured_cpu=t.cpu)
    return out


def task_vdos(ps, cache, bins):
    """Exact eigensolves of M and M_un, and the binned area S for each bin count."""
    from engine import spectra
    pk = load_packing(cache, ps)
    with Timer() as tM:
        lam_M = spectra.eigenvalues(pk, True)
    with Timer() as tU:
        lam_U = spectra.eigenvalues(pk, False)
    out = {"N": pk.N, "dof": int(lam_M.size), "wall": tM.wall + tU.wall, "cpu": tM.cpu + tU.cpu,
           "bins": {}}
    for b in bins:
        with Timer() as t:
            ds = spectra.from_eigenvalues(lam_M, lam_U, bins=int(b))
        out["bins"][str(b)] = {"S": float(ds["S"]), "S_modes": float(ds["S_modes"]),
                               "wall": t.wall, "cpu": t.cpu}
    return out


TASKS = {"prepare": task_prepare, "dt": task_dt, "relax": task_relax, "run": task_run,
         "G": task_G, "G_timing": task_G_timing, "vdos": task_vdos}


@dataclass
class Task:
    kind: str
    kwargs: dict
    label: str
    cost: float = 1.0          # rough atom-steps, for scheduling (longest first)
    needs: tuple = ()          # packing specs it loads
    key: str = field(init=False)

    def __post_init__(self):
        self.key = f"{self.kind}-{_key([self.kind, self.kwargs])}"


def _engine_sources():
    """Short SHA-256 of the engine's sources in this process (``runner.engine_stamp``)."""
    from .runner import engine_stamp
    return engine_stamp()["sources"][:12]


def _run_task(kind, kwargs, cache, results):
    kw = dict(kwargs)
    if kind == "run":
        kw["results"] = results
    else:
        kw["cache"] = cache
    rec = TASKS[kind](**kw)
    rec["engine_sources"] = _engine_sources()   # which engine computed it (the cache outlives it)
    return rec


# --- the plan: tasks from the configuration -----------------------------------------------------

def _case_label(case, ps=None):
    return f"alpha={case['alpha']:g}, {case['state']}"


def plan_tasks(cfg):
    """{name: [Task]} for every knob, and the packing specs they need."""
    c = cfg["common"]
    tasks = {k: [] for k in ("dt", "relax", "dphi", "G", "G_timing", "N", "vdos")}
    packs = {}

    def pk(N, alpha, state, seed=None):
        ps = packing_spec(N, alpha, c["seed"] if seed is None else seed, state, c)
        packs[_key(ps)] = ps
        return ps

    def add(knob, kind, kwargs, label, cost, ps=None):
        tasks[knob].append(Task(kind, kwargs, label, cost, () if ps is None else (ps,)))

    def osc_cost(k, omega, cycles):
        return k["N"] * cycles * 2 * math.pi / (omega * k["dt"])

    k = cfg["dt"]
    for case in k["cases"]:
        ps = pk(k["N"], case["alpha"], case["state"])
        for dt in k["values"]:
            add("dt", "dt", dict(ps=ps, dt=dt, dphi=k["dphi"], states=k["states"],
                                 relax_time=k["relax_time"], eta=k["eta"]),
                f"dt={dt:g} {_case_label(case)}", k["N"] * k["states"] * k["relax_time"] / dt, ps)
    k = cfg["relax"]
    for case in k["cases"]:
        ps = pk(k["N"], case["alpha"], case["state"])
        base = dict(ps=ps, dphi=k["dphi"], eta=k["eta"], dt=k["dt"])
        label = _case_label(case)
        for T in k["fixed_times"]:
            add("relax", "relax", dict(base, mode="fixed", time=T), f"T_R={T:g} {label}",
                k["N"] * T / k["dt"], ps)
        for mode in ("converged", "converged_fire"):
            for tol in k["force_tols"]:
                add("relax", "relax", dict(base, mode=mode, time=k["converged_time"],
                                           force_tol=tol, time_max=k["converged_time_max"],
                                           ke_tol=tol**2),
                    f"{mode} force_tol={tol:g} {label}",
                    k["N"] * k["converged_time_max"] / k["dt"], ps)
        add("relax", "relax", dict(base, mode="reference", time=k["reference_time_max"],
                                   force_tol=k["reference"], ke_tol=KE_NONE,
                                   time_max=k["reference_time_max"]),
            f"reference {label}", k["N"] * 2e4 / k["dt"], ps)
    k = cfg["dphi"]
    for alpha in k["alpha"]:
        for seed in k["seeds"]:
            for d in k["values"]:
                flat = _run_flat(k, N=k["N"], alpha=alpha, seed=seed, dphi=d)
                add("dphi", "run", dict(spec_flat=flat), f"dphi={d:g} alpha={alpha:g} seed={seed}",
                    _run_cost(k, k["N"], d))
    k = cfg["G"]
    for case in k["cases"]:
        ps = pk(k["N"], case["alpha"], case["state"])
        base = dict(ps=ps, eta=k["eta"], dt=k["dt"])
        label = _case_label(case)

        def g(method, params, name, cost):
            add("G", "G", dict(base, method=method, params=params), f"{name} {label}", cost, ps)
        g("linear_response", {}, "linear response", k["N"] * 100)
        for om in k["omega"]:
            g("oscillatory", dict(omega=om, gamma0=k["gamma0"], cycles=k["cycles"]),
              f"oscillatory Omega={om:g}", osc_cost(k, om, k["cycles"]))
        for cy in k["cycles_list"]:
            g("oscillatory", dict(omega=k["cycles_omega"], gamma0=k["gamma0"], cycles=cy),
              f"oscillatory cycles={cy}", osc_cost(k, k["cycles_omega"], cy))
        for g0 in k["gamma0_osc"]:
            g("oscillatory", dict(omega=k["gamma0_omega"], gamma0=g0, cycles=k["cycles"]),
              f"oscillatory gamma0={g0:g}", osc_cost(k, k["gamma0_omega"], k["cycles"]))
        for g0 in k["gamma0_qs"]:
            g("quasistatic", dict(gamma0=g0, force_tol=k["qs_force_tol"]),
              f"quasistatic gamma0={g0:g}", k["N"] * 3e4)
    k = cfg["G_timing"]
    for N in k["N"]:
        for state in ["far"] + (["near"] if N in k["near"] else []):
            ps = pk(N, k["alpha"], state)
            base = dict(ps=ps, eta=k["eta"], dt=k["dt"])
            add("G_timing", "G_timing", dict(base, method="linear_response"),
                f"linear response N={N} {state}", N * 200, ps)
            if state != "far":
                continue
            add("G_timing", "G_timing", dict(base, method="quasistatic", qs_gamma0=k["qs_gamma0"],
                                             qs_force_tol=k["qs_force_tol"]),
                f"quasistatic N={N}", N * 3e4, ps)
            seed = N in k["osc_measure_seed"]
            add("G_timing", "G_timing", dict(base, method="oscillatory", osc_steps=k["osc_steps"],
                                             seed_protocol=seed),
                f"oscillatory N={N}", N * (5e6 if seed else k["osc_steps"]), ps)
    k = cfg["N"]
    for N in k["values"]:
        for seed in k["seeds"]:
            flat = _run_flat(cfg["dphi"], N=N, alpha=k["alpha"], seed=seed, dphi=k["dphi"])
            tasks["N"].append(Task("run", dict(spec_flat=flat), f"N={N} seed={seed}",
                                   _run_cost(cfg["dphi"], N, k["dphi"])))
    k = cfg["vdos"]
    for N in k["N"]:
        ps = pk(N, k["alpha"], "far")
        tasks["vdos"].append(Task("vdos", dict(ps=ps, bins=list(k["bins"])), f"vdos N={N}",
                                  (3.0 * N) ** 3 / 50, (ps,)))
    return tasks, list(packs.values())


def _run_flat(k, *, N, alpha, seed, dphi):
    relax = {"relax_mode": k.get("relax_mode", "fixed"), "relax_time": k["relax_time"]}
    if relax["relax_mode"] == "converged":
        relax.update(relax_time_max=k["relax_time_max"], relax_force_tol=k["force_tol"])
    return {"protocol": "phi", "N": int(N), "alpha": float(alpha), "seed": int(seed),
            "phi_initial": k["phi_initial"], "phi_max": k["phi_max"], "phi_min": k["phi_min"],
            "dphi": float(dphi), "stop_after_unjammed": k["stop_after_unjammed"], **relax,
            "G_method": "linear_response", "G_every": 1, "dt": k["dt"], "eta": k["eta"]}


def _run_relax_text(k):
    """How the phi-protocol runs of the dphi and N knobs relax each state."""
    if k.get("relax_mode", "fixed") == "converged":
        return (f"converged mode: T_R = {k['relax_time']:g} of damped dynamics, FIRE to "
                f"force_tol = {k['force_tol']:g} for a solid, at most {k['relax_time_max']:g} tau")
    return f"fixed T_R = {k['relax_time']:g}"


def _run_cost(k, N, dphi):
    states = (2 * k["phi_max"] - k["phi_initial"] - k["phi_min"]) / dphi
    return N * states * k["relax_time"] / k["dt"]


# --- executing ----------------------------------------------------------------------------------

@contextlib.contextmanager
def _single_threaded_env():
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
    old = {n: os.environ.get(n) for n in names}
    os.environ.update({n: "1" for n in names})
    try:
        yield
    finally:
        for n, v in old.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


def load_record(cache, key):
    """The cached record of task ``key`` (None if absent or unreadable)."""
    path = Path(cache) / "tasks" / f"{key}.json"
    try:
        return json.loads(path.read_text())["record"]
    except (OSError, ValueError, KeyError):
        return None


def execute(tasks, cache, results, workers=1, fresh=False, progress=None):
    """Run (or load from the cache) every task; returns ({key: record}, n_computed, n_reused)."""
    from .store import atomic_write_json
    tdir = Path(cache) / "tasks"
    tdir.mkdir(parents=True, exist_ok=True)
    records, todo = {}, []
    for t in tasks:
        if fresh and t.kind == "prepare":   # the prepared packing itself is recomputed too
            _packing_path(cache, t.kwargs["ps"]).unlink(missing_ok=True)
        rec = None if fresh else load_record(cache, t.key)
        if rec is not None:
            records[t.key] = rec
            continue
        if t.key not in {u.key for u in todo}:
            todo.append(t)
    todo.sort(key=lambda t: -t.cost)
    n_done = 0

    def finish(t, rec):
        nonlocal n_done
        n_done += 1
        records[t.key] = rec
        atomic_write_json(tdir / f"{t.key}.json", {"kind": t.kind, "label": t.label,
                                                   "kwargs": t.kwargs, "record": rec}, fsync=False)
        if progress is not None:
            cpu, wall = rec.get("measured_cpu", rec.get("cpu", 0)), rec.get("wall", 0)
            progress(f"[{n_done}/{len(todo)}] {t.label}: cpu {cpu:.3g} s"
                     + ("" if "measured_cpu" in rec else f", wall {wall:.3g} s"))

    if workers <= 1 or len(todo) <= 1:
        for t in todo:
            finish(t, _run_task(t.kind, t.kwargs, cache, results))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed
        with _single_threaded_env(), ProcessPoolExecutor(
                max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futs = {pool.submit(_run_task, t.kind, t.kwargs, str(cache),
                                None if results is None else str(results)): t for t in todo}
            try:
                for f in as_completed(futs):
                    finish(futs[f], f.result())
            except BaseException:
                for f in futs:
                    f.cancel()
                raise
    return records, len(todo), len({t.key for t in tasks}) - len(todo)


# --- shipped settings ---------------------------------------------------------------------------

def shipped_settings(sweeps_dir):
    """{knob key: {value: [sweep names]}} from the run sweeps in ``sweeps_dir``."""
    from .sweep import SweepError, load_sweep
    out = {k: {} for k in ("dt", "relax_fixed", "relax_converged", "dphi", "G_method", "N",
                           "vdos_bins")}

    def add(k, v, name):
        names = out[k].setdefault(v, [])
        if name not in names:
            names.append(name)

    for path in sorted(Path(sweeps_dir).glob("*.toml")):
        try:
            sw = load_sweep(path)
        except SweepError:
            continue   # not a run sweep (accuracy.toml) or invalid: not shipped settings
        for spec in sw.specs:
            add("dt", spec.engine.dt, sw.name)
            if spec.relax.mode == "fixed":
                add("relax_fixed", spec.relax.time, sw.name)
            else:
                add("relax_converged", spec.relax.force_tol, sw.name)
            if spec.protocol == "phi":
                add("dphi", spec.phi.dphi, sw.name)
            add("G_method", spec.measure.G.method, sw.name)
            add("N", spec.N, sw.name)
            if spec.measure.vdos.phi:
                add("vdos_bins", spec.measure.vdos.bins, sw.name)
    return out


def _shipped_text(d):
    return "; ".join(f"{', '.join(names)}: {_fmt(v)}" for v, names in d.items()) or "none"


def _fmt(v):
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


# --- analysis: rows of the table ----------------------------------------------------------------

def _rel(x, ref):
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    ok = np.isfinite(x) & np.isfinite(ref) & (ref != 0)
    if not ok.any():
        return float("nan")
    return float(np.median(np.abs(x[ok] - ref[ok]) / np.abs(ref[ok])))


def _row(**kw):
    base = dict(knob="", variant="", case="", setting="", value=np.nan, rank=0, reference=False,
                error=np.nan, error_metric="", err_p=np.nan, err_G=np.nan, err_Z=np.nan,
                err_phi_p0_compression=np.nan, err_phi_p0_decompression=np.nan,
                err_loop_p=np.nan, err_loop_G=np.nan, err_own=np.nan, cpu_s=np.nan,
                wall_s=np.nan, per="state", steps=np.nan, converged=np.nan, max_force=np.nan,
                n_negative=np.nan, lambda_min=np.nan, shipped="", note="")
    base.update(kw)
    return base


def _max3(*xs):
    xs = [x for x in xs if np.isfinite(x)]
    return max(xs) if xs else float("nan")


def rows_dt(cfg, tasks, rec, shipped):
    k, rows = cfg["dt"], []
    by = {}
    for t in tasks:
        by[(t.kwargs["ps"]["alpha"], t.kwargs["ps"]["state"], t.kwargs["dt"])] = rec[t.key]
    for case in k["cases"]:
        ref = by[(case["alpha"], case["state"], k["reference"])]
        for rank, dt in enumerate(k["values"]):
            r = by[(case["alpha"], case["state"], dt)]
            e = {v: _rel(r[v], ref[v]) for v in ("p", "G", "Z")}
            isref = dt == k["reference"]
            rows.append(_row(knob="dt", variant="dt", case=_case_label(case), setting=f"dt = {dt:g}",
                             value=dt, rank=rank, reference=isref,
                             error=np.nan if isref else _max3(*e.values()),
                             error_metric="max over p, G, Z of the median relative error over the states",
                             err_p=e["p"], err_G=e["G"], err_Z=e["Z"], cpu_s=r["cpu"], wall_s=r["wall"],
                             steps=r["steps"], shipped=", ".join(shipped["dt"].get(dt, [])),
                             note=f"median max|F| at the states {np.median(r['max_force']):.2g}"))
    return rows


def rows_relax(cfg, tasks, rec, shipped):
    k, rows = cfg["relax"], []
    by = {}
    for t in tasks:
        kw = t.kwargs
        setting = kw["time"] if kw["mode"] == "fixed" else kw["force_tol"]
        by[(kw["ps"]["alpha"], kw["ps"]["state"], kw["mode"], setting)] = rec[t.key]
    for case in k["cases"]:
        a, s = case["alpha"], case["state"]
        ref = by[(a, s, "reference", k["reference"])]
        rows.append(_row(knob="relax", variant=f"reference ({s})", case=_case_label(case),
                         setting=f"converged, max|F| < {k['reference']:g} (force only)",
                         value=k["reference"], rank=99, reference=True, cpu_s=ref["cpu"],
                         error_metric="reference of the relaxation settings",
                         wall_s=ref["wall"], steps=ref["steps"], converged=1.0,
                         note=f"relaxed in {ref['relax_time']:.4g} tau; p = {ref['p']:.3g}"))
        for mode, values, fmt in (("fixed", k["fixed_times"], "fixed T_R = {:g}"),
                                  ("converged", k["force_tols"], "converged force_tol = {:g}"),
                                  ("converged_fire", k["force_tols"],
                                   "converged, FIRE at once, force_tol = {:g}")):
            own = by[(a, s, mode, min(values))] if mode != "fixed" else None
            for rank, v in enumerate(values):
                r = by[(a, s, mode, v)]
                e = {q: _rel([r[q]], [ref[q]]) for q in ("p", "G", "Z")}
                # a converged mode's own convergence: against its tightest force_tol's state
                e_own = (_max3(*(_rel([r[q]], [own[q]]) for q in ("p", "G", "Z")))
                         if own is not None else float("nan"))
                key = {"fixed": "relax_fixed", "converged": "relax_converged"}.get(mode, "")
                note = f"max|F| {r['max_force']:.2g}, {r['relax_time']:.4g} tau"
                if mode != "fixed" and not r["converged"]:
                    note += " (criterion not met: stopped at time_max)"
                    if np.isfinite(r["ke_drift"]) and r["ke_nonrattler"] > 0:
                        note += (f"; {100 * r['ke_drift'] / r['ke_nonrattler']:.0f}% of the "
                                 "network's kinetic energy is uniform drift")
                variant = {"converged_fire": "converged, FIRE at once"}.get(mode, mode)
                rows.append(_row(knob="relax", variant=f"{variant} ({s})", case=_case_label(case),
                                 setting=fmt.format(v), value=v, rank=rank,
                                 error=_max3(*e.values()),
                                 error_metric="max relative error of p, G, Z at the state",
                                 err_p=e["p"], err_G=e["G"], err_Z=e["Z"], err_own=e_own,
                                 cpu_s=r["cpu"], wall_s=r["wall"], steps=r["steps"],
                                 converged=float(r["converged"]), max_force=r["max_force"],
                                 n_negative=r.get("n_negative", np.nan),
                                 lambda_min=r.get("lambda_min", np.nan),
                                 shipped=", ".join(shipped.get(key, {}).get(v, [])), note=note))
    return rows


def rows_dphi(cfg, tasks, rec, shipped):
    k, rows = cfg["dphi"], []
    by = {}
    for t in tasks:
        f = t.kwargs["spec_flat"]
        by[(f["alpha"], f["seed"], f["dphi"])] = rec[t.key]
    for alpha in k["alpha"]:
        for seed in k["seeds"]:
            ref = by[(alpha, seed, k["reference"])]
            for rank, d in enumerate(k["values"]):
                r = by[(alpha, seed, d)]
                isref = d == k["reference"]
                e = {}
                for b in ("compression", "decompression"):
                    e[b] = abs(r[f"phi_p0_{b}"] - ref[f"phi_p0_{b}"])
                for v in ("p", "G"):
                    e[v] = (abs(r[f"loop_{v}"] - ref[f"loop_{v}"]) / abs(ref[f"loop_{v}"])
                            if ref[f"loop_{v}"] else float("nan"))
                note = (f"phi_p0 = {r['phi_p0_compression']:.4f} / {r['phi_p0_decompression']:.4f}"
                        f"; loop areas p {r['loop_p']:.3g}, G {r['loop_G']:.3g}; {r['states']} states")
                ph, pp = np.asarray(r["comp_phi"], float), np.asarray(r["comp_p"], float)
                below = np.abs(pp[(ph < ref["phi_p0_compression"] - 0.02) & (ph > 0.45)])
                if below.size:
                    note += (f"; dphi = {d:g}: |p| on compression below phi_p0 (0.45 < phi < "
                             f"phi_p0(ref) - 0.02): median {np.median(below):.1g}, max {below.max():.1g}")
                rows.append(_row(knob="dphi", variant="dphi", case=f"alpha={alpha:g}, seed={seed}",
                                 setting=f"dphi = {d:g}", value=d, rank=rank, reference=isref,
                                 error=np.nan if isref else _max3(e["compression"], e["decompression"]),
                                 error_metric="max over branches of |phi_p0 - phi_p0(ref)|",
                                 err_phi_p0_compression=e["compression"],
                                 err_phi_p0_decompression=e["decompression"],
                                 err_loop_p=e["p"], err_loop_G=e["G"], cpu_s=r["cpu"],
                                 wall_s=r["wall"], per="run", steps=r["steps"],
                                 shipped=", ".join(shipped["dphi"].get(d, [])), note=note))
    return rows


def rows_G(cfg, tasks, rec, shipped):
    k, rows = cfg["G"], []
    ship_lr = ", ".join(shipped["G_method"].get("linear_response", []))
    for case in k["cases"]:
        mine = list({t.key: t for t in tasks if (t.kwargs["ps"]["alpha"], t.kwargs["ps"]["state"])
                     == (case["alpha"], case["state"])}.values())
        lr = next(rec[t.key] for t in mine if t.kwargs["method"] == "linear_response")
        G0 = lr["G"]
        e_lr = abs(lr["G_cg"] - G0) / abs(G0)
        rows.append(_row(knob="G_method", variant="linear response", case=_case_label(case),
                         setting="linear response (LU; reference)", value=0.0, rank=0,
                         reference=True, error=e_lr,
                         error_metric="|G_CG - G_LU| / G (the reference's own error)",
                         err_G=e_lr, cpu_s=lr["cpu"], wall_s=lr["wall"], steps=0,
                         shipped=ship_lr, note=f"G = {G0:.5g}; solve residual {lr['residual']:.1e}; "
                                               f"CG solve {lr['cpu_cg']:.3g} s"))
        groups = (("oscillatory Omega", lambda p: p["omega"] if p.get("gamma0") == k["gamma0"]
                   and p.get("cycles") == k["cycles"] else None, "omega", "oscillatory", True),
                  ("oscillatory cycles", lambda p: p["cycles"] if p.get("omega") == k["cycles_omega"]
                   and p.get("gamma0") == k["gamma0"] else None, "cycles", "oscillatory", False),
                  ("oscillatory gamma0", lambda p: p["gamma0"] if p.get("omega") == k["gamma0_omega"]
                   and p.get("cycles") == k["cycles"] else None, "gamma0", "oscillatory", True),
                  ("quasistatic gamma0", lambda p: p["gamma0"], "gamma0", "quasistatic", True))
        lists = {"oscillatory Omega": k["omega"], "oscillatory cycles": k["cycles_list"],
                 "oscillatory gamma0": k["gamma0_osc"], "quasistatic gamma0": k["gamma0_qs"]}
        for variant, pick, pname, method, descending in groups:
            vals = list(lists[variant])
            for t in mine:
                if t.kwargs["method"] != method:
                    continue
                v = pick(t.kwargs["params"])
                if v is None or v not in vals:
                    continue
                r = rec[t.key]
                err = abs(r["G"] - G0) / abs(G0)
                rank = vals.index(v)
                extra = (f"loss tangent {r['residual']:.2g}" if method == "oscillatory"
                         else f"curvature {r['residual']:.2g}")
                rows.append(_row(knob="G_method", variant=variant, case=_case_label(case),
                                 setting=f"{variant.split()[0]} {pname} = {v:g}"
                                         + (f" (gamma0 {k['gamma0']:g}, {k['cycles']} cycles)"
                                            if variant == "oscillatory Omega" else ""),
                                 value=float(v), rank=rank, error=err,
                                 error_metric="|G - G_linear_response| / G_linear_response",
                                 err_G=err, cpu_s=r["cpu"], wall_s=r["wall"], steps=r["steps"],
                                 note=f"G = {r['G']:.5g}; {extra}"))
    return rows


def rows_N(cfg, tasks, rec, shipped):
    k, rows = cfg["N"], []
    by = {}
    for t in tasks:
        f = t.kwargs["spec_flat"]
        by.setdefault(f["N"], []).append(rec[t.key])
    for rank, N in enumerate(k["values"]):
        rs = by[N]
        e = {}
        for b in ("compression", "decompression"):
            x = np.array([r[f"phi_p0_{b}"] for r in rs], float)
            x = x[np.isfinite(x)]
            e[b] = float(np.std(x, ddof=1)) if x.size > 1 else float("nan")
        Gs = np.array([G_at_pressure(r, k["p_star"]) for r in rs], float)
        Gs = Gs[np.isfinite(Gs)]
        eG = float(np.std(Gs, ddof=1) / abs(np.mean(Gs))) if Gs.size > 1 else float("nan")
        n_ok = {b: int(np.isfinite([r[f"phi_p0_{b}"] for r in rs]).sum()) for b in e}
        ship = ", ".join(shipped["N"].get(N, []))
        rows.append(_row(knob="N", variant="N", case=f"alpha={k['alpha']:g}, {len(rs)} seeds, dphi={k['dphi']:g}",
                         setting=f"N = {N}", value=float(N), rank=rank,
                         error=_max3(e["compression"], e["decompression"]),
                         error_metric="seed-to-seed std of phi_p0 (max over branches)",
                         err_phi_p0_compression=e["compression"],
                         err_phi_p0_decompression=e["decompression"], err_G=eG,
                         cpu_s=float(np.mean([r["cpu"] for r in rs])),
                         wall_s=float(np.mean([r["wall"] for r in rs])), per="run",
                         steps=float(np.mean([r["steps"] for r in rs])), shipped=ship,
                         note=(f"phi_p0 found in {n_ok['compression']}/{len(rs)} (comp.), "
                               f"{n_ok['decompression']}/{len(rs)} (decomp.) runs; "
                               f"G(p*={k['p_star']:g}) in {Gs.size}/{len(rs)}: "
                               f"mean {np.mean(Gs) if Gs.size else float('nan'):.3g}")))
    return rows


def G_at_pressure(r, p_star):
    """G at p = p_star on compression: linear in p between the states bracketing the first
    crossing of p_star (in phi order); NaN if the branch never reaches p_star."""
    phi, p, G = (np.asarray(r[f"comp_{v}"], float) for v in ("phi", "p", "G"))
    order = np.argsort(phi, kind="stable")
    p, G = p[order], G[order]
    ok = np.isfinite(G)
    p, G = p[ok], G[ok]
    above = np.flatnonzero(p >= p_star)
    if above.size == 0 or above[0] == 0:
        return float("nan")
    i = above[0]
    return float(G[i - 1] + (p_star - p[i - 1]) * (G[i] - G[i - 1]) / (p[i] - p[i - 1]))


def rows_vdos(cfg, tasks, rec, shipped):
    k, rows = cfg["vdos"], []
    recs = sorted((rec[t.key] for t in tasks), key=lambda r: r["N"])
    ship = shipped["vdos_bins"]
    for rank, r in enumerate(recs):
        rows.append(_row(knob="vdos", variant="exact eigensolve", case=f"alpha={k['alpha']:g}, far",
                         setting=f"eigh of M and M_un, N = {r['N']}", value=float(r["N"]), rank=rank,
                         reference=True, error=np.nan,
                         error_metric="none: exact (no cheaper estimate is implemented)",
                         cpu_s=r["cpu"], wall_s=r["wall"],
                         shipped=", ".join(shipped["N"].get(r["N"], [])),
                         note=f"two dense {r['dof']} x {r['dof']} eigensolves"))
    big = recs[-1]
    for rank, b in enumerate(sorted(int(x) for x in big["bins"])):
        br = big["bins"][str(b)]
        err = abs(br["S"] - br["S_modes"]) / abs(br["S_modes"]) if br["S_modes"] else float("nan")
        rows.append(_row(knob="vdos", variant="bins of S", case=f"alpha={k['alpha']:g}, far, N = {big['N']}",
                         setting=f"{b} log bins", value=float(b), rank=rank, error=err,
                         error_metric="|S(bins) - S_modes| / |S_modes| (binning error of the area S)",
                         cpu_s=br["cpu"] + big["cpu"], wall_s=br["wall"] + big["wall"],
                         shipped=", ".join(ship.get(b, [])),
                         note=f"S = {br['S']:.4g}, S_modes = {br['S_modes']:.4g}; time includes "
                              "the eigensolves"))
    return rows


def timing_rows(cfg, tasks, rec):
    """The issue-3 table: time per state of each G method at each N (and, where measured,
    the relative difference from linear response on the same packing)."""
    out = []
    lr = {(rec[t.key]["N"], t.kwargs["ps"]["state"]): rec[t.key]["G"] for t in tasks
          if t.kwargs["method"] == "linear_response"}
    for t in tasks:
        r = rec[t.key]
        kw = t.kwargs
        state = kw["ps"]["state"]
        m = kw["method"]
        how = "measured"
        if m == "oscillatory":
            how = ("measured, the seed's protocol" if r["measured"] else
                   f"extrapolated from {r['measured_steps']} steps ({r['measured_cpu']:.3g} s) "
                   f"to the seed's {r['steps']:.3g}")
        elif m == "quasistatic":
            how = (f"measured, gamma0 = {kw['qs_gamma0']:g}, force_tol = {kw['qs_force_tol']:g}; "
                   f"stress-strain curvature {r.get('residual', float('nan')):.2g}")
        G0 = lr.get((r["N"], state), float("nan"))
        err = abs(r["G"] - G0) / abs(G0) if m != "linear_response" and G0 else float("nan")
        out.append({"N": r["N"], "state": state, "p": r["p"], "method": m, "cpu_s": r["cpu"],
                    "wall_s": r["wall"], "steps": r["steps"], "how": how, "G": r["G"],
                    "err_vs_lr": err, "residual": r.get("residual", float("nan")),
                    "gamma0": kw.get("qs_gamma0", float("nan"))})
    return sorted(out, key=lambda d: (d["method"], d["N"], d["state"]))


# --- the table ----------------------------------------------------------------------------------

def _prepare_task(ps):
    return Task("prepare", dict(ps=ps), f"prepare N={ps['N']} alpha={ps['alpha']:g} "
                                        f"seed={ps['seed']} {ps['state']}",
                ps["N"] * (5e5 if ps["state"] == "near" else 1e5))


def accuracy_table(quick=True, config=None, *, results=None, workers=1, fresh=False,
                   overrides=None, progress=None, sweeps_dir=None):
    """Run (or load) the study and return its rows as a pandas.DataFrame (module docstring).

    One row per knob setting and case: ``knob`` (one of ``KNOBS``), ``variant`` (a curve of
    the Pareto plot), ``case``, ``setting``, ``value``, ``rank`` (0 = loosest; higher =
    tighter), ``reference``, ``error`` (the knob's primary error, named in ``error_metric``),
    the component errors ``err_*``, ``cpu_s`` and ``wall_s`` (per state or per run: ``per``),
    ``steps``, ``converged``, ``shipped`` (sweeps using the setting) and ``note``.
    ``results``: directory of the task cache (None: a temporary directory). ``df.attrs`` holds
    the G timing table (``G_timing``), the configuration and the run's bookkeeping.
    """
    import tempfile
    import pandas as pd
    cfg = load_config(config, quick, overrides)
    if sweeps_dir is None:
        sweeps_dir = (Path(cfg["source"]).parent if cfg["source"] != "<dict>"
                      else DEFAULT_CONFIG.parent)
    tmp = None
    if results is None:
        tmp = tempfile.TemporaryDirectory(prefix="jamsweep-cost-")
        results = tmp.name
    cache = Path(results) / cfg["name"]
    t0, load0 = time.perf_counter(), _loadavg()
    try:
        tasks, packs = plan_tasks(cfg)
        prep = [_prepare_task(ps) for ps in packs]
        rec_p, n1, r1 = execute([t for t in prep if t.kwargs["ps"]["state"] == "far"], cache,
                                cache, workers, fresh, progress)
        rec_n, n1b, r1b = execute([t for t in prep if t.kwargs["ps"]["state"] != "far"], cache,
                                  cache, workers, fresh, progress)
        rec_p.update(rec_n)
        n1, r1 = n1 + n1b, r1 + r1b
        every = [t for ts in tasks.values() for t in ts]
        rec, n2, r2 = execute(every, cache, cache, workers, fresh, progress)
    finally:
        wall = time.perf_counter() - t0
        if tmp is not None:
            tmp.cleanup()
    shipped = shipped_settings(sweeps_dir)
    rows = (rows_dt(cfg, tasks["dt"], rec, shipped) + rows_relax(cfg, tasks["relax"], rec, shipped)
            + rows_dphi(cfg, tasks["dphi"], rec, shipped) + rows_G(cfg, tasks["G"], rec, shipped)
            + rows_N(cfg, tasks["N"], rec, shipped) + rows_vdos(cfg, tasks["vdos"], rec, shipped))
    df = pd.DataFrame(rows)
    df.attrs.update(
        G_timing=timing_rows(cfg, tasks["G_timing"], rec), config=cfg,
        shipped={k: {_fmt(v): n for v, n in d.items()} for k, d in shipped.items()},
        wall_s=wall, cpu_s=float(sum(task_cpu(r) for r in rec.values())
                                 + sum(task_cpu(r) for r in rec_p.values())),
        full_estimate_s=estimate_full(cfg, tasks, rec, overrides, cache) if quick else None,
        engine_sources=_engine_sources(),
        engine_versions=dict(collections.Counter(
            r.get("engine_sources", "unrecorded") for r in list(rec.values()) + list(rec_p.values()))),
        tasks_computed=n1 + n2, tasks_reused=r1 + r2, workers=workers, quick=bool(quick),
        loadavg_start=load0, loadavg_end=_loadavg(),
        prepared={f"N={ps['N']} alpha={ps['alpha']:g} seed={ps['seed']} {ps['state']}":
                  rec_p[t.key] for ps, t in zip(packs, prep)})
    return df


def task_cpu(r):
    """CPU seconds a task actually spent (not its per-state share, not an extrapolation)."""
    return float(r.get("cpu_total", r.get("measured_cpu", r.get("cpu", 0.0))))


def estimate_full(cfg, tasks, rec, overrides=None, cache=None):
    """CPU seconds of the full study, as (total, measured part).

    A full-study task already in the task ``cache`` (an earlier ``jamsweep cost`` run, or one
    shared with the quick plan) counts with the CPU it took. Every other task is estimated
    from the quick run: its CPU per planned atom-step, per knob, applied to the task's planned
    atom-steps (the eigensolves scaled as N^3, as their cost estimate is). That estimate is a
    lower bound: relaxation near jamming and the linear-response solves of runs slow down with
    N, and the quick runs are small. Preparations likewise: measured if cached, else estimated.
    """
    full = load_config(cfg["source"] if cfg["source"] != "<dict>" else None, False, overrides)
    full_tasks, full_packs = plan_tasks(full)

    def cached(key):
        r = rec[key] if key in rec else (None if cache is None else load_record(cache, key))
        return None if r is None else task_cpu(r)

    estimates = {}   # task key -> estimated CPU s
    for knob, ts in full_tasks.items():
        quick = {t.key: t for t in tasks.get(knob, [])}
        cost_q = sum(t.cost for t in quick.values())
        cpu_q = sum(task_cpu(rec[k]) for k in quick if k in rec)
        rate = cpu_q / cost_q if cost_q else 0.0
        estimates.update((t.key, rate * t.cost) for t in ts)
    # preparations: near packings cost ~10 far ones (N = 4000 far measured ~24 s)
    r_far = 24.0 / 4000   # CPU s per particle for a far preparation
    estimates.update((_prepare_task(ps).key, ps["N"] * r_far * (1 if ps["state"] == "far" else 10))
                     for ps in full_packs)
    cpu = {k: cached(k) for k in estimates}
    measured = sum(c for c in cpu.values() if c is not None)
    total = measured + sum(e for k, e in estimates.items() if cpu[k] is None)
    return total, measured


def _loadavg():
    try:
        return tuple(round(x, 2) for x in os.getloadavg())
    except OSError:
        return (float("nan"),) * 3


# --- monotonicity and summaries -----------------------------------------------------------------

def curves(df):
    """{(knob, variant): DataFrame of the curve}: worst error over cases and mean time per setting,
    ordered from the loosest to the tightest setting; reference rows excluded."""
    out = {}
    d = df[np.isfinite(df["error"].astype(float))]
    for (knob, variant), g in d.groupby(["knob", "variant"], sort=False):
        c = g.groupby("rank").agg(value=("value", "first"), setting=("setting", "first"),
                                  error=("error", "max"), cpu_s=("cpu_s", "mean"),
                                  wall_s=("wall_s", "mean"), per=("per", "first"))
        out[(knob, variant)] = c.sort_index()
    return out


#: Curves whose error must shrink as the setting tightens (the others are reported as they come).
MUST_SHRINK = ("dt", "relax", "dphi")


ROUND_OFF = 1e-10   # errors below this are round-off: no ordering is expected among them
RISE = 1.5          # a fixed T_R's residual force this much above a shorter T_R's: it rose
TIE = 1.05          # an error within 5% of the previous one is a tie, not an increase


def monotone(c):
    """Does the error never grow (beyond a tie, above round-off) as the setting tightens?"""
    e = np.asarray(c["error"], float)
    return not bool(np.any((e[1:] > TIE * e[:-1]) & (e[1:] > ROUND_OFF)))


def flat(c):
    """Does tightening the setting gain less than 20% (no real improvement)?"""
    e = np.asarray(c["error"], float)
    return len(e) > 1 and e[-1] > ROUND_OFF and e[-1] > 0.8 * e[0]


# --- the Pareto plot ----------------------------------------------------------------------------

def pareto_plot(df, path):
    """Error against CPU time (log-log), one curve per knob (variant); per-state knobs on the
    left, per-run knobs on the right; the converged modes on the states where they end in the
    reference's minimum (``_same_minimum``). Writes ``path`` (.png) and the same name with .pdf."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cs = curves(_same_minimum(df))
    fig, axes = plt.subplots(1, 2, figsize=(12.5, 5.2))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    markers = "osD^v<>phX*"
    families = {}
    for n, ((knob, variant), c) in enumerate(cs.items()):
        ax = axes[1] if c["per"].iloc[0] == "run" else axes[0]
        if knob == "vdos":
            continue   # no error-versus-time trade-off implemented (see the table)
        fam = (knob, variant.replace(" (near)", "").replace(" (far)", ""))
        i = families.setdefault(fam, len(families))
        e = np.maximum(np.asarray(c["error"], float), 1e-16)
        t = np.asarray(c["cpu_s"], float)
        ls = "--" if "(far)" in variant else "-"
        label = knob if variant == knob else f"{knob}: {variant}"
        ax.plot(t, e, ls, marker=markers[i % len(markers)], color=colours[i % len(colours)],
                label=label, ms=5)
        for x, y, s in zip(t, e, c["setting"]):
            ax.annotate(s.split("=")[-1].split("(")[0].strip(), (x, y), fontsize=6,
                        xytext=(3, 3), textcoords="offset points", alpha=0.7)
    axes[0].set_title("per state: relative error (worst case)")
    axes[0].set_xlabel("CPU time per state [s]")
    axes[0].set_ylabel("relative error against the reference")
    axes[1].set_title("per run: error in phi (|d phi_p=0|, seed spread)")
    axes[1].set_xlabel("CPU time per run [s]")
    axes[1].set_ylabel("error in phi_p=0")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle("What accuracy costs in time (jamsweep cost" + (" --quick)" if df.attrs.get("quick") else ")"))
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for p in (path, path.with_suffix(".pdf")):
        tmp = p.with_name(f".tmp-{os.getpid()}-{p.name}")
        fig.savefig(tmp, dpi=130, format=p.suffix[1:])
        os.replace(tmp, p)
    plt.close(fig)
    return path


# --- the report ---------------------------------------------------------------------------------

def _e(x):
    return "–" if not np.isfinite(x) else f"{x:.2g}"


def _t(x):
    if not np.isfinite(x):
        return "–"
    return f"{x:.3g}"


def _md_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(lines)


REFERENCES = {
    "dt": lambda c: f"dt = {c['dt']['reference']:g} (same states, same relaxation)",
    "relax": lambda c: f"converged to max |F_i| < {c['relax']['reference']:g} (force criterion only)",
    "dphi": lambda c: f"dphi = {c['dphi']['reference']:g}" + (" (quick: not the seed's 1e-4)" if c["quick"] else ""),
    "G_method": lambda c: "linear response (exact quasistatic G of the configuration)",
    "N": lambda c: "N → ∞ (no spread); the error is the spread of one run",
    "vdos": lambda c: "the exact eigensolve itself; S_modes (bin-free) for the bins",
}
WHY_KEY = {"dt": "dt", "relax": "relax", "dphi": "dphi", "G_method": "G", "N": "N", "vdos": "vdos"}
SHIP_KEY = {"dt": ["dt"], "relax": ["relax_fixed", "relax_converged"], "dphi": ["dphi"],
            "G_method": ["G_method"], "N": ["N"], "vdos": ["vdos_bins"]}


def summary_rows(df):
    cfg = df.attrs["config"]
    shipped = df.attrs["shipped"]
    other = _elsewhere(df)
    same = curves(_same_minimum(df, other))   # the relax curves on the states in the reference's minimum
    cs = {k: same.get(k) if k[0] == "relax" else c for k, c in curves(df).items()}
    cs = {k: c for k, c in cs.items() if c is not None}
    out = []
    for knob in KNOBS:
        parts = []
        for (k, variant), c in cs.items():
            if k != knob:
                continue
            lo, hi = c.iloc[0], c.iloc[-1]
            unit = "run" if lo["per"] == "run" else "state"
            if len(c) == 1:
                parts.append(f"**{variant}**: {lo['setting']}: error {_e(lo['error'])}, CPU "
                             f"{_t(lo['cpu_s'])} s/{unit}")
                continue
            tag = "" if monotone(c) else " (not monotone)"
            if monotone(c) and flat(c):
                tag = " (no improvement)"
            parts.append(f"**{variant}**: {lo['setting']} → {hi['setting']}: error {_e(lo['error'])} → "
                         f"{_e(hi['error'])}, CPU {_t(lo['cpu_s'])} → {_t(hi['cpu_s'])} s/{unit}"
                         + tag + _cheapest(c, unit) + _elsewhere_text(other, variant))
        if knob == "relax":
            parts += [f"**{v}**{_elsewhere_text(other, v)}" for v in dict.fromkeys(
                v for _, v in sorted(other)) if ("relax", v) not in cs]
        if knob == "vdos":
            ex = df[(df.knob == "vdos") & (df.variant == "exact eigensolve")]
            parts.insert(0, "exact eigensolve only (no cheaper estimate implemented): CPU "
                         + ", ".join(f"N = {int(v)}: {_t(t)} s" for v, t in zip(ex["value"], ex["cpu_s"])))
        ship = []
        for sk in SHIP_KEY[knob]:
            for v, names in shipped.get(sk, {}).items():
                lab = {"relax_fixed": "fixed T_R ", "relax_converged": "converged force_tol "}.get(sk, "")
                ship.append(f"{', '.join(names)}: {lab}{v}")
        shipped_err = _shipped_error(df, knob, other)
        out.append([knob, REFERENCES[knob](cfg), "<br>".join(parts) or "–",
                    "; ".join(ship) + (f" — measured here: {shipped_err}" if shipped_err else ""),
                    cfg[WHY_KEY[knob]].get("why", "")])
    return out


GOOD = 1e-3   # the summary names the cheapest setting whose (worst-case) error is below this
# a converged mode whose tightest state (force_tol 1e-12) is farther than this from the
# reference ended in another minimum (in the same minimum they agree to about 1e-10:
# docs/accuracy.md, the relaxation table); ``_other_minima``
OTHER_MINIMUM = 1e-6
PLATEAU = 100.0   # ... and farther than this times what is left of its own convergence


def _elsewhere(df):
    """{(case, variant)} of the converged modes that end in another minimum than the reference's:
    the tightest setting converged, and stays farther from the reference than OTHER_MINIMUM and
    than PLATEAU times the next-tightest setting's distance from the tightest's own state
    (``err_own``), so that the gap is not what is left of the convergence."""
    out = set()
    r = df[(df.knob == "relax") & df.variant.str.startswith("converged")]
    for (case, variant), v in r.groupby(["case", "variant"], sort=False):
        v = v.sort_values("value", ascending=False)
        t = v.iloc[-1]
        left = float(v.err_own.iloc[-2]) if len(v) > 1 else 0.0
        if t.converged == 1.0 and t.error > OTHER_MINIMUM and t.error > PLATEAU * left:
            out.add((case, variant))
    return out


def _same_minimum(df, other=None):
    """``df`` without the rows of the converged modes that end in another minimum (``other``:
    ``_elsewhere(df)``, if the caller has it)."""
    other = _elsewhere(df) if other is None else other
    return df[[(c, v) not in other for c, v in zip(df.case, df.variant)]]


def _elsewhere_text(other, variant):
    cases = [c for c, v in sorted(other) if v == variant]
    if not cases:
        return ""
    return (f"; in {' and '.join(cases)} it ends in another minimum than the reference's, its "
            "settings converging onto their own state (not in these figures; Findings)")


def _cheapest(c, unit):
    ok = c[np.asarray(c["error"], float) <= GOOD]
    if ok.empty:
        return f"; none reaches error ≤ {GOOD:g}"
    best = ok.loc[ok["cpu_s"].astype(float).idxmin()]
    return f"; cheapest with error ≤ {GOOD:g}: {best['setting']} ({_t(best['cpu_s'])} s/{unit})"


def _shipped_error(df, knob, other):
    df = _same_minimum(df, other)
    d = df[(df.knob == knob) & (df.shipped != "") & np.isfinite(df.error.astype(float))]
    if d.empty:
        return ""
    bits = []
    for (variant, setting), g in d.groupby(["variant", "setting"], sort=False):
        bits.append(f"{setting} ({variant}) error ≤ {_e(g['error'].max())}, CPU {_t(g['cpu_s'].mean())} s"
                    + ("" if knob != "relax" else _elsewhere_text(other, variant)))
    return "; ".join(bits)


def detail_table(df, knob):
    d = df[df.knob == knob]
    ci = {c: i for i, c in enumerate(dict.fromkeys(d.case))}
    vi = {v: i for i, v in enumerate(dict.fromkeys(d.variant))}
    d = d.assign(_c=d.case.map(ci), _v=d.variant.map(vi)).sort_values(
        ["_c", "_v", "rank"], kind="stable")
    cols = ["variant", "case", "setting", "error", "err_p", "err_G", "err_Z", "err_own", "cpu_s",
            "wall_s", "shipped", "note"]
    if knob in ("dphi", "N"):
        cols = ["variant", "case", "setting", "error", "err_phi_p0_compression",
                "err_phi_p0_decompression", "err_loop_p", "err_loop_G", "err_G", "cpu_s", "wall_s",
                "shipped", "note"]
    keep = [c for c in cols if c in ("variant", "case", "setting", "cpu_s", "wall_s", "shipped",
                                     "note", "error")
            or np.isfinite(d[c].astype(float)).any()]
    names = {"err_p": "err p", "err_G": "err G" if knob != "N" else "spread G(p*)/G",
             "err_Z": "err Z", "err_own": "vs own tightest", "err_phi_p0_compression": "phi_p0 comp.",
             "err_phi_p0_decompression": "phi_p0 decomp.", "err_loop_p": "loop p",
             "err_loop_G": "loop G", "cpu_s": "CPU s", "wall_s": "wall s", "error": "error"}
    rows = []
    for _, r in d.iterrows():
        row = []
        for c in keep:
            v = r[c]
            if c in ("cpu_s", "wall_s"):
                row.append(_t(float(v)))
            elif c.startswith("err") or c == "error":
                row.append(("ref." if r["reference"] and not np.isfinite(v) else _e(float(v))))
            else:
                row.append(str(v))
        rows.append(row)
    return _md_table([names.get(c, c) for c in keep], rows)


def findings(df):
    """Data-driven statements: monotonicity, convergence and drift of the relaxations."""
    out = []
    other = _elsewhere(df)
    for (knob, variant), c in curves(_same_minimum(df, other)).items():
        if len(c) < 2:
            continue
        e = ", ".join(f"{s.split('=')[-1].strip()}: {_e(x)}" for s, x in zip(c["setting"], c["error"]))
        if not monotone(c):
            must = " (it should: this is a convergence knob)" if knob in MUST_SHRINK else ""
            out.append(f"**{knob} / {variant}**: the error does not decrease monotonically as the "
                       f"setting tightens{must}: {e}.")
        elif flat(c):
            out.append(f"**{knob} / {variant}**: no improvement as the setting tightens: {e}.")
    out += _physics_findings(df)
    conv = df[(df.knob == "relax") & df.variant.str.startswith("converged")]
    if len(conv):
        n_no = int((conv.converged == 0).sum())
        out.append(f"**relax / converged mode**: {len(conv) - n_no} of {len(conv)} relaxations "
                   "ended converged (the engine's flag: at rest after the damped phase, or FIRE "
                   "to max |F_i| < force_tol) before time_max"
                   + (f"; the other {n_no} ran to time_max ({conv.steps.max():.0f} steps); the notes "
                      "of the relaxation table give the share of their remaining kinetic energy "
                      "that is a uniform drift of the contact network." if n_no else "."))
    ref = df[(df.knob == "relax") & df.reference]
    for _, rr in ref.iterrows():
        for how, prefix in (("damped dynamics for relax.time, then FIRE", "converged ("),
                            ("FIRE at once after the step", "converged, FIRE")):
            tight = conv[(conv.case == rr.case) & conv.variant.str.startswith(prefix)]
            if len(tight):
                t = tight.loc[tight.value.astype(float).idxmin()]
                if (t.case, t.variant) in other:
                    out.append(f"**relax / {rr.case}**: the converged mode ({t.setting}: {how}) "
                               f"ends {_e(t.error)} from the reference's state, in another "
                               f"minimum (below), in {_t(t.cpu_s)} s.")
                    continue
                out.append(f"**relax / {rr.case}**: the converged mode ({t.setting}: {how}) "
                           f"reaches the reference's state to {_e(t.error)} in {_t(t.cpu_s)} s; "
                           f"damped dynamics alone needs {_t(rr.cpu_s)} s "
                           f"({rr.note.split(';')[0].replace('relaxed in ', '')}) for 1e-13.")
    out += _other_minima(df, other)
    out += _equivalent_fixed(df, other)
    if len(ref):
        out.append("**relax / reference**: relaxation to the reference took "
                   + ", ".join(f"{c}: {n}" for c, n in zip(ref.case, ref.note.str.split(";").str[0]
                                                            .str.replace('relaxed in ', ''))) + ".")
    g = df[(df.knob == "G_method") & (df.variant == "oscillatory Omega")]
    if len(g):
        best = g.loc[g.error.astype(float).idxmin()]
        out.append(f"**G_method**: the closest oscillatory value to linear response: {best.setting} "
                   f"({best.case}), relative difference {_e(best.error)} for {_t(best.cpu_s)} s "
                   "per state.")
    return out


def _other_minima(df, other=None):
    """A sentence per converged mode that ends in another minimum than the reference's
    (``other``: ``_elsewhere(df)``, if the caller has it): its error there is the difference between two states, and what its
    settings buy is its own convergence (``err_own``, against its tightest setting's state);
    and whether that state is a minimum (the stressed Hessian's negative eigenvalues)."""
    out = []
    r = df[(df.knob == "relax") & ~df.reference]
    for case, variant in sorted(_elsewhere(df) if other is None else other):
        v = r[(r.case == case) & (r.variant == variant)].sort_values("value", ascending=False)
        t = v.iloc[-1]
        tols = [q.split("=")[-1].strip() for q in v.setting]   # loosest first
        own = ", ".join(f"{q}: {_e(e)}" for q, e in zip(tols[:-1], v.err_own.iloc[:-1]))
        if t.n_negative == 0:
            hess = (f"a minimum: the stressed Hessian (rattlers out) has no negative eigenvalue, "
                    f"its lowest positive one {_e(t.lambda_min)}")
        elif t.n_negative > 0:
            hess = (f"not a minimum: the stressed Hessian has {int(t.n_negative)} negative "
                    "eigenvalue(s)")
        else:
            hess = "its Hessian not computed"
        kind = "minimum" if t.n_negative == 0 else "force-free state"
        out.append(f"**relax / {variant.rsplit(' (', 1)[0]}, {case}**: it ends in another "
                   f"{kind} than the reference's. At force_tol = {tols[-1]} it stays "
                   f"{_e(t.error)} from it (p {_e(t.err_p)}, G {_e(t.err_G)}, Z {_e(t.err_Z)}), "
                   f"while its own settings converge onto its own state (against force_tol = "
                   f"{tols[-1]}: {own}), {hess}. Its error against the reference is a "
                   "difference between two force-free states, not a convergence error: which "
                   "one a compressed state reaches depends on the path (the seed's damped "
                   "dynamics alone, damped dynamics for relax.time and then FIRE, or FIRE at "
                   "once).")
    return out


def _equivalent_fixed(df, other=None):
    """Per case: what a fixed T_R costs to be as accurate as each converged setting (not for
    the modes that end in another minimum, ``other``: ``_elsewhere(df)`` if the caller has it)."""
    out = []
    elsewhere = _elsewhere(df) if other is None else other
    r = df[(df.knob == "relax") & ~df.reference]
    for case in dict.fromkeys(r.case):
        c = r[r.case == case]
        fixed = c[c.variant.str.startswith("fixed")].sort_values("cpu_s")
        conv = c[c.variant.str.startswith("converged")].sort_values("value", ascending=False)
        if not len(fixed) or not len(conv):
            continue
        # a mode that ended in another minimum is not compared: its error is a state difference
        other = [v for v in dict.fromkeys(conv.variant) if (case, v) in elsewhere]
        conv = conv[~conv.variant.isin(other)]
        parts = []
        for _, q in conv.iterrows():
            ok = fixed[fixed.error.astype(float) <= float(q.error)]
            if len(ok):
                f = ok.iloc[0]
                parts.append(f"{q.setting} (error {_e(q.error)}, {_t(q.cpu_s)} s): {f.setting} "
                             f"({_e(f.error)}, {_t(f.cpu_s)} s, {f.cpu_s / q.cpu_s:.1f}× the CPU)")
            else:
                f = fixed.iloc[-1]
                parts.append(f"{q.setting} (error {_e(q.error)}, {_t(q.cpu_s)} s): no fixed T_R "
                             f"measured; the longest, {f.setting}, is still off by {_e(f.error)} "
                             f"at {f.cpu_s / q.cpu_s:.1f}× the CPU")
        names = " and ".join(f"'{v.rsplit(' (', 1)[0]}'" for v in other)
        skipped = (f"{names} end{'s' if len(other) == 1 else ''} in another minimum, not "
                   "compared" if other else "")
        if parts:
            out.append(f"**relax / equivalent fixed T_R, {case}**: the cheapest fixed T_R at least "
                       "as accurate as " + "; ".join(parts) + "." + (f" ({skipped}.)" if other
                                                                    else ""))
        elif other:
            out.append(f"**relax / equivalent fixed T_R, {case}**: {skipped}.")
    return out


def _physics_findings(df):
    """What the numbers say about the shipped protocols (data-driven sentences)."""
    out = []
    d = df[(df.knob == "dt") & ~df.reference]
    if len(d):
        s = d[d.shipped != ""]
        mf = [float(n.split()[-1]) for n in d.note]
        out.append(f"**dt**: over dt = {_fmt(d.value.min())}…{_fmt(d.value.max())} the pressure changes by at "
                   f"most {_e(d.err_p.max())} and Z by {_e(d.err_Z.max())} (relative), G by up to "
                   f"{_e(d.err_G.max())}"
                   + (f" ({_e(s.err_G.max())} at the shipped dt = {_fmt(s.value.iloc[0])})" if len(s) else "")
                   + f". The states end their fixed T_R with max |F_i| ≈ {min(mf):.1g}–{max(mf):.1g}: "
                   "a force-free state does not depend on dt; what changes with dt is where an "
                   "incomplete relaxation stops (and, near jamming, which minimum it heads for), "
                   "and the linear-response G computed on that unrelaxed state (as engine.run "
                   "does) is the observable most sensitive to it.")
    r = df[(df.knob == "relax") & ~df.reference]
    if len(r):
        for variant in [v for v in dict.fromkeys(r.variant) if v.startswith("fixed")]:
            g = r[r.variant == variant]
            s100 = g[g.shipped != ""]
            text = (f"**relax / {variant}**: over T_R = {_fmt(g.value.min())}…{_fmt(g.value.max())} "
                    f"the relative errors reach p {_e(g.err_p.max())}, G {_e(g.err_G.max())}, "
                    f"Z {_e(g.err_Z.max())}")
            if len(s100):
                text += (f"; at the shipped T_R = {_fmt(s100.value.iloc[0])}: p {_e(s100.err_p.max())}, "
                         f"G {_e(s100.err_G.max())}, Z {_e(s100.err_Z.max())}")
            rises = []   # cases whose residual force grows with T_R: a rearrangement on the way
            for case in dict.fromkeys(g.case):
                q = g[g.case == case].sort_values("value")
                f = q.max_force.to_numpy(float)
                up = np.flatnonzero((f[1:] > RISE * f[:-1]) & (f[1:] > ROUND_OFF))
                if up.size:
                    k0 = up[0]
                    k1 = k0 + 1 + int(np.argmax(f[k0 + 1:]))
                    rises.append(f"at {case} max |F_i| rises from {_e(f[k0])} at T_R = "
                                 f"{_fmt(q.value.iloc[k0])} to {_e(f[k1])} at T_R = "
                                 f"{_fmt(q.value.iloc[k1])}")
            if rises:
                text += ("; " + "; ".join(rises) + ": the damped trajectory seems to pass "
                         "through a rearrangement, and a T_R that ends inside it leaves the state "
                         "far from any minimum (the errors do not shrink there)")
            if g.err_G.max() > 3 * g.err_p.max():
                text += (". G (linear response on the unrelaxed state, as engine.run computes it) "
                         "is the most sensitive: the Hessian of a packing that is not at a force "
                         "minimum is not its stiffness, so G from fixed-T_R runs is only as good as "
                         "max |F_i| at the end of each state (the dataset's max_force)")
            out.append(text + ".")
    for r in df.attrs.get("G_timing", []):
        if r["method"] == "quasistatic" and r["err_vs_lr"] > 1e-3:
            ok = [q for q in df.attrs["G_timing"] if q["method"] == "quasistatic"
                  and q["err_vs_lr"] <= 1e-3]
            out.append(f"**G_method / quasistatic at N = {r['N']}**: with gamma0 = {r['gamma0']:g} it "
                       f"differs from linear response by {_e(r['err_vs_lr'])}, with a stress-strain "
                       f"curvature of {r['residual']:.2g} (≈ gamma0 for a linear response): a "
                       "contact change inside the strain window ±gamma0, so the quasistatic (and "
                       "the oscillatory, same gamma0) G is not the linear modulus there"
                       + (f"; at N = {', '.join(str(q['N']) for q in ok)} the same gamma0 agrees to "
                          f"{_e(max(q['err_vs_lr'] for q in ok))}" if ok else "")
                       + ".")
    g0 = df.attrs.get("config", {}).get("G", {}).get("gamma0")
    for case in dict.fromkeys(df[df.knob == "G_method"].case):
        g = df[(df.knob == "G_method") & (df.case == case)]
        om = g[g.variant == "oscillatory Omega"].sort_values("rank")
        qs = g[g.variant == "quasistatic gamma0"]
        same = qs[np.isclose(qs.value.astype(float), g0)] if g0 else qs.iloc[:0]
        if not (len(om) and len(same)):
            continue
        e_om, e_same = float(om.error.iloc[-1]), float(same.error.iloc[0])
        small = qs.loc[qs.value.astype(float).idxmin()]
        if e_om > 1e-3 and e_same > 1e-3 and float(small.error) <= 1e-3:
            out.append(f"**G_method / {case}**: the oscillatory G levels off "
                       f"{_e(e_om)} from linear response as Omega falls (at Omega = "
                       f"{_fmt(om.value.iloc[-1])}); the quasistatic G at the same gamma0 = "
                       f"{g0:g} is {_e(e_same)} off and at gamma0 = {_fmt(small.value)} "
                       f"{_e(float(small.error))}: the strain amplitude, not Omega, limits it here "
                       f"(contacts change within ±gamma0), so for this case gamma0 = {g0:g} "
                       "does not measure the linear modulus.")
    dp = df[(df.knob == "dphi")]
    if len(dp):
        noise = [n for n in dp.note if "below phi_p0" in n]
        med = [float(n.split("median ")[-1].split(",")[0]) for n in noise]
        top = [float(n.split("max ")[-1]) for n in noise]
        from .analysis.hysteresis import P_TOL
        if noise and max(med) > 10 * P_TOL:
            out.append(f"**dphi / phi_p0**: on compression, well below phi_p0 (0.45 < phi < "
                       f"phi_p0(ref) - 0.02), the states have |p| of median "
                       f"{min(med):.1g}–{max(med):.1g} and up to {max(top):.1g}, the median up "
                       f"to {max(med) / P_TOL:.0f} times the level p_tol = {P_TOL:g} of "
                       "hysteresis.phi_p0: the compression crossing falls wherever that noise "
                       "first stays above p_tol, so its change with dphi is not a convergence "
                       "property of dphi.")
        nn = df[(df.knob == "N")]
        if len(nn):
            spread = nn.error.astype(float).min()
            out.append(f"**dphi against N**: the seed-to-seed spread of phi_p0 (N knob) is ≥ "
                       f"{_e(spread)}; dphi errors below it are not resolved by a single seed.")
    return out


def _dirty():
    import subprocess
    try:
        here = Path(__file__).resolve().parents[1]
        out = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--", "engine"],
                             capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return " (with uncommitted changes in engine/)" if out else ""


def _engine_versions_text(versions, current):
    """Which engine code computed the tasks: the task cache is keyed on parameters only."""
    n = sum(versions.values())
    same = versions.get(current, 0)
    if same == n:
        return f"- Every task was computed by this engine (sources sha {current})."
    other = ", ".join(f"{k}: {v}" for k, v in sorted(versions.items()) if k != current)
    return (f"- Engine code of the tasks: {same} of {n} computed by this engine (sources sha "
            f"{current}); the others by other versions or not recorded ({other}): reused from the "
            "task cache, which is keyed on the task's parameters only; `--fresh` recomputes them.")


def _full_estimate_text(est, done):
    if not est:
        return "."
    if done >= 0.999 * est:
        return (f": {est / 3600:.1f} CPU-hours, measured (every task of the full study is in "
                "the task cache), about half that in wall time on two idle cores.")
    return (f"; ≈ {est / 3600:.1f} CPU-hours, of which {done / 3600:.1f} measured (full-study "
            "tasks already in the task cache) and the rest estimated from this run's CPU per "
            "planned atom-step, per knob: a rough figure and a lower bound, since relaxation "
            "near jamming and the runs' linear-response solves slow down with N. About half "
            "that in wall time on two idle cores.")


def write_report(df, out, command, elapsed=None):
    """Write accuracy.md, accuracy.csv and the Pareto plot to ``out``."""
    from .bench import machine
    from .store import atomic_write_bytes
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pareto_plot(df, out / "accuracy_pareto.png")
    atomic_write_bytes(out / "accuracy.csv", df.to_csv(index=False).encode(), fsync=False)
    a = df.attrs
    cfg = a["config"]
    m = machine()
    from engine.driver import git_commit
    wall = a["wall_s"] if elapsed is None else elapsed
    L = []
    L.append("# Accuracy against cost\n")
    L.append(f"Written by `{command}` (workflow/cost.py, driven by sweeps/accuracy.toml; its format "
             "is documented at the top of that file). Mode: "
             + ("**quick** (fewer and coarser settings, noted per knob)" if a["quick"] else "**full**")
             + ".\n")
    L.append(f"- Wall time of this study: **{wall / 60:.1f} min** with {a['workers']} worker "
             f"process(es); CPU time of all tasks: {a['cpu_s'] / 60:.1f} min. "
             f"{a['tasks_computed']} tasks computed, {a['tasks_reused']} reused from the cache.")
    L.append(f"- Machine: {m.get('cpu', '?')}, {m['cores']} cores, Python {m['python']}, "
             f"Numba {m['numba']}; load average {a['loadavg_start'][0]} at the start and "
             f"{a['loadavg_end'][0]} at the end (the machine is shared: wall times include waiting "
             "for a core, so CPU times are the cost figures below).")
    L.append(f"- Git commit {git_commit()[:12]}{_dirty()}; {time.strftime('%Y-%m-%d %H:%M %Z')}.")
    L.append(_engine_versions_text(a.get("engine_versions", {}), a.get("engine_sources")))
    if a["quick"]:
        est, done = a.get("full_estimate_s") or (None, 0.0)
        L.append("- The full study (`jamsweep cost`, no `--quick`) adds dphi down to the seed's 1e-4 "
                 "(two seeds, alpha = 0 and 1e-3), Omega down to the seed's 1e-4, N = 4000 with four "
                 "seeds, every case of the G methods, linear response near jamming up to N = 4000 "
                 "and the vDOS up to N = 4000" + _full_estimate_text(est, done))
    L.append("")
    L.append("How to read it: every knob is measured against the reference named in the table, on "
             "the states named in the detailed tables. *error* is the knob's primary error "
             "(defined in each detailed table); the cost is the CPU time of one core per protocol "
             "state or per protocol run. Per-state packings: N = "
             f"{cfg['common']['N']}, seed {cfg['common']['seed']}; *far* = relaxed at phi = "
             f"{cfg['common']['phi_far']} (p ≈ 1e-2), *near* = relaxed at p ≈ {cfg['common']['p_near']:g}.\n")
    L.append("## Summary\n")
    L.append(_md_table(["knob", "reference", "measured: loosest → tightest setting",
                        "shipped sweeps use", "why"], summary_rows(df)))
    L.append("\n![Pareto plot](accuracy_pareto.png)\n")
    L.append("*Error against CPU time, log–log, one curve per knob (the worst case over the "
             "states measured; dashed: far from jamming). Left: per-state knobs (relative errors "
             "of p, G, Z; a converged mode only on the states where it ends in the reference's "
             "minimum, see Findings). Right: per-run knobs (errors in phi_p=0). The vDOS has no "
             "curve: the only implemented method is exact.* ([PDF](accuracy_pareto.pdf), data: "
             "[accuracy.csv](accuracy.csv))\n")
    L.append("## Findings\n")
    L += [f"- {f}" for f in findings(df)]
    L.append("")
    titles = {
        "dt": "Time step (short phi-protocol runs: "
              f"{cfg['dt']['states']} compression steps of {cfg['dt']['dphi']:g} and one back, fixed "
              f"T_R = {cfg['dt']['relax_time']:g}; errors are medians over the states)",
        "relax": f"Relaxation of one state (compression by {cfg['relax']['dphi']:g}; converged mode "
                 f"with relax.time = {cfg['relax']['converged_time']:g}, time_max = "
                 f"{cfg['relax']['converged_time_max']:g}, ke_tol = force_tol²)",
        "dphi": "Phi step (phi protocol "
                f"{cfg['dphi']['phi_initial']} → {cfg['dphi']['phi_max']} → {cfg['dphi']['phi_min']}, "
                f"{_run_relax_text(cfg['dphi'])}, N = {cfg['dphi']['N']}; errors in phi_p0 "
                "absolute, loop areas relative)",
        "G_method": "Shear modulus method (per state; errors relative to linear response)",
        "N": "System size (phi protocol as for dphi; seed-to-seed standard deviation)",
        "vdos": "Vibrational density of states",
    }
    for knob in KNOBS:
        L.append(f"## {titles[knob]}\n")
        L.append(detail_table(df, knob))
        L.append("")
    L.append("## Time per state of each G method (issue 3)\n")
    L.append(f"Command: `{command}`; far packings at phi = {cfg['common']['phi_far']}, alpha = "
             f"{cfg['G_timing']['alpha']:g}, relaxed; *near*: p ≈ {cfg['common']['p_near']:g}. "
             "One core (single-threaded process).\n")
    rows = [[r["method"], r["N"], r["state"], f"{r['p']:.2g}", _t(r["cpu_s"]), _t(r["wall_s"]),
             f"{r['steps']:.3g}" if r["steps"] else "–",
             "–" if not np.isfinite(r.get("err_vs_lr", np.nan)) else _e(r["err_vs_lr"]), r["how"]]
            for r in a["G_timing"]]
    L.append(_md_table(["method", "N", "state", "p", "CPU s / state", "wall s / state",
                        "MD steps", "\\|G − G_LR\\| / G_LR", "how"], rows))
    L.append("")
    L.append("## Prepared packings\n")
    L.append(_md_table(["packing", "phi", "p", "CPU s to prepare"],
                       [[k, f"{v['phi']:.5f}", f"{v['p']:.3g}", _t(v["cpu"])]
                        for k, v in a["prepared"].items()]))
    L.append("")
    atomic_write_bytes(out / "accuracy.md", ("\n".join(L) + "\n").encode(), fsync=False)
    return out / "accuracy.md"


# --- command line -------------------------------------------------------------------------------

DEFAULT_OUT = "results/accuracy"  # like every result, outside the source tree (DESIGN.md)


def build_parser():
    ap = argparse.ArgumentParser(prog="jamsweep cost",
                                 description="What accuracy costs in time, measured for every "
                                             "knob of the simulation (sweeps/accuracy.toml).",
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="the quick study (<= 15 min on 2 cores): fewer, coarser settings")
    ap.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                    help=f"where accuracy.md, accuracy.csv and the plot go (default {DEFAULT_OUT}; "
                         "--out docs rewrites the repository's report)")
    ap.add_argument("--results", default="results", metavar="DIR",
                    help="results directory for the task cache and run files (default ./results)")
    ap.add_argument("--config", default=None, metavar="TOML",
                    help="study definition (default sweeps/accuracy.toml)")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), metavar="N",
                    help="worker processes (default: min(2, cores))")
    ap.add_argument("--fresh", action="store_true", help="ignore the task cache")
    return ap


def main(args=None):
    argv = list(sys.argv[1:] if args is None else args)
    try:
        ns = build_parser().parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    if ns.workers < 1:
        print("jamsweep cost: error: --workers must be >= 1", file=sys.stderr)
        return 2
    config = ns.config or (Path("sweeps/accuracy.toml") if Path("sweeps/accuracy.toml").exists()
                           else DEFAULT_CONFIG)
    try:
        load_config(config, ns.quick)
    except (OSError, ValueError, tomllib.TOMLDecodeError) as e:
        print(f"jamsweep cost: error: {e}", file=sys.stderr)
        return 2
    command = "jamsweep cost" + (" --quick" if ns.quick else "") + (
        f" --out {ns.out}" if ns.out != DEFAULT_OUT else "") + (
        f" --workers {ns.workers}" if ns.workers != min(2, os.cpu_count() or 1) else "")
    t0 = time.perf_counter()
    df = accuracy_table(ns.quick, config, results=ns.results, workers=ns.workers, fresh=ns.fresh,
                        progress=lambda s: print(s, file=sys.stderr, flush=True))
    path = write_report(df, ns.out, command, elapsed=time.perf_counter() - t0)
    print(f"wrote {path} ({(time.perf_counter() - t0) / 60:.1f} min)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
