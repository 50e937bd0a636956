"""jamsweep vs LAMMPS on the same model and the same initial configuration (issue 10, item 1).

    python benchmarks/lammps_compare.py                # N = 4000, phi = 0.66, alpha 0 and 1e-3
    python benchmarks/lammps_compare.py --quick        # N = 500, a few seconds
    jamsweep bench --compare                           # the same, from the CLI

The model in LAMMPS (units lj: k = m = ell_c = 1, dt = 0.05, eta = 1)
--------------------------------------------------------------------
atom_style sphere, diameter d = 1 - alpha and density 6 / (pi d^3), so that every mass is 1.

alpha = 0, exactly the engine's model (f = k (d - r) - eta v_n for r < d):

    pair_style granular
    pair_coeff * * hooke 1.0 1.0 damping velocity tangential linear_nohistory 0.0 0.0

``hooke k_n eta_n0``: normal force k_n delta with delta = d - r; ``damping velocity``: the damping
force is -eta_n0 v_n with v_n the normal relative velocity (no mass or contact-area factor; the
default damping, ``viscoelastic``, would scale it by m_eff and the contact radius). The
tangential model is mandatory in pair granular; ``linear_nohistory 0 0`` (no tangential damping,
friction coefficient 0) makes the spheres frictionless, so no torque ever acts.
For reference only (not this model: no damping), ``pair_style harmonic/cut`` with
``pair_coeff * * 0.5 1.0`` (f = 1 - r) is timed against the engine at eta = 0 (alpha = 0).
The older ``pair_style gran/hooke Kn Kt gamma_n gamma_t xmu dampflag`` damps with
m_eff gamma_n v_n, m_eff = m/2 for equal masses: ``gran/hooke 1.0 0.0 2.0 0.0 0.0 0`` is the
same model (timed too; it is LAMMPS's fastest implementation of it).

alpha > 0: the granular pair (diameters d = 1 - alpha, damping only for r < d, as the engine)
gives k (d - r) - eta v_n; the rest of the force law, g(r) = f(r) - k (d - r) for r < d and
f(r) for d <= r < 1, is

    g(r) = -k alpha            r < d
    g(r) = -k (ell_c - r)      d <= r < ell_c,

a ``table`` pair overlaid on it:

    pair_style hybrid/overlay granular table linear NT
    pair_coeff * * granular hooke 1.0 1.0 damping velocity tangential linear_nohistory 0.0 0.0
    pair_coeff * * table cohesion.table COHESION 1.0

The table is written in ``RSQ`` format with exactly NT points from r_lo to the cutoff 1.0, so
LAMMPS uses the file's values without re-splining them (its "match" case), and the grid is
chosen so that d^2 is a grid point: linear interpolation of f/r in r^2 then has a maximum force
error of ~1e-9 (printed as ``table_max_force_error``).

Integration: LAMMPS ``fix nve/sphere`` (velocity Verlet) and the engine's leapfrog give the same
positions when the damping force is taken at the half-step velocity, which both do (LAMMPS
evaluates F(x_n, v_{n-1/2}) between its two half kicks). Neighbour lists: the same skin in both,
the engine's default (``engine.simulation.DEFAULT_SKIN``, ``--skin`` to change both):
``neighbor <skin> bin``, ``neigh_modify delay 0 every 1 check yes``.

Checks (printed before the timings):
- two-particle collisions (oblique, two speeds, alpha = 0 and 1e-3): max |x_engine - x_LAMMPS|
  over the trajectory;
- on the benchmark configuration (with its velocities): per-particle total forces (elastic plus
  damping), virial pressure and virial sigma_xy of both codes.

Timing: the same configuration (``workflow.bench``: random packing rescaled to phi, relaxed,
random velocities of rms 1e-4) is run for ``--steps`` steps by ``Simulation.advance`` and by
LAMMPS ``run N pre no post no`` in this process on one core, alternately, ``--repeats`` times;
best of n each. LAMMPS's own "Loop time" is also parsed from its log, with its timing breakdown.
``--ranks 2`` adds LAMMPS on two MPI ranks (one run) and the engine's two-process aggregate.
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

ETA, DT = 1.0, 0.05
try:  # the same Verlet skin in both codes: the engine's default
    from engine.simulation import DEFAULT_SKIN as SKIN
except ImportError:  # pragma: no cover
    SKIN = 0.1
GRANULAR = "hooke 1.0 1.0 damping velocity tangential linear_nohistory 0.0 0.0"
GRAN_HOOKE = "1.0 0.0 2.0 0.0 0.0 0"   # Kn Kt gamma_n gamma_t xmu dampflag; m_eff gamma_n = eta
VARIANTS = ("granular", "gran/hooke")
# not the same model (no damping): LAMMPS's plain harmonic repulsion E = k_h (r_c - r)^2, i.e.
# f = 2 k_h (1 - r) = (1 - r) for k_h = 1/2, compared with the engine at eta = 0 (alpha = 0)
HARMONIC = "harmonic/cut"


# --- files --------------------------------------------------------------------------------------

def write_data(pk, path):
    """A LAMMPS data file (atom_style sphere) of the packing: box [0, L)^3, masses 1."""
    d = float(pk.d)
    rho = 6.0 / (np.pi * d**3)
    x, v = pk.positions.tolist(), pk.velocities.tolist()
    with open(path, "w") as f:
        f.write(f"jamsweep configuration N = {pk.N}, phi = {pk.phi:.6f}, alpha = {pk.alpha}\n\n")
        f.write(f"{pk.N} atoms\n1 atom types\n\n")
        for a in "xyz":
            f.write(f"0.0 {pk.L!r} {a}lo {a}hi\n")
        f.write("\nAtoms # sphere\n\n")
        for i in range(pk.N):
            f.write(f"{i + 1} 1 {d!r} {rho!r} {x[i][0]!r} {x[i][1]!r} {x[i][2]!r}\n")
        f.write("\nVelocities\n\n")
        for i in range(pk.N):
            f.write(f"{i + 1} {v[i][0]!r} {v[i][1]!r} {v[i][2]!r} 0 0 0\n")


def table_grid(alpha, bins_outer=20, r_lo=0.6):
    """The RSQ grid: uniform in r^2 up to 1, with d^2 on a grid point."""
    d2 = (1.0 - alpha) ** 2
    delta = (1.0 - d2) / bins_outer
    m = int(np.ceil((d2 - r_lo**2) / delta))
    rsq = d2 + delta * np.arange(-m, bins_outer + 1)
    rsq[-1] = 1.0
    return np.sqrt(rsq)


def cohesive_part(r, alpha):
    """g(r) = f(r) - k (d - r) for r < d, f(r) beyond (module docstring), and its energy."""
    d = 1.0 - alpha
    g = np.where(r < d, -alpha, -(1.0 - r))
    u = np.where(r < d, -0.5 * alpha**2 - alpha * (d - r), -0.5 * (1.0 - r) ** 2)
    return np.where(r < 1.0, g, 0.0), np.where(r < 1.0, u, 0.0)


def write_table(alpha, path):
    r = table_grid(alpha)
    g, u = cohesive_part(r, alpha)
    r, g, u = r.tolist(), g.tolist(), u.tolist()
    with open(path, "w") as f:
        f.write(f"# cohesive part of the jamsweep force law, alpha = {alpha}\n\nCOHESION\n")
        f.write(f"N {len(r)} RSQ {r[0]!r} 1.0\n\n")
        for k in range(len(r)):
            f.write(f"{k + 1} {r[k]!r} {u[k]!r} {g[k]!r}\n")
    return len(r), float(r[0])


def table_error(alpha):
    """Max |g_LAMMPS - g| of LAMMPS's linear interpolation of f/r in r^2 on our grid."""
    r = table_grid(alpha)
    g, _ = cohesive_part(r, alpha)
    rs = np.linspace(r[0], 1.0, 400001)[:-1]
    h = np.interp(rs**2, r**2, g / r)  # what pair table linear evaluates (f/r, linear in r^2)
    return float(np.max(np.abs(h * rs - cohesive_part(rs, alpha)[0])))


