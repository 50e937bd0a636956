"""Markdown tables of the benchmark results in results/bench/ (for docs/benchmarks.md).

    python benchmarks/report.py                 # every table whose JSON exists
    python benchmarks/report.py kernel scaling  # some of them

Reads only the JSON files the other scripts wrote; computes nothing new.
"""

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402


def _load(name):
    p = C.OUT / name
    return json.loads(p.read_text()) if p.exists() else None


def _M(x):
    return f"{x / 1e6:.2f} M"


def _load_str(r):
    b, a = r.get("load_before"), r.get("load_after")
    return f"{b[0]:.1f} → {a[0]:.1f}" if b and a else ""


def _prov(d):
    p = d.get("provenance", {})
    return (f"commit {p.get('git_commit')}, engine sha {p.get('engine_sha256')}"
            f"{' (dirty)' if p.get('engine_dirty') else ''}, {d.get('machine', {}).get('date')}"
            f"{_cpu(d)}")


def _cpu(d):
    """', on <cpu>' where the JSON records the machine's CPU."""
    cpu = d.get("machine", {}).get("cpu", "")
    return f", on {cpu}" if cpu else ""


def kernel(name="lammps_compare_1core.json"):
    d = _load(name)
    if d is None:
        return ""
    out = [f"From `{name}` ({_prov(d)}; {d.get('lammps')}).", "",
           "| α | code / model | atom-steps/s (wall, best of n) | per CPU-second (best of n) | "
           "engine ÷ this (wall / CPU) | LAMMPS breakdown | load 1-min |",
           "|---|---|---|---|---|---|---|"]
    names = {"engine": "jamsweep engine (η = 1)", "engine_eta0": "jamsweep engine, η = 0",
             "granular": "LAMMPS `granular` hooke + damping velocity",
             "gran/hooke": "LAMMPS `gran/hooke` (same model)",
             "harmonic/cut": "LAMMPS `harmonic/cut` (η = 0, not the model)"}
    for e in d["kernel"]:
        t = e["timing"]
        for k, label in names.items():
            if k not in t:
                continue
            r = t[k]
            ratio = ""
            if k not in ("engine", "engine_eta0"):
                ratio = (f"{t[f'ratio_engine_over_{k}']:.2f} / "
                         f"{t[f'ratio_cpu_engine_over_{k}']:.2f}")
            bd = r.get("breakdown_percent")
            bd = f"Pair {bd['Pair']:.0f}%, Comm {bd['Comm']:.0f}%, Modify {bd['Modify']:.0f}%" \
                if bd else ""
            label = label + (" + `table`" if t["alpha"] > 0 and k in ("granular", "gran/hooke")
                             else "")
            out.append(f"| {t['alpha']} | {label} | {_M(r['atom_steps_per_s'])} | "
                       f"{_M(r['atom_steps_per_cpu_s'])} | {ratio} | {bd} | {_load_str(t)} |")
    return "\n".join(out)


def checks(name="lammps_compare_1core.json"):
    d = _load(name)
    if d is None or "collisions" not in d:
        return ""
    out = ["| check | α | LAMMPS model | result |", "|---|---|---|---|"]
    for c in d["collisions"]:
        out.append(f"| two-particle oblique collision, speed {c['speed']}, {c['steps']} steps "
                   f"(closest approach r = {c['closest_approach']:.3f}) | {c['alpha']} | "
                   f"{c['variant']} | max \\|Δx\\| = {c['max_abs_position_difference']:.1e} |")
    for c in d.get("collision_controls", []):
        out.append(f"| control: the same collision with another damping convention | 0 | "
                   f"`{c['lammps_model'].split(' tangential')[0]}` | max \\|Δx\\| = "
                   f"{c['max_abs_position_difference']:.2g} (must differ) |")
    for e in d["kernel"]:
        for f in e.get("force_check", []):
            out.append(f"| N = {f['N']} benchmark configuration with velocities: per-particle "
                       f"force (max \\|F\\| = {f['max_abs_force']:.1e}) | {f['alpha']} | "
                       f"{f['variant']} | max \\|ΔF_i\\| = {f['max_abs_force_difference']:.1e}; "
                       f"virial p {f['p_virial_engine']:.6e} vs {f['p_virial_lammps']:.6e} "
                       f"(rel. {f['p_relative_difference']:.0e}); T_xy "
                       f"{f['Txy_engine']:.6e} vs {f['Txy_lammps']:.6e}; static p rel. "
                       f"{f['p_static_relative_difference']:.0e} |")
    return "\n".join(out)


def two_cores(name="lammps_compare_2core.json"):
    d = _load(name)
    if d is None:
        return ""
    out = [f"From `{name}` ({_prov(d)}).", "",
           "| α | what | atom-steps/s (wall) | load 1-min |", "|---|---|---|---|"]
    for e in d["kernel"]:
        a = e["timing"]["alpha"]
        r1 = e.get("lammps_1rank_executable", {})
        r2 = e.get("lammps_ranks", {})
        ep = e.get("engine_processes", {})
        if "atom_steps_per_s" in r1:
            out.append(f"| {a} | LAMMPS granular, 1 MPI rank (`lmp` executable) | "
                       f"{_M(r1['atom_steps_per_s'])} | {_load_str(r1)} |")
        if "atom_steps_per_s" in r2:
            out.append(f"| {a} | LAMMPS granular, 2 MPI ranks, one run | "
                       f"{_M(r2['atom_steps_per_s'])} ({r2['atom_steps_per_s'] / r1.get('atom_steps_per_s', np.nan):.2f}×) | "
                       f"{_load_str(r2)} |")
        if ep:
            out.append(f"| {a} | jamsweep, 2 independent one-thread processes (aggregate) | "
                       f"{_M(ep['aggregate_atom_steps_per_s'])} | {_load_str(ep)} |")
            out.append(f"| {a} | jamsweep, one run on 2 threads | = one thread (the kernels "
                       f"are serial) | |")
    return "\n".join(out)