def input_script(data, alpha, variant, workdir, table_points=None):
    """The LAMMPS commands of the model (module docstring)."""
    cmds = ["units lj", "atom_style sphere", "boundary p p p", "atom_modify map array",
            "comm_modify vel yes", f"read_data {data}"]
    if variant == "granular":
        if alpha == 0:
            cmds += ["pair_style granular", f"pair_coeff * * {GRANULAR}"]
        else:
            cmds += [f"pair_style hybrid/overlay granular table linear {table_points}",
                     f"pair_coeff * * granular {GRANULAR}",
                     f"pair_coeff * * table {workdir}/cohesion.table COHESION 1.0"]
    elif variant == "gran/hooke":
        if alpha == 0:
            cmds += [f"pair_style gran/hooke {GRAN_HOOKE}", "pair_coeff * *"]
        else:
            cmds += [f"pair_style hybrid/overlay gran/hooke {GRAN_HOOKE} "
                     f"table linear {table_points}", "pair_coeff * * gran/hooke",
                     f"pair_coeff * * table {workdir}/cohesion.table COHESION 1.0"]
    elif variant == HARMONIC and alpha == 0:
        cmds += ["pair_style harmonic/cut", "pair_coeff * * 0.5 1.0"]
    else:
        raise ValueError(f"variant = {variant!r}: must be one of {VARIANTS + (HARMONIC,)} "
                         "(harmonic/cut only for alpha = 0)")
    cmds += [f"neighbor {SKIN} bin", "neigh_modify delay 0 every 1 check yes",
             "fix integrate all nve/sphere", f"timestep {DT}",
             "compute pv all pressure NULL virial", "thermo_style custom step c_pv",
             "thermo 0"]
    return cmds


class Lammps:
    """A LAMMPS instance holding one configuration under one model variant."""

    def __init__(self, pk, variant="granular", workdir=None, log=None):
        self.tmp = None
        if workdir is None:
            self.tmp = tempfile.TemporaryDirectory(prefix="jamsweep-lammps-")
            workdir = self.tmp.name
        self.workdir, self.pk, self.variant = str(workdir), pk, variant
        data = f"{self.workdir}/config.data"
        write_data(pk, data)
        npts = None
        if pk.alpha > 0:
            npts, _ = write_table(pk.alpha, f"{self.workdir}/cohesion.table")
        self.lmp = C.open_lammps()
        self.log = log or f"{self.workdir}/log.lammps"
        self.lmp.command(f"log {self.log}")
        for c in input_script(data, pk.alpha, variant, self.workdir, npts):
            self.lmp.command(c)
        self.commands = input_script("config.data", pk.alpha, variant, ".", npts)

    def run(self, n, pre=True):
        self.lmp.command(f"run {n}" + ("" if pre else " pre no post no"))

    def by_id(self, name):
        ids = self.lmp.numpy.extract_atom("id")
        n = self.lmp.extract_global("nlocal")
        a = np.array(self.lmp.numpy.extract_atom(name)[:n])
        out = np.empty_like(a)
        out[np.asarray(ids[:n]) - 1] = a
        return out

    def positions(self):
        x = self.by_id("x")
        return x  # LAMMPS keeps atoms in [0, L)

    def virial(self):
        """(p_virial, T_xy virial) from compute pressure ... virial."""
        from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR, LMP_TYPE_VECTOR
        p = self.lmp.extract_compute("pv", LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR)
        vec = self.lmp.extract_compute("pv", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)
        return float(p), float(vec[3])  # pxx pyy pzz pxy pxz pyz

    def close(self):
        self.lmp.close()
        if self.tmp is not None:
            self.tmp.cleanup()