def scaling(name="scaling.json"):
    d = _load(name)
    if d is None:
        return ""
    out = [f"From `{name}` ({_prov(d)}).", "",
           "| N | atom-steps/s (wall) | per CPU-s | ns per atom-step (CPU) | list pairs / particle "
           "(boundary share) | rebuild (ms, ns/atom) | measure_state (ms) | linear-response G (s) "
           "| arrays (MB) | peak RSS (MB) | load 1-min |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in d["results"]:
        if "error" in r:
            out.append(f"| {r['N']} | error | | | | | | | | | |")
            continue
        g = r.get("G_linear_response_s_cpu")
        b = r.get("boundary_pair_fraction")
        out.append(f"| {r['N']} | {_M(r['atom_steps_per_s'])} | {_M(r['atom_steps_per_cpu_s'])}"
                   f" | {r['ns_per_atom_step_cpu']:.0f} | {r['list_pairs_per_particle']:.2f}"
                   f"{'' if b is None else f' ({b:.0%})'} | "
                   f"{r['rebuild_ms_cpu']:.1f}, {r['rebuild_ns_per_atom']:.0f} | "
                   f"{r['measure_state_ms_cpu']:.1f} | {'' if g is None else f'{g:.2f}'} | "
                   f"{r['simulation_arrays_MB']:.2f} | "
                   f"{max(r['peak_rss_MB'].values()):.0f} | {_load_str(r)} |")
    return "\n".join(out)


def windows(name):
    d = _load(name)
    if d is None:
        return ""
    modes = list(d["windows"])
    out = [f"From `{name}` ({_prov(d)}). CPU s per state (mean of "
           f"{d['method']['states']} timed states after {d['method']['burn']} untimed), MD+FIRE "
           "steps per state, and for the converged modes the fraction of states at rest.", "",
           "| branch | φ window | " + " | ".join(f"{m}: CPU s, steps" for m in modes)
           + " | engine per step (ms) | LAMMPS per step (ms) | G (s) |",
           "|---|---|" + "---|" * len(modes) + "---|---|---|"]
    ps = d.get("per_step", {}).get("per_window", {})
    for key in d["windows"][modes[0]]:
        b, p = key.split(":")
        cells = []
        for m in modes:
            s = d["windows"][m][key]
            conv = f", {s['converged_fraction']:.0%} at rest" if m != "fixed" else ""
            cells.append(f"{s['cpu']:.3f}, {s['steps']:.0f}{conv}")
        pw = ps.get(f"{b}:{float(p)}", {})
        g = next((d["windows"][m][key].get("G_cpu") for m in modes
                  if "G_cpu" in d["windows"][m][key]), None)
        ms = [f"{1e3 * pw[k]:.3f}" if k in pw else "" for k in ("engine_step_cpu",
                                                                 "lammps_step_cpu")]
        out.append(f"| {b} | {float(p):.3f} | " + " | ".join(cells)
                   + f" | {ms[0]} | {ms[1]} | {'' if g is None else f'{g:.2f}'} |")
    return "\n".join(out)


def protocol_estimates(name):
    d = _load(name)
    if d is None:
        return ""
    e = d["estimate"]
    out = [f"From `{name}` ({_prov(d)}).", "",
           "| mode | CPU (h) | fixed T_R = 100 / mode (CPU) | wall (h, as loaded) | "
           "MD+FIRE steps | skipped exactly |", "|---|---|---|---|---|---|"]
    fixed = e.get("fixed", {}).get("cpu_s")
    for m, r in e.items():
        if not isinstance(r, dict) or "cpu_s" not in r:
            continue
        ratio = f"{fixed / r['cpu_s']:.2f}" if fixed else ""
        out.append(f"| {m} | {r['cpu_s'] / 3600:.3f} | {ratio} | {r['wall_s'] / 3600:.3f} | "
                   f"{r['md_steps']:.3g} | {r['skipped_steps']:.3g} |")
        if "with_G_cpu_s" in r:
            out.append(f"| {m} + linear-response G every {r['G_every']} states | "
                       f"{r['with_G_cpu_s'] / 3600:.3f} ({r['with_G_cpu_s'] / 60:.1f} min, of "
                       f"which G {r['G_cpu_s'] / 60:.1f} min) | | "
                       f"{r['with_G_wall_s'] / 3600:.3f} | | |")
    ps = d.get("per_step")
    if ps:
        out.append(f"| every step of T_R integrated, engine kernel (no shortcuts, no "
                   f"measurements) | {ps['engine_no_shortcuts_cpu_s'] / 3600:.2f} | | "
                   f"{d['estimate']['no_shortcut_estimate']['md_steps']:.3g} | 0 |")
        if "lammps_cpu_s" in ps:
            out.append(f"| every step of T_R integrated, LAMMPS granular (no measurements) | "
                       f"{ps['lammps_cpu_s'] / 3600:.2f} | | "
                       f"{d['estimate']['no_shortcut_estimate']['md_steps']:.3g} | 0 |")
    return "\n".join(out)


def bench(name):
    """The JSON ``jamsweep bench`` printed (kept under ``name``): per case the best one-thread
    rate, every repeat, and the two-process aggregate."""
    d = _load(name)
    if d is None:
        return ""
    m = d.get("machine", {})
    when = f"commit {m['git_commit']}, {m['date']}, " if "date" in m else ""
    out = [f"From `{name}` ({when}{m.get('cpu')}, {m.get('cores')} cores, numba "
           f"{m.get('numba')}).", "",
           "| case | atom-steps/s, one thread, best (every repeat) | all cores, aggregate |",
           "|---|---|---|"]
    for r in d["results"]:
        reps = ", ".join(f"{x / 1e6:.2f}" for x in r["all_atom_steps_per_s"])
        out.append(f"| α = {r['alpha']}, N = {r['N']}, φ = {r['phi']} | "
                   f"{r['atom_steps_per_s'] / 1e6:.2f} M ({reps}) | "
                   f"{r.get('all_cores_aggregate', float('nan')) / 1e6:.1f} M |")
    return "\n".join(out)


def series(tag, target=30e6):
    """Every ``jamsweep bench`` (``bench_<tag>_*.json``) and ``lammps_compare.py``
    (``lammps_compare_1core_<tag>_*.json``) run of one series in time order, one row each: the
    engine's one-thread rate at each α (a bench's best of its repeats, with their range) and
    LAMMPS ``gran/hooke`` at α = 0, the VM's level; then how many runs passed ``target``."""
    runs = []
    for p in sorted(C.OUT.glob(f"bench_{tag}_*.json")):
        d = json.loads(p.read_text())
        rates = {r["alpha"]: (r["atom_steps_per_s"], r["all_atom_steps_per_s"])
                 for r in d["results"]}
        runs.append((d["machine"]["date"], "`jamsweep bench`", d["machine"]["git_commit"],
                     rates, None))
    for p in sorted(C.OUT.glob(f"lammps_compare_1core_{tag}_*.json")):
        d = json.loads(p.read_text())
        t = {e["timing"]["alpha"]: e["timing"] for e in d["kernel"]}
        rates = {a: (x["engine"]["atom_steps_per_s"], None) for a, x in t.items()}
        hooke = t.get(0.0, {}).get("gran/hooke", {}).get("atom_steps_per_s")
        runs.append((d["machine"]["date"], "`lammps_compare.py`", d["machine"]["git_commit"],
                     rates, hooke))
    if not runs:
        return ""
    runs.sort(key=lambda r: r[0])
    alphas = sorted({a for r in runs for a in r[3]})

    def cell(rate):
        best, every = rate
        mark = "**" if best >= target else ""
        spread = f" ({min(every) / 1e6:.2f}–{max(every) / 1e6:.2f} M)" if every else ""
        return f"{mark}{_M(best)}{mark}{spread}"

    out = [f"Series `{tag}`: {len(runs)} runs; bold: at least {target / 1e6:.0f} M.", "",
           "| run (UTC) | command | commit | " + " | ".join(
               f"α = {a}, one thread" for a in alphas) + " | LAMMPS `gran/hooke`, α = 0 |",
           "|---|---|---|" + "---|" * len(alphas) + "---|"]
    for when, cmd, commit, rates, hooke in runs:
        cells = " | ".join(cell(rates[a]) if a in rates else "" for a in alphas)
        out.append(f"| {when[11:16]} | {cmd} | {commit} | {cells} | "
                   f"{_M(hooke) if hooke else ''} |")
    out.append("")
    for a in alphas:
        for cmd in ("`jamsweep bench`", "`lammps_compare.py`"):
            got = [r[3][a][0] for r in runs if r[1] == cmd and a in r[3]]
            if got:
                out.append(f"- α = {a}, {cmd}: {sum(g >= target for g in got)} of {len(got)} "
                           f"runs at least {target / 1e6:.0f} M ({min(got) / 1e6:.2f}–"
                           f"{max(got) / 1e6:.2f} M).")
    return "\n".join(out)


def bench_configuration(name="bench_configuration.json"):
    """The A/B of ``bench_configuration.py``: the bench on the time-capped, the at-rest and
    (since 2026-12-20) the at-rest-and-stable relaxation of the same packing."""
    d = _load(name)
    if d is None:
        return ""
    stable = "stable" in d["results"][0]
    out = [f"From `{name}` ({_prov(d)}): N = {d['N']}, {d['steps']} steps, in one process and "
           "alternately.", "",
           "| α | relaxation | its residual max \\|F_i\\| (τ used) | atom-steps per CPU-s, best "
           "(every repeat, M) | list builds | kinetic energy before → after | "
           + ("potential energy before → after | " if stable else "")
           + "moved > 0.01 | load 1-min |", "|---|---|---|---|---|---|---|" + ("---|" if stable
                                                                              else "") + "---|"]
    labels = ({"capped": "FIRE cut off at 5000 τ", "at_rest": "to rest (before 2026-12-20)",
               "stable": "to rest, stable under its velocities (now)",
               "cached": "the cached one of `lammps_compare.py` and `ab_engine.py`"} if stable
              else {"capped": "FIRE cut off at 5000 τ (before)", "at_rest": "to rest (now)"})
    for r in d["results"]:
        for k, label in labels.items():
            if k not in r:
                continue
            c = r[k]
            reps = ", ".join(f"{x / 1e6:.1f}" for x in c["all"])
            if stable and c.get("relax_attempts", 0) > 1:
                label += f", {c['relax_attempts']} relaxations"
            u = f"{c['u_before']:.4f} → {c['u_after']:.4f} | " if stable else ""
            relax = (f"{c['relax_max_force']:.1e} ({c['relax_time']:.0f})"
                     if "relax_time" in c else "an earlier engine's")
            out.append(f"| {r['alpha']} | {label} | {relax} | "
                       f"{_M(c['atom_steps_per_cpu_s'])} ({reps}) | "
                       f"{c['builds']} | {c['ke_before']:.1e} → {c['ke_after']:.1e} | {u}"
                       f"{c['moved_over_0.01']} | {_load_str(r)} |")
    return "\n".join(out)


def ab_engine(name):
    """``ab_engine.py``: the working tree's engine against an earlier commit's, per case."""
    d = _load(name)
    if d is None:
        return ""
    out = [f"From `{name}` ({_prov(d)}): against {d['against']}, alternately in one process, "
           "thread CPU per step.", "",
           "| case | steps | reference: median (best), µs | working tree: median (best), µs | "
           "paired ratio reference / working tree, median (range) | bitwise the same end | "
           "load 1-min |", "|---|---|---|---|---|---|---|"]
    labels = {"md": "MD, bench configuration (φ = 0.66, α = 0.001)",
              "md0": "MD, bench configuration at α = 0",
              "gas": "MD, dilute gas (φ = 0.05)", "fire": "FIRE after a step of 1e-4 in φ"}
    for k, r in d["results"].items():
        a, b = r["reference_us_per_step"], r["working tree_us_per_step"]
        out.append(f"| {labels.get(k, k)} | {r['steps']} | {a['median']:.1f} ({a['best']:.1f}) | "
                   f"{b['median']:.1f} ({b['best']:.1f}) | {r['ratio_median']:.3f} "
                   f"({r['ratio_range'][0]:.3f}–{r['ratio_range'][1]:.3f}) | "
                   f"{'yes' if r['bitwise_same_end'] else 'no'} | {_load_str(r)} |")
    return "\n".join(out)


def full_runs(N=4000):
    rows = []
    for p in sorted(C.OUT.glob(f"protocol_N{N}_a*_full*.json")):
        d = json.loads(p.read_text())
        for m, r in d["full"].items():
            if m == "agreement" or "wall_s" not in r:
                continue
            steps = float(np.sum(r.get("relax_steps", [np.nan])))
            skipped = float(np.sum(r.get("relax_skipped", [np.nan])))
            conv = float(np.mean(r.get("converged", [np.nan])))
            g = f", G at {r['G_states']} states ({r['G_nonzero_states']} rigid)" \
                if "G_states" in r else ""
            rows.append(f"| {d['alpha']} | {m}{g} | {r['states']} | {r['wall_s'] / 60:.1f} | "
                        f"{r['cpu_s'] / 60:.1f} | {steps:.3g} | {skipped:.3g} | {conv:.0%} | "
                        f"{_load_str(r)} | `{p.name}` ({d['provenance']['git_commit']}"
                        f"{_cpu(d)}) |")
    if not rows:
        return ""
    return "\n".join(["| α | mode | states | wall (min) | CPU (min) | MD+FIRE steps | skipped "
                      "exactly | states converged | load 1-min | file (commit) |",
                      "|---|---|---|---|---|---|---|---|---|---|"] + rows)


# the phi ranges of the seed's protocol where the cost per state differs (docs/benchmarks.md)
FULL_RANGES = (("compression", 0.0, 0.05), ("compression", 0.05, 0.3), ("compression", 0.3, 0.45),
               ("compression", 0.45, 0.6), ("compression", 0.6, 0.69),
               ("decompression", 0.6, 0.69), ("decompression", 0.0, 0.6))


def _range_row(mode, branch, span, wall, steps, g):
    return (f"| {mode} | {branch} | {span} | {wall.size} | {wall.sum() / 60:.2f} | "
            f"{int(steps.sum())} | {wall.sum() / max(steps.sum(), 1) * 1e6:.0f} | {g} |")


def full_same(a, b):
    """Whether two full runs' per-state p, Z and G are bit for bit the same, and their steps."""
    da, db = _load(a), _load(b)
    if da is None or db is None:
        return ""
    rows = [f"Full runs `{a}` ({_prov(da)}) and `{b}` ({_prov(db)}).", "",
            "| mode | states | MD+FIRE steps | p, Z, G the same bit for bit |", "|---|---|---|---|"]
    for m, ra in da["full"].items():
        rb = db["full"].get(m)
        if m == "agreement" or rb is None or "p" not in ra:
            continue
        same = all(np.array_equal(np.asarray(ra[k], float), np.asarray(rb[k], float),
                                  equal_nan=True) for k in ("p", "Z", "G"))
        steps = [int(np.sum(r["relax_steps"])) for r in (ra, rb)]
        rows.append(f"| {m} | {ra['states']} / {rb['states']} | {steps[0]:,} / {steps[1]:,} | "
                    f"{'yes' if same else 'no'} |")
    return "\n".join(rows)


def full_ranges(name):
    """Where a full run's time went: per range of phi, the states' wall time, MD+FIRE steps,
    wall per step, and the median wall time of the states with G and without (a median: the
    first state, which relaxes the random placement, is a G state and takes seconds)."""
    d = _load(name)
    if d is None:
        return ""
    out = [f"From `{name}` ({_prov(d)}).", "",
           "| mode | branch | φ | states | wall (min) | MD+FIRE steps | µs per step | "
           "wall per state, median, with / without G (s) |", "|---|---|---|---|---|---|---|---|"]
    for m, r in d["full"].items():
        if "state_wall" not in r:
            continue
        phi, br, w, s = (np.asarray(r[k]) for k in ("phi", "branch", "state_wall", "relax_steps"))
        has_G = np.array([g is not None and g == g for g in r["G"]])
        for b, lo, hi in FULL_RANGES:
            sel = (br == b) & (phi >= lo) & (phi < hi)
            if sel.any():
                with_G, without = sel & has_G, sel & ~has_G
                g = (f"{np.median(w[with_G]):.3f} / {np.median(w[without]):.3f}"
                     if with_G.any() and without.any() else "")
                out.append(_range_row(m, b, f"{lo:g}–{hi:g}", w[sel], s[sel], g))
        out.append(_range_row(m, "all", "", w, s, ""))
    return "\n".join(out)


def full_agreement(N=4000):
    """p and Z of the fixed and converged full runs at matching phi."""
    out = []
    for alpha in (0.0, 0.001):
        runs = {}
        for p in C.OUT.glob(f"protocol_N{N}_a{alpha}_full*.json"):
            d = json.loads(p.read_text())
            for m, r in d["full"].items():
                if m != "agreement" and "p" in r:
                    runs[m] = r
        if "fixed" not in runs or "converged" not in runs:
            continue
        f, c = runs["fixed"], runs["converged"]
        n = min(len(f["p"]), len(c["p"]))
        pf, pc = np.array(f["p"][:n]), np.array(c["p"][:n])
        zf, zc = np.array(f["Z"][:n]), np.array(c["Z"][:n])
        phi, br = np.array(f["phi"][:n]), np.array(f["branch"][:n])
        for b in ("compression", "decompression"):
            for lo, hi in ((0.0, 0.5), (0.5, 0.6), (0.6, 0.64), (0.64, 0.66), (0.66, 0.681)):
                s = (br == b) & (phi >= lo) & (phi < hi)
                if not s.any():
                    continue
                dp = np.abs(pf[s] - pc[s])
                rel = dp / np.maximum(np.abs(pc[s]), 1e-7)
                out.append(f"| {alpha} | {b} | [{lo}, {hi}) | {s.sum()} | {np.median(dp):.1e} / "
                           f"{dp.max():.1e} | {np.median(rel):.1e} / {rel.max():.1e} | "
                           f"{np.median(np.abs(zf[s] - zc[s])):.3f} / "
                           f"{np.abs(zf[s] - zc[s]).max():.3f} |")
    if not out:
        return ""
    return "\n".join(["| α | branch | φ range | states | \\|Δp\\| median / max | "
                      "\\|Δp\\|/p median / max | \\|ΔZ\\| median / max |",
                      "|---|---|---|---|---|---|---|"] + out)


def equivalent(alpha):
    d = _load(f"protocol_N4000_a{alpha}.json")
    if d is None or "equivalent_fixed" not in d:
        return ""
    e = d["equivalent_fixed"]
    out = ["| branch | φ | damped time to max \\|F\\| < 1e-10 (τ) | CPU s | fixed T_R = 100: "
           "max \\|F\\| at the end | converged mode CPU s/state |",
           "|---|---|---|---|---|---|"]
    for s in e["states"]:
        key = f"{s['branch']}:{s['phi0']}"
        wf = d["windows"]["fixed"].get(key, {})
        wc = d["windows"].get("converged", {}).get(key, {})
        fmax = max((r["max_force"] for r in wf.get("rows", [])), default=np.nan)
        t = f"{s['time_needed']:.0f}" + ("" if s["converged"] else " (not reached)")
        out.append(f"| {s['branch']} | {s['phi0']} | {t} | {s['cpu_s']:.1f} | {fmax:.1e} | "
                   f"{wc.get('cpu', np.nan):.2f} |")
    return "\n".join(out)


def _G_solve(s):
    g = s.get("G_solve")
    if g is None:
        return ""
    cg = f" ({g['cg_iterations']}, {g['cg_stopped']})" if "cg_iterations" in g else ""
    return f"{s['G']:.2g}; {s['G_cpu']:.2f}, {g.get('solver')}{cg}"


def residual(alpha=0.001):
    """Where the converged mode's residual force sits (protocol_end_to_end.py --residual)."""
    d = _load(f"protocol_N4000_a{alpha}.json")
    if d is None or "residual" not in d:
        return ""
    r = d["residual"]
    out = [f"From `protocol_N4000_a{alpha}.json` ({_prov(r)}).", "",
           "| branch | φ | Z | converged (3 states) | network: max \\|F_i\\| / median | network "
           "above 1e-10 / 1e-8 | rattlers: n / max \\|F_i\\| | linear-response G; CPU s, solver "
           "(CG iterations, stop) |",
           "|---|---|---|---|---|---|---|---|"]
    for s in r["states"]:
        nw, ra = s["network"], s["rattlers"]
        conv = "".join("y" if c else "n" for c in s["converged"])
        out.append(f"| {s['branch']} | {s['phi']} | {s['Z']:.3f} | {conv} | {nw['max']:.1e} / "
                   f"{nw['median']:.1e} | {nw['above']['1e-10']} / {nw['above']['1e-08']} of "
                   f"{nw['n']} | {ra['n']} / {ra['max']:.1e} | {_G_solve(s)} |")
    return "\n".join(out)


def _mmd(r):
    m = r.get("direct_mmd")  # not in the runs before the METIS order
    return "" if m is None else f"{m['cpu_s']:.3f}"


def G_solve(name="G_solve.json"):
    """The non-affine solve of the linear-response G, four routes (benchmarks/G_solve.py)."""
    d = _load(name)
    if d is None:
        return ""
    out = [f"From `{name}` ({_prov(d)}); thread CPU, best of the repeats; Xi^T u of every "
           "converged route against the direct solution's.", "",
           "| system | φ | dof | matrix-free CG (engine): s, iterations, stop, answer from | "
           "scipy `cg`, assembled: s, iterations, stop | direct (symmetric LU, METIS order): s | "
           "the same LU, SuperLU's MMD order: s | agreement |", "|---|---|---|---|---|---|---|---|"]
    for r in d["systems"]:
        if "skipped" in r:
            out.append(f"| {r['system']} | | skipped: {r['skipped']} | | | | | |")
            continue
        c, sc, di = r["cg"], r["scipy_cg"], r["direct"]
        neg = " (negative curvature met)" if c.get("negative_curvature") else ""
        out.append(f"| {r['system']} | {r['phi']:.4f} | {r['dof']} | {c['cpu_s']:.3f}, "
                   f"{c['iterations']}, {c['stopped']}{neg}, {c['answer_from']} | "
                   f"{sc['cpu_s']:.3f}, {sc['iterations']}, {sc['stopped']} | "
                   f"{di['cpu_s']:.3f} | {_mmd(r)} | {r['agree']:.1e} |")
    return "\n".join(out)


def throughput(name="sweep_throughput.json"):
    d = _load(name)
    if d is None:
        return ""
    out = [f"From `{name}` ({_prov(d)}); {len(d['sweeps'])} sweeps, N = {d['N']}, dphi = "
           f"{d['dphi']}.", "",
           "| workers | sweep wall (s) | runs/hour | engine time in the tasks (s) | Dask overhead "
           "per run (s) | load 1-min |", "|---|---|---|---|---|---|"]
    for r in d["sweeps"]:
        out.append(f"| {r['workers']} | {r['wall_s']:.1f} | {r['runs_per_hour']:.0f} | "
                   f"{r['engine_s']:.1f} | {r['dask_overhead_per_run_s']:.2f} | {_load_str(r)} |")
    s = d["serial_in_process"]
    out.append(f"| in-process, no Dask | {s['wall_s']:.1f} | {3600 * s['runs'] / s['wall_s']:.0f} "
               f"| {s['wall_s']:.1f} | – | {_load_str(s)} |")
    out += ["", f"Best speedup 2 workers / 1 worker: **{d['speedup_2_over_1']:.2f}×**. Empty "
            "LocalCluster start + stop: " + ", ".join(f"{c['workers']} worker(s) "
                                                     f"{c['start_stop_s']:.1f} s"
                                                     for c in d["empty_cluster"])
            + (f"; a fresh process: imports {d['fresh_process']['import_s']:.1f} s, first run "
               f"{d['fresh_process']['first_run_extra_s']:.1f} s longer than the second "
               "(Numba cache loading)." if "fresh_process" in d else ".")]
    m = d.get("marginal_overhead")
    if m:
        out += ["", f"Marginal overhead (one more tiny run in a running one-worker sweep; "
                f"{m['small']['runs']} against {m['large']['runs']} runs): **"
                f"{m['per_run_s']:.2f} s per run**; one-time start-up (cluster, worker imports, "
                f"Numba cache): {m['fixed_s']:.1f} s."]
    return "\n".join(out)


def profile(name="profile_N4000.json"):
    d = _load(name)
    if d is None:
        return ""
    out = [f"From `{name}` ({_prov(d)}). µs per step, N = 4000, φ = 0.66, thread CPU time, "
           "best of n.", "",
           "| part | α = 0 | α = 0.001 | gas: φ = 0.05, α = 0.001 |", "|---|---|---|---|"]
    a0, a1 = d.get("alpha=0.0", {}), d.get("alpha=0.001", {})
    phases = [a0.get("phases", {}), a1.get("phases", {}), d.get("gas", {})]
    keys = list(phases[1].get("per_step", phases[0].get("per_step", {})))
    for k in keys:
        cells = []
        for p in phases:
            v = p.get("per_step", {}).get(k, {}).get("cpu_us")
            f = p.get("fraction_of_full_kernel", {}).get(k)
            cells.append("" if v is None else f"{v:.1f}" + ("" if f is None else f" ({f:.0%})"))
        out.append(f"| {k} | " + " | ".join(cells) + " |")
    if d.get("gas"):
        g = d["gas"]
        out += ["", f"gas: {g['list_pairs_per_particle']:.3f} listed pairs per particle, "
                f"{g['pairs_within_ell_c_per_particle']:.3f} within ℓc."]
    for a, lab in ((a0, "α = 0"), (a1, "α = 0.001")):
        if not a:
            continue
        p = a["phases"]
        out.append("")
        out.append(f"{lab}: {p['list_pairs_per_particle']:.2f} listed pairs per particle, "
                   f"{p['pairs_within_ell_c_per_particle']:.2f} within ℓc; "
                   f"{p['ns_per_listed_pair_per_step']:.1f} ns per listed pair per step; list "
                   f"traversal alone {p['pair_list_traversal_over_pair_forces']:.0%} of the pair "
                   f"loop; rebuild {a['rebuild']['rebuild_ms_cpu']:.1f} ms; "
                   "ordering (M atom-steps per CPU-s): " + ", ".join(
                       f"{k} {v['atom_steps_per_cpu_s'] / 1e6:.1f}" for k, v in a["ordering"].items())
                   + "; skin (M per CPU-s, listed pairs): " + ", ".join(
                       f"{k}: {v['atom_steps_per_cpu_s'] / 1e6:.1f}, {v['list_pairs_per_particle']:.2f}"
                       for k, v in a["skin"].items())
                   + "; per-state measurements (ms CPU): " + ", ".join(
                       f"{k} {v['ms_cpu']:.1f}" for k, v in a["measurements"].items()))
    co = d.get("call_overhead")
    if co:
        out.append("")
        out.append(f"Fixed cost of one kernel call (N = 2): {co['kernel_call_us']:.1f} µs; of one "
                   f"`Simulation.advance` call: {co['advance_call_us']:.0f} µs.")
    return "\n".join(out)


def pyspy(alpha):
    d = _load(f"pyspy_a{alpha}.json")
    if d is None:
        return ""
    out = ["| profile | samples | top functions (inclusive share of the measured function) |",
           "|---|---|---|"]
    for k, v in d.items():
        if "inclusive" not in v:
            continue
        keep = [(n, f) for n, f in v["inclusive"] if not any(
            s in n for s in ("numba/", "llvmlite", "importlib", "frozen", "_clock", "_since"))]
        out.append(f"| {k} | {v['root_samples']} | " + "; ".join(
            f"{n.split(' (')[0]} {f:.0%}" for n, f in keep[1:9]) + " |")
    return "\n".join(out)


def relax_modes(name="relax_modes.json"):
    """The table of ``benchmarks/relax_modes.py`` (and of its predecessor's fire_first.json,
    whose runs have the same layout), summarised again from the raw runs."""
    d = _load(name)
    if d is None:
        return ""
    from relax_modes import summarise  # (this directory is on sys.path, above)
    first = next(iter(d["alpha"].values()))["runs"]
    names = list(first[0])
    seeds = f"{len(first)} seed" + ("s" if len(first) > 1 else "")
    out = [f"From `{name}` ({_prov(d)}), N = {d['N']}, {seeds}: mean (seed-to-seed "
           f"sd) of each variant; for the others, the mean paired shift from `{names[0]}` "
           "(± the half-width of its 95 % confidence interval, paired t over the seeds); **bold**: "
           "a shift outside that interval.",
           "", "| α | quantity | " + " | ".join(f"`{n}`" for n in names) + " |",
           "|---|---|" + "---|" * len(names)]
    for a, r in d["alpha"].items():
        for q, row in summarise(r["runs"]).items():
            cells = []
            for n in names:
                v = row[n]
                one = not np.isfinite(v["sd"])  # (one seed: no spread, no interval)
                c = f"{v['mean']:.4g}" + ("" if one else f" ({v['sd']:.2g})")
                if v.get("n", len(r["runs"])) < len(r["runs"]):
                    c += f" [{v['n']} of {len(r['runs'])} seeds]"
                if "shift" in v:
                    sh = f"{v['shift']:+.3g}" + ("" if one else f" ± {v['shift_ci95']:.2g}")
                    c += f"; **{sh}**" if abs(v["shift"]) > v["shift_ci95"] else f"; {sh}"
                cells.append(c)
            out.append(f"| {a} | {q} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def relax_modes_seeds(name, quantities=("phi_p0_compression", "p_0.66", "Z_0.66", "Q6_0.66")):
    """Per seed, each variant's value of ``quantities`` in a relax_modes-layout file (those of
    the quantities the file has): the seeds behind a mean."""
    d = _load(name)
    if d is None:
        return ""
    out = [f"From `{name}` ({_prov(d)}), N = {d['N']}: per seed, each variant's value.", ""]
    for a, r in d["alpha"].items():
        names = list(r["runs"][0])
        qs = [q for q in quantities if q in r["runs"][0][names[0]]]
        out += ["| α | seed | " + " | ".join(f"`{n}` {q}" for n in names for q in qs) + " |",
                "|---|---|" + "---|" * (len(names) * len(qs))]
        for k, run in enumerate(r["runs"], 1):
            out.append(f"| {a} | {k} | " + " | ".join(f"{run[n][q]:.4g}" for n in names
                                                     for q in qs) + " |")
    return "\n".join(out)


def pause(name="pause_before_kernel.json"):
    d = _load(name)
    if d is None:
        return ""
    every = "every_call_summary" in d  # (since 2026-12-20; before, "pause" was every call)
    out = [f"From `{name}` ({_prov(d)}): N = {d['N']}, α = {d['alpha']}, from "
           f"{d.get('start', 'the bench configuration, phi = 0.66')}, {d['rounds']} rounds of "
           f"{d['states_per_round']} states per variant, alternately.", "",
           "| kernel calls start | relaxation CPU per MD+FIRE step, median (range) | wall per "
           "state, median |" + (" pauses per state |" if every else ""),
           "|---|---|---|" + ("---|" if every else "")]
    ms = f"{d['pause_s'] * 1e3:.0f} ms"
    rows = ((("pause", f"the first long call of an advance after a {ms} sleep (shipped)"),
             ("every_call", f"every long call after a {ms} sleep"))
            if every else (("pause", f"after a {ms} sleep (shipped)"),))
    for k, label in rows + (("no_pause", "straight after the Python work"),):
        r = d[k + "_summary"]
        lo, hi = r["relax_cpu_us_per_step_range"]
        out.append(f"| {label} | {r['relax_cpu_us_per_step_median']:.0f} µs ({lo:.0f}–{hi:.0f}) | "
                   f"{r['wall_s_per_state_median']:.3g} s |"
                   + (f" {r['pauses_per_state_mean']:.1f} |" if every else ""))
    return "\n".join(out)


def vm_levels(name="vm_levels.json", target=30e6):
    """``vm_levels.py``: per job the median CPU time in the rounds where the engine's reference
    steps (N = 4000) ran in their faster and in their slower half (split at the median of
    their time), the ratio of the two, and the correlation with the engine's time; then the
    ratio of its medians in the rounds where the reference ran below ``target`` atom-steps/s
    and in the others."""
    d = _load(name)
    if d is None:
        return ""
    t = {k: np.asarray(v) for k, v in d["cpu_s"].items()}
    name_ref = d.get("reference", "md_N4000")
    ref = t[name_ref]
    slow = ref > np.median(ref)
    below = d["atom_steps"][name_ref] / ref < target
    scale = f", each job's work × {d['scale']:g}" if d.get("scale", 1.0) != 1.0 else ""
    out = [f"From `{name}` ({_prov(d)}): {d['rounds']} rounds, each job once per round{scale}, "
           f"one thread, CPU time; in {below.sum()} rounds `{name_ref}` ran below "
           f"{target / 1e6:g} M atom-steps/s.", "",
           "| job | engine's fast half: median | engine's slow half: median | slow / fast | "
           f"below {target / 1e6:g} M / others | min–max | correlation with `{name_ref}` |",
           "|---|---|---|---|---|---|---|"]
    for k, a in t.items():
        fast_m, slow_m = np.median(a[~slow]), np.median(a[slow])
        rate = d["atom_steps"].get(k)
        unit = (lambda s: f"{rate / s / 1e6:.1f} M atom-steps/s") if rate else (
            lambda s: f"{_ms(s)} ms")
        split = (f"{np.median(a[below]) / np.median(a[~below]):.2f}"
                 if 0 < below.sum() < below.size else "–")
        out.append(f"| `{k}` | {unit(fast_m)} | {unit(slow_m)} | {slow_m / fast_m:.2f} | "
                   f"{split} | {_ms(a.min())}–{_ms(a.max())} ms | "
                   f"{_corr(a, ref)} |")
    return "\n".join(out)


def _ms(s):
    """A time of ``s`` seconds as a number of ms to three significant figures, trailing zeros
    kept and no exponent (at least the units digit: 1234, 52.4, 8.80)."""
    v = s * 1e3
    digits = max(0, 2 - int(np.floor(np.log10(abs(v))))) if v else 2
    return f"{v:.{digits}f}"


def target(names):
    """``target.py``'s files ``names`` (those that exist), pooled: ``target_table``."""
    loaded = [(n, d) for n in names if (d := _load(n)) is not None]
    return target_table(*zip(*loaded)) if loaded else ""


def _corr(a, b):
    """The correlation of ``a`` and ``b`` to two decimals (no -0.00); 'n/a' where either is
    constant."""
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return "n/a"
    return f"{round(np.corrcoef(a, b)[0, 1], 2) + 0.0:.2f}"


def target_table(names, ds):
    """The engine at alpha = 1e-3 and LAMMPS ``gran/hooke`` at alpha = 0 timed in alternation
    (``target.py`` results ``ds`` from the files ``names``): per clock, over the rounds of all
    of them, each code's median rate and range, the median and range of the rounds' own
    ratios engine / LAMMPS, the correlation of the two codes' rates from round to round, and
    how many rounds reached the issue's 30 M and its ratio of six; then LAMMPS's rate in the
    rounds where the engine missed 30 M (wall clock) against the others, and their ratios."""
    d0 = ds[0]
    for key in ("reference", "atom_steps", "N", "phi", "alpha", "target", "target_ratio",
                "engine_repeats"):
        if len({d.get(key, 1) for d in ds}) > 1:  # (engine_repeats: 1 before it existed)
            raise ValueError(f"target_table: the files {names} differ in {key!r}; pool only "
                             "runs of one case")
    ref, steps = d0["reference"], d0["atom_steps"]
    repeats = d0.get("engine_repeats", 1)  # an engine timing covers this many times steps
    rounds = [r for d in ds for r in d["rounds"]]
    p0 = d0["provenance"]
    same = len({tuple(d["provenance"].values()) for d in ds}) == 1  # one commit and engine
    prov = (f"commit {p0.get('git_commit')}, engine sha {p0.get('engine_sha256')}"
            f"{' (dirty)' if p0.get('engine_dirty') else ''}, runs ending {d0['machine']['date']} to "
            f"{ds[-1]['machine']['date']}{_cpu(d0)}"
            if same and len(ds) > 1 else "; ".join(_prov(d) for d in ds))
    out = [f"From {', '.join(f'`{n}`' for n in names)} ({prov}): "
           f"{len(rounds)} rounds, N = {d0['N']}, φ = {d0['phi']}, "
           f"{steps / d0['N']:.0f} steps per timing"
           f"{f' (the engine: {repeats} times over, summed)' if repeats > 1 else ''}"
           ", one thread. Bold: a median of at least "
           f"{d0['target'] / 1e6:.0f} M, or a median ratio of at least "
           f"{d0['target_ratio']:.0f}.", "",
           f"| clock | engine, α = {d0['alpha']} (median, range) | LAMMPS `{ref}`, α = 0 | "
           "ratio engine / LAMMPS, per round | correlation of the two rates | rounds with "
           f"the engine ≥ {d0['target'] / 1e6:.0f} M | rounds with a ratio ≥ "
           f"{d0['target_ratio']:.0f} |", "|---|---|---|---|---|---|---|"]

    def cell(a, fmt, bar=np.inf):
        m = np.median(a)
        mark = "**" if m >= bar else ""
        return f"{mark}{fmt(m)}{mark} ({fmt(a.min())}–{fmt(a.max())})"

    rates = {}
    for clock in ("wall", "cpu"):
        eng = np.array([repeats * steps / r["engine"][clock] for r in rounds])
        lmp = np.array([steps / r[ref][clock] for r in rounds])
        rates[clock] = eng, lmp
        ratio = eng / lmp  # each round's own ratio, not a ratio of the medians
        out.append(f"| {clock} | {cell(eng, _M, d0['target'])} | {cell(lmp, _M)} | "
                   f"{cell(ratio, lambda x: f'{x:.2f}', d0['target_ratio'])} | "
                   f"{_corr(eng, lmp)} | "
                   f"{int(np.sum(eng >= d0['target']))} of {len(rounds)} | "
                   f"{int(np.sum(ratio >= d0['target_ratio']))} of {len(rounds)} |")
    # the rounds in which the engine missed the target: was LAMMPS slow in them too?
    eng, lmp = rates["wall"]
    low = eng < d0["target"]
    if low.any():
        others = f", against {cell(lmp[~low], _M)} in the others" if not low.all() else ""
        out += ["", f"Rounds with the engine below {d0['target'] / 1e6:.0f} M (wall): "
                f"{int(low.sum())} of {len(rounds)}. LAMMPS in them: {cell(lmp[low], _M)}"
                f"{others}; their ratios {cell(eng[low] / lmp[low], lambda x: f'{x:.2f}')}."]
    return "\n".join(out)


def _full1(tag):
    """The JSON of ``protocol_end_to_end.py --full --alpha 0.001 --G 10 --modes
    converged:1e-6:fire``, renamed with ``tag`` after the run."""
    return f"protocol_N4000_a0.001_full_G10_converged:1e-6:fire_{tag}.json"


TARGET_SERIES = {"s21": 5, "s22": 3, "s23": 4, "s24": 6, "s25": 44}  # target.py's series: tag -> number of runs

SECTIONS = {"kernel": kernel,
            "kernel_skin005": lambda: kernel("lammps_compare_1core_skin0.05.json"),
            "checks": checks, "two_cores": two_cores, "scaling": scaling,
            "windows0": lambda: windows("protocol_N4000_a0.0.json"),
            "windows1": lambda: windows("protocol_N4000_a0.001.json"),
            "windows1_G": lambda: windows("protocol_N4000_a0.001_G.json"),
            "estimates0": lambda: protocol_estimates("protocol_N4000_a0.0.json"),
            "estimates1": lambda: protocol_estimates("protocol_N4000_a0.001.json"),
            "estimates1_G": lambda: protocol_estimates("protocol_N4000_a0.001_G.json"),
            "estimates1_fast_G": lambda: protocol_estimates("protocol_N4000_a0.001_fast_G.json"),
            "windows1_fast_G": lambda: windows("protocol_N4000_a0.001_fast_G.json"),
            "estimates1_fast_G2": lambda: protocol_estimates("protocol_N4000_a0.001_fast_G2.json"),
            "estimates1_fast_G3": lambda: protocol_estimates("protocol_N4000_a0.001_fast_G3.json"),
            "estimates1_fast_G4": lambda: protocol_estimates("protocol_N4000_a0.001_fast_G4.json"),
            "estimates1_fast_G5": lambda: protocol_estimates("protocol_N4000_a0.001_fast_G5.json"),
            "estimates1_skin": lambda: protocol_estimates("protocol_N4000_a0.001_skin.json"),
            "windows1_fast_G5": lambda: windows("protocol_N4000_a0.001_fast_G5.json"),
            "estimates1_fast_G6": lambda: protocol_estimates("protocol_N4000_a0.001_fast_G6.json"),
            "windows1_fast_G6": lambda: windows("protocol_N4000_a0.001_fast_G6.json"),
            "estimates1_fast_G7": lambda: protocol_estimates("protocol_N4000_a0.001_fast_G7.json"),
            "windows1_fast_G7": lambda: windows("protocol_N4000_a0.001_fast_G7.json"),
            "estimates1_fast_G8": lambda: protocol_estimates("protocol_N4000_a0.001_fast_G8.json"),
            "windows1_fast_G8": lambda: windows("protocol_N4000_a0.001_fast_G8.json"),
            "estimates1_fast_G9": lambda: protocol_estimates("protocol_N4000_a0.001_fast_G9.json"),
            "windows1_fast_G9": lambda: windows("protocol_N4000_a0.001_fast_G9.json"),
            "kernel_inner": lambda: kernel("lammps_compare_1core_inner.json"),
            "kernel_inner2": lambda: kernel("lammps_compare_1core_inner2.json"),
            "bench_epyc": lambda: bench("bench_epyc.json"),
            "bench_epyc2": lambda: bench("bench_epyc2.json"),
            "scaling_epyc": lambda: scaling("scaling_epyc.json"),
            "scaling_epyc_eq": lambda: scaling("scaling_epyc_eq.json"),
            "scaling_epyc_bound": lambda: scaling("scaling_epyc_bound.json"),
            "throughput_epyc": lambda: throughput("sweep_throughput_epyc.json"),
            "throughput_epyc2": lambda: throughput("sweep_throughput_epyc2.json"),
            "throughput_epyc_N1024": lambda: throughput("sweep_throughput_epyc_N1024.json"),
            "kernel_epyc": lambda: kernel("lammps_compare_1core_epyc.json"),
            "kernel_epyc2": lambda: kernel("lammps_compare_1core_epyc2.json"),
            "kernel_epyc3": lambda: kernel("lammps_compare_1core_epyc3.json"),
            "kernel_epyc_eq": lambda: kernel("lammps_compare_1core_epyc_eq.json"),
            "kernel_epyc_eq2": lambda: kernel("lammps_compare_1core_epyc_eq2.json"),
            "kernel_epyc_eq3": lambda: kernel("lammps_compare_1core_epyc_eq3.json"),
            "bench_epyc_eq": lambda: bench("bench_epyc_eq.json"),
            "bench_epyc_eq2": lambda: bench("bench_epyc_eq2.json"),
            "bench_epyc_flat": lambda: bench("bench_epyc_flat.json"),
            "kernel_epyc_flat": lambda: kernel("lammps_compare_1core_epyc_flat.json"),
            "bench_epyc_seg": lambda: bench("bench_epyc_seg.json"),
            "bench_epyc_bound": lambda: bench("bench_epyc_bound.json"),
            "bench_epyc_bound2": lambda: bench("bench_epyc_bound2.json"),
            "bench_epyc_bound3": lambda: bench("bench_epyc_bound3.json"),
            "bench_epyc_bound4": lambda: bench("bench_epyc_bound4.json"),
            "bench_epyc_bound5": lambda: bench("bench_epyc_bound5.json"),
            "kernel_epyc_bound": lambda: kernel("lammps_compare_1core_epyc_bound.json"),
            "bench_s13": lambda: bench("bench_s13_1.json"),
            "bench_s13_2": lambda: bench("bench_s13_2.json"),
            "kernel_s13": lambda: kernel("lammps_compare_1core_s13.json"),
            "bench_configuration": bench_configuration,
            "bench_configuration_s14": lambda: bench_configuration("bench_configuration_s14.json"),
            "bench_configuration_s18": lambda: bench_configuration("bench_configuration_s18.json"),
            "bench_configuration_s20": lambda: bench_configuration("bench_configuration_s20.json"),
            "ab_flat": lambda: ab_engine("ab_engine_flat.json"),
            "ab_flat2": lambda: ab_engine("ab_engine_flat2.json"),
            "ab_seg": lambda: ab_engine("ab_engine_seg.json"),
            "ab_seg2": lambda: ab_engine("ab_engine_seg2.json"),
            "ab_bound": lambda: ab_engine("ab_engine_bound.json"),
            "ab_bound2": lambda: ab_engine("ab_engine_bound2.json"),
            "ab_review": lambda: ab_engine("ab_engine_review.json"),
            "ab_dot2": lambda: ab_engine("ab_engine_dot2.json"),
            "ab_dot2b": lambda: ab_engine("ab_engine_dot2b.json"),
            "ab_dot2c": lambda: ab_engine("ab_engine_dot2c.json"),
            "ab_contact": lambda: ab_engine("ab_engine_contact.json"),
            "ab_contact2": lambda: ab_engine("ab_engine_contact2.json"),
            "ab_padded": lambda: ab_engine("ab_engine_padded.json"),
            "ab_padded_fire": lambda: ab_engine("ab_engine_padded_fire.json"),
            "ab_split": lambda: ab_engine("ab_engine_split.json"),
            "ab_split2": lambda: ab_engine("ab_engine_split2.json"),
            "bench_s13_3": lambda: bench("bench_s13_3.json"),
            "bench_s13_4": lambda: bench("bench_s13_4.json"),
            "kernel_s13b": lambda: kernel("lammps_compare_1core_s13b.json"),
            "bench_s14_2": lambda: bench("bench_s14_2.json"),
            "bench_s14_3": lambda: bench("bench_s14_3.json"),
            "bench_s14_4": lambda: bench("bench_s14_4.json"),
            "bench_s14_5": lambda: bench("bench_s14_5.json"),
            "bench_s14_6": lambda: bench("bench_s14_6.json"),
            "kernel_s14": lambda: kernel("lammps_compare_1core_s14.json"),
            "kernel_s14b": lambda: kernel("lammps_compare_1core_s14b.json"),
            "kernel_s14c": lambda: kernel("lammps_compare_1core_s14c.json"),
            "bench_s14_7": lambda: bench("bench_s14_7.json"),
            "kernel_s14d": lambda: kernel("lammps_compare_1core_s14d.json"),
            **{f"bench_s15_{k}": (lambda k=k: bench(f"bench_s15_{k}.json")) for k in range(1, 13)},
            "kernel_s15": lambda: kernel("lammps_compare_1core_s15.json"),
            "kernel_s15b": lambda: kernel("lammps_compare_1core_s15b.json"),
            "kernel_s15c": lambda: kernel("lammps_compare_1core_s15c.json"),
            "kernel_s15d": lambda: kernel("lammps_compare_1core_s15d.json"),
            "series_s16": lambda: series("s16"),
            **{f"kernel_s16_{k}": (lambda k=k: kernel(f"lammps_compare_1core_s16_{k}.json"))
               for k in (1, 4, 8)},
            "series_s17": lambda: series("s17"),
            "vm_levels": vm_levels,
            "series_s21": lambda: series("s21"),
            "series_s22": lambda: series("s22"),
            "series_s23": lambda: series("s23"),
            "series_s24": lambda: series("s24"),
            "series_s25": lambda: series("s25"),
            **{f"kernel_{tag}_{k}": (lambda f=f"lammps_compare_1core_{tag}_{k}.json": kernel(f))
               for tag, ks in (("s21", (1, 2)), ("s24", (1, 2)), ("s25", range(3, 40, 6)))
               for k in ks},
            # target.py's runs: target_<tag>_<k> one run, target_<tag> a series' runs pooled
            **{f"target_{tag}_{k}": (lambda f=f"target_{tag}_{k}.json": target([f]))
               for tag, n in TARGET_SERIES.items() for k in range(1, n + 1)},
            **{f"target_{tag}": (lambda tag=tag, n=n: target(
                [f"target_{tag}_{k}.json" for k in range(1, n + 1)]))
               for tag, n in TARGET_SERIES.items()},
            "vm_levels_2": lambda: vm_levels("vm_levels_2.json"),
            "vm_levels_s18": lambda: vm_levels("vm_levels_s18.json"),
            "vm_levels_s26": lambda: vm_levels("vm_levels_s26.json"),
            **{f"kernel_s17_{k}": (lambda k=k: kernel(f"lammps_compare_1core_s17_{k}.json"))
               for k in (1, 4, 8)},
            "series_s18": lambda: series("s18"),
            **{f"kernel_s18_{k}": (lambda k=k: kernel(f"lammps_compare_1core_s18_{k}.json"))
               for k in (1, 4, 8)},
            "series_s20": lambda: series("s20"),
            **{f"kernel_s20_{k}": (lambda k=k: kernel(f"lammps_compare_1core_s20_{k}.json"))
               for k in (1, 2)},
            "ab_recut": lambda: ab_engine("ab_engine_recut.json"),
            "throughput_s14": lambda: throughput("sweep_throughput_s14.json"),
            "throughput_s14b": lambda: throughput("sweep_throughput_s14b.json"),
            "estimates_quick0": lambda: protocol_estimates("protocol_N500_a0.0.json"),
            "estimates_quick1": lambda: protocol_estimates("protocol_N500_a0.001.json"),
            "equivalent_quick0": lambda: protocol_estimates("protocol_N500_a0.0_equiv.json"),
            "equivalent_quick1": lambda: protocol_estimates("protocol_N500_a0.001_equiv.json"),
            "equivalent_N4000_1": lambda: protocol_estimates("protocol_N4000_a0.001_equiv.json"),
            "fire_first": lambda: relax_modes("fire_first.json"),
            "relax_modes": lambda: relax_modes("relax_modes_a0.0.json"),
            "relax_modes1": lambda: relax_modes("relax_modes_a0.001.json"),
            "relax_modes_seed": lambda: relax_modes("relax_modes_seed_a0.0.json"),
            "relax_modes_N1024": lambda: relax_modes("relax_modes_N1024_a0.0.json"),
            "relax_modes_tmax0": lambda: relax_modes("relax_modes_tmax_N4000_a0.0.json"),
            "relax_modes_tmax1": lambda: relax_modes("relax_modes_tmax_N4000_a0.001.json"),
            "relax_modes_TR0": lambda: relax_modes("relax_modes_TR_a0.0.json"),
            "relax_modes_TR1": lambda: relax_modes("relax_modes_TR_a0.001.json"),
            "tr_switch0": lambda: relax_modes("tr_switch_a0.0.json"),
            "tr_switch3000": lambda: relax_modes("tr_switch3000_a0.0.json"),
            "tr_switch3000_seeds": lambda: relax_modes_seeds("tr_switch3000_a0.0.json"),
            "relax_modes_TR_N1024": lambda: relax_modes("relax_modes_TR_N1024_a0.0.json"),
            "tr_switch3000_N1024": lambda: relax_modes("tr_switch3000_N1024_a0.0.json"),
            "tr_switch3000_N1024_seeds": lambda: relax_modes_seeds("tr_switch3000_N1024_a0.0.json"),
            "full": full_runs, "agreement": full_agreement,
            "full_ranges_epyc": lambda: full_ranges(_full1("8eeb0a9_epyc")),
            "full_ranges_epyc2": lambda: full_ranges(_full1("epyc2")),
            "full_ranges_epyc3": lambda: full_ranges(_full1("epyc3")),
            "full_ranges_epyc4": lambda: full_ranges(_full1("epyc4")),
            "full_ranges_flat_epyc": lambda: full_ranges(_full1("flat_epyc")),
            "full_ranges_ref76bcc58_epyc": lambda: full_ranges(_full1("ref76bcc58_epyc")),
            "full_ranges_bound_epyc": lambda: full_ranges(_full1("bound_epyc")),
            "full_ranges_ref119213f_epyc": lambda: full_ranges(_full1("ref119213f_epyc")),
            "full_ranges_dot2_epyc": lambda: full_ranges(_full1("dot2_epyc")),
            "full_ranges_ref85bf8ff_epyc": lambda: full_ranges(_full1("ref85bf8ff_epyc")),
            "full_ranges_dot2b_epyc": lambda: full_ranges(_full1("dot2b_epyc")),
            "same_dot2": lambda: full_same(_full1("dot2_epyc"), _full1("dot2b_epyc")),
            "same_dot2_ref": lambda: full_same(_full1("dot2b_epyc"), _full1("ref85bf8ff_epyc")),
            "full_ranges_pause1_epyc": lambda: full_ranges(_full1("pause1_epyc")),
            "same_pause1": lambda: full_same(_full1("dot2b_epyc"), _full1("pause1_epyc")),
            "full_ranges_padded_epyc": lambda: full_ranges(_full1("padded_epyc")),
            "same_padded": lambda: full_same(_full1("pause1_epyc"), _full1("padded_epyc")),
            "full_ranges_paddedfire_epyc": lambda: full_ranges(_full1("paddedfire_epyc")),
            "same_paddedfire": lambda: full_same(_full1("padded_epyc"), _full1("paddedfire_epyc")),
            "full_ranges_bound2_epyc": lambda: full_ranges(_full1("bound2_epyc")),
            "equivalent0": lambda: equivalent(0.0), "equivalent1": lambda: equivalent(0.001),
            "residual1": residual,
            "throughput": throughput, "profile": profile, "pause": pause,
            "G_solve": G_solve,
            "pause_gas": lambda: pause("pause_before_kernel_gas.json"),
            "pause_s14": lambda: pause("pause_before_kernel_s14.json"),
            "pause_gas_s14": lambda: pause("pause_before_kernel_gas_s14.json"),
            "profile_before": lambda: profile("profile_N4000_before.json"),
            "profile_ab74467": lambda: profile("profile_N4000_ab74467.json"),
            "pyspy0": lambda: pyspy(0.0), "pyspy1": lambda: pyspy(0.001)}


def main(argv=None):
    names = (argv if argv is not None else sys.argv[1:]) or list(SECTIONS)
    for n in names:
        text = SECTIONS[n]()
        if text:
            print(f"<!-- {n} -->\n{text}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