def parse_log(text):
    """LAMMPS's loop time, steps, neighbour builds and timing breakdown of the last run."""
    out = {}
    loops = re.findall(r"Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps", text)
    if loops:
        t, procs, steps = loops[-1]
        out.update(loop_time_s=float(t), procs=int(procs), steps=int(steps))
    nb = re.findall(r"Neighbor list builds = (\d+)", text)
    if nb:
        out["neighbor_builds"] = int(nb[-1])
    breakdown = {}
    for sec in ("Pair", "Neigh", "Comm", "Output", "Modify", "Other"):
        m = re.findall(rf"^{sec}\s*\|.*\|\s*([\d.]+)\s*$", text, flags=re.M)
        if m:
            breakdown[sec] = float(m[-1])
    if breakdown:
        out["breakdown_percent"] = breakdown
    return out


# --- checks -------------------------------------------------------------------------------------

def engine_forces(pk, eta=ETA):
    """Total force on each particle (elastic plus damping) and virial p, sigma_xy (engine)."""
    from engine.observables import pair_forces, pairs_within_cutoff
    pairs = pairs_within_cutoff(pk)
    Fp = pair_forces(pk, pairs, eta)
    F = np.zeros((pk.N, 3))
    np.add.at(F, pairs.i, Fp)
    np.add.at(F, pairs.j, -Fp)
    T = pairs.sep.T @ Fp / pk.volume
    return F, float(np.trace(T) / 3.0), float(T[0, 1])


def force_check(pk, variant="granular"):
    """Forces, virial pressure and T_xy of both codes on ``pk`` (velocities included)."""
    import engine
    F_e, p_e, txy_e = engine_forces(pk, 0.0 if variant == HARMONIC else ETA)
    lm = Lammps(pk, variant)
    try:
        lm.run(0)
        F_l = lm.by_id("f")
        p_l, txy_l = lm.virial()
        # the static check: the same configuration at rest
        lm.lmp.command("velocity all set 0.0 0.0 0.0")
        lm.run(0)
        p0_l, _ = lm.virial()
    finally:
        lm.close()
    p0_e = engine.pressure(pk.with_(velocities=None))
    fscale = float(np.max(np.abs(F_e)))
    return {"variant": variant, "alpha": pk.alpha, "N": pk.N,
            "max_abs_force_difference": float(np.max(np.abs(F_e - F_l))),
            "max_abs_force": fscale,
            "p_virial_engine": p_e, "p_virial_lammps": p_l,
            "p_relative_difference": abs(p_e - p_l) / abs(p_e),
            "Txy_engine": txy_e, "Txy_lammps": txy_l,
            "p_static_engine": p0_e, "p_static_lammps": p0_l,
            "p_static_relative_difference": abs(p0_e - p0_l) / abs(p0_e)}


def collision_check(alpha, speed, steps=800, variant="granular"):
    """Two spheres in an oblique collision: max |x_engine - x_LAMMPS| over ``steps`` steps."""
    import engine
    from engine.simulation import Simulation
    L = 10.0
    x = np.array([[4.4, 5.0, 5.0], [5.6, 5.3, 5.05]])
    v = np.array([[speed, 0.0, 0.0], [-speed, 0.0, 0.0]])
    pk = engine.Packing(x, L, alpha, 0.0, v)
    sim = Simulation(pk, eta=ETA, dt=DT)
    lm = Lammps(pk, variant)
    worst, rmin = 0.0, np.inf
    try:
        lm.run(0)
        for _ in range(steps):
            sim.advance(1)
            lm.run(1, pre=False)
            worst = max(worst, float(np.max(np.abs(sim.x - lm.positions()))))
            rmin = min(rmin, float(np.linalg.norm(sim.x[0] - sim.x[1])))
        r_end = float(np.linalg.norm(sim.x[0] - sim.x[1]))
    finally:
        lm.close()
    return {"variant": variant, "alpha": alpha, "speed": speed, "steps": steps,
            "max_abs_position_difference": worst, "closest_approach": rmin,
            "final_separation": r_end}


def control_checks():
    """Negative controls: LAMMPS's other damping conventions must *not* reproduce the engine."""
    global GRANULAR
    saved, out = GRANULAR, []
    try:
        for damping in ("damping mass_velocity", "damping viscoelastic"):
            GRANULAR = f"hooke 1.0 1.0 {damping} tangential linear_nohistory 0.0 0.0"
            r = collision_check(0.0, 0.3)
            out.append({"lammps_model": GRANULAR,
                        "max_abs_position_difference": r["max_abs_position_difference"]})
    finally:
        GRANULAR = saved
    return out


# --- timing -------------------------------------------------------------------------------------

def _clock():
    return time.perf_counter(), time.thread_time()


def _since(t):
    w, c = _clock()
    return w - t[0], c - t[1]


def time_engine(pk, steps, eta=ETA):
    """(wall s, CPU s of this thread), info for ``steps`` steps of ``Simulation.advance``."""
    from engine.simulation import Simulation
    sim = Simulation(pk, eta=eta, dt=DT, skin=SKIN)
    t = _clock()
    done, skipped, _ = sim.advance(steps)
    w, c = _since(t)
    return (w, c), {"steps": done, "skipped": skipped, "rebuilds": sim.n_builds - 1}


def time_lammps(pk, steps, variant, breakdown=True):
    """(wall s, CPU s of this thread) of ``run steps pre no post no`` on a fresh instance, and
    (``breakdown``) LAMMPS's own loop time and breakdown from one more, untimed run."""
    lm = Lammps(pk, variant)
    try:
        lm.run(0)
        lm.run(20, pre=False)  # warm the caches
        # the same pause as before the engine's kernel calls (engine.simulation.PAUSE_S), so
        # that both codes' timed runs start alike (it is inside the engine's timed advance)
        from engine.simulation import pause_before
        pause_before(pk.N * steps)
        t = _clock()
        lm.run(steps, pre=False)
        wc = _since(t)
        if not breakdown:
            return wc, None
        # one more run with its post-run summary, for LAMMPS's own loop time and breakdown
        lm.lmp.command(f"run {steps} pre no post yes")
        lm.lmp.command("log none")
        return wc, parse_log(Path(lm.log).read_text())
    finally:
        lm.close()


def compare_timing(pk, steps, repeats, variants=VARIANTS):
    """Alternate engine and LAMMPS measurements; best of n each (atom-steps/s).

    ``atom_steps_per_s`` is wall clock (the headline figure); ``atom_steps_per_cpu_s`` uses the
    CPU time of the measuring thread, which is what the code would reach on an idle core up to
    cache and memory-bandwidth contention: on a loaded machine it is the fairer of the two.
    """
    time_engine(pk, 10)  # compile / load the cached kernel
    undamped = HARMONIC in variants and pk.alpha == 0
    variants = tuple(v for v in variants if v != HARMONIC or undamped)
    rows = {"engine": [], **{v: [] for v in variants}}
    if undamped:
        time_engine(pk, 10, eta=0.0)
        rows["engine_eta0"] = []
    info = {}
    with C.Load() as ld:
        for _ in range(repeats):
            wc, info["engine"] = time_engine(pk, steps)
            rows["engine"].append(wc)
            if undamped:
                wc, info["engine_eta0"] = time_engine(pk, steps, eta=0.0)
                rows["engine_eta0"].append(wc)
            for v in variants:
                wc, info[v] = time_lammps(pk, steps, v)
                rows[v].append(wc)
    out = {"N": pk.N, "phi": round(pk.phi, 6), "alpha": pk.alpha, "steps": steps,
           "repeats": repeats, **ld.record}
    for k, ts in rows.items():
        wall = [w for w, _ in ts]
        cpu = [c for _, c in ts]
        out[k] = {"atom_steps_per_s": pk.N * steps / min(wall),
                  "atom_steps_per_cpu_s": pk.N * steps / min(cpu),
                  "all_atom_steps_per_s": [round(pk.N * steps / t) for t in wall],
                  **info[k]}
    for v in variants:
        e = "engine_eta0" if v == HARMONIC else "engine"
        out[f"ratio_engine_over_{v}"] = (out[e]["atom_steps_per_s"]
                                         / out[v]["atom_steps_per_s"])
        out[f"ratio_cpu_engine_over_{v}"] = (out[e]["atom_steps_per_cpu_s"]
                                             / out[v]["atom_steps_per_cpu_s"])
    return out


def lammps_ranks(pk, steps, ranks, variant="granular"):
    """LAMMPS on ``ranks`` MPI ranks (one run) via the ``lmp`` executable and mpiexec."""
    lmp, mpiexec = C.lammps_executable()
    if lmp is None or mpiexec is None:
        return {"error": "lmp or mpiexec not found in this environment"}
    with tempfile.TemporaryDirectory(prefix="jamsweep-lammps-") as wd:
        write_data(pk, f"{wd}/config.data")
        npts = write_table(pk.alpha, f"{wd}/cohesion.table")[0] if pk.alpha > 0 else None
        cmds = input_script("config.data", pk.alpha, variant, ".", npts)
        cmds += ["run 0", "run 20 pre no post no", f"run {steps} pre no post yes"]
        Path(f"{wd}/in.bench").write_text("\n".join(cmds) + "\n")
        env = C.single_thread_env()
        env["LD_LIBRARY_PATH"] = f"{sys.prefix}/lib:" + env.get("LD_LIBRARY_PATH", "")
        with C.Load() as ld:
            p = subprocess.run([mpiexec, "-n", str(ranks), lmp, "-in", "in.bench", "-log",
                                "log.lammps", "-screen", "none", "-nocite"], cwd=wd, env=env,
                               capture_output=True, text=True, timeout=3600)
        log = Path(f"{wd}/log.lammps").read_text() if Path(f"{wd}/log.lammps").exists() else ""
    info = parse_log(log)
    if "loop_time_s" not in info:
        return {"error": (p.stderr or p.stdout)[-2000:]}
    return {"ranks": ranks, "variant": variant,
            "atom_steps_per_s": pk.N * info["steps"] / info["loop_time_s"], **info, **ld.record}


def engine_processes(path, steps, procs):
    """Aggregate atom-steps/s of ``procs`` independent one-thread engine processes."""
    code = ("import json,sys,time; sys.path.insert(0, sys.argv[3]); import _common as C;"
            "from engine.simulation import Simulation;"
            "pk = C.load_packing(sys.argv[1]); n = int(sys.argv[2]);"
            "skin = float(sys.argv[4]);"
            "Simulation(pk, eta=1.0, dt=0.05, skin=skin).advance(10);"
            "s = Simulation(pk, eta=1.0, dt=0.05, skin=skin); t0 = time.perf_counter();"
            "s.advance(n);"
            "print(json.dumps(pk.N * n / (time.perf_counter() - t0)))")
    here = str(Path(__file__).resolve().parent)
    with C.Load() as ld:
        ps = [subprocess.Popen([sys.executable, "-c", code, str(path), str(steps), here,
                                str(SKIN)],
                               env=C.single_thread_env(), stdout=subprocess.PIPE, text=True)
              for _ in range(procs)]
        rates = [float(p.communicate()[0]) for p in ps]
    return {"processes": procs, "aggregate_atom_steps_per_s": sum(rates),
            "per_process": rates, **ld.record}


# --- main ---------------------------------------------------------------------------------------

def run_compare(N=4000, phi=0.66, alphas=(0.0, 0.001), steps=2000, repeats=3, ranks=2,
                checks=True, variants=VARIANTS):
    ok, detail = C.lammps_status()
    out = {"machine": C.machine(), "provenance": C.provenance(), "lammps": detail}
    if not ok:
        out["error"] = detail
        return out
    out["model"] = {"alpha=0": f"pair_style granular; pair_coeff * * {GRANULAR}",
                    "alpha>0": "pair_style hybrid/overlay granular table linear NT (RSQ table of "
                               "the cohesive part, see benchmarks/lammps_compare.py)",
                    "gran/hooke": f"pair_style gran/hooke {GRAN_HOOKE}",
                    "integrator": "fix nve/sphere", "dt": DT, "skin (both codes)": SKIN}
    if checks:
        out["collisions"] = [collision_check(a, s) for a in alphas for s in (0.05, 0.3)]
        out["collisions"] += [collision_check(a, 0.3, variant="gran/hooke") for a in alphas]
        out["collision_controls"] = control_checks()
        out["table_max_force_error"] = {str(a): table_error(a) for a in alphas if a > 0}
    out["kernel"] = []
    for alpha in alphas:
        pk = C.bench_configuration(N, phi, alpha)
        entry = {}
        vs = variants + ((HARMONIC,) if alpha == 0 else ())
        if checks:
            entry["force_check"] = [force_check(pk, v) for v in vs]
        entry["timing"] = compare_timing(pk, steps, repeats, vs)
        if ranks and ranks > 1:
            path = C.bench_config_path(N, phi, alpha)
            entry["lammps_ranks"] = lammps_ranks(pk, steps, ranks)
            entry["lammps_1rank_executable"] = lammps_ranks(pk, steps, 1)
            entry["engine_processes"] = engine_processes(path, steps, ranks)
        out["kernel"].append(entry)
    out["load_at_end"] = C.loadavg()
    return out


def summary(out):
    """A short human-readable table of a ``run_compare`` result."""
    lines = []
    for e in out.get("kernel", []):
        t = e["timing"]
        line = (f"alpha = {t['alpha']}: engine {t['engine']['atom_steps_per_s'] / 1e6:.2f} M, "
                + ", ".join(f"LAMMPS {v} {t[v]['atom_steps_per_s'] / 1e6:.2f} M "
                            f"(ratio {t[f'ratio_engine_over_{v}']:.2f})"
                            for v in VARIANTS + (HARMONIC,) if v in t)
                + f"; per CPU-second: engine {t['engine']['atom_steps_per_cpu_s'] / 1e6:.2f} M, "
                + ", ".join(f"{v} {t[v]['atom_steps_per_cpu_s'] / 1e6:.2f} M"
                            for v in VARIANTS + (HARMONIC,) if v in t)
                + (f", engine eta=0 {t['engine_eta0']['atom_steps_per_cpu_s'] / 1e6:.2f} M"
                   if "engine_eta0" in t else "")
                + f"  [load {t['load_before']} -> {t['load_after']}]")
        lines.append(line)
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 500, 500 steps")
    ap.add_argument("--N", type=int, default=4000)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--alpha", type=float, action="append")
    ap.add_argument("--ranks", type=int, default=2, help="also LAMMPS on this many MPI ranks")
    ap.add_argument("--no-checks", action="store_true")
    ap.add_argument("--skin", type=float, help="Verlet skin of both codes (default: the "
                    "engine's default)")
    ap.add_argument("--json", help="also write the result here")
    ns = ap.parse_args(argv)
    N, steps = (500, 500) if ns.quick else (ns.N, ns.steps)
    if ns.skin is not None:
        global SKIN
        SKIN = ns.skin
    out = run_compare(N, 0.66, tuple(ns.alpha or (0.0, 0.001)), steps, ns.repeats,
                      ns.ranks, not ns.no_checks)
    print(C.dump(out, ns.json))
    if "error" in out:
        print(out["error"], file=sys.stderr)
        return 1
    print(summary(out), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
