"""The seed's figures from a results directory: ``jamsweep figures [--results DIR] [--out DIR]``.

Every figure is written as ``<name>.png`` and ``<name>.pdf`` beside the tidy data it is drawn
from, ``<name>.csv`` (one row per plotted point, seed means with standard errors; the
``plotted`` column says which rows are drawn), and, where there is more to say (fitted lines,
EMT coefficients, axis limits, notes), ``<name>.json``.  Side tables are
``<name>.<part>.csv`` (the pentagons at phi_{p=0}, an inset's data, a theory line).
``phi_p0.csv`` holds phi_{p=0} of every run and branch.

=========================  ======================================================================
file                       content (seed figure)
=========================  ======================================================================
fig1a_p_phi                p(phi), cohesive main panel, repulsive inset (Fig. 1a)
fig1b_G_phi                G(phi), cohesive main panel, repulsive inset (Fig. 1b)
fig1c_G_sqrtp              G against p^{1/2} for p >= 0 with the fitted G ∝ p^{1/2} line (Fig. 1c)
fig2_force_law             f(r) with regimes (i)-(iii) shaded, alpha = 0.1 for visibility (Fig. 2)
fig3a_p_dZ                 p against Z - Z_iso, p_c(Z), EMT-stable region; inset D(omega) (Fig. 3a)
fig3b_G_dZ                 G against Z - Z_iso with G_0(Z) (Fig. 3b)
fig3c_collapse             (G - G0)/G0 against (p_c - p)/p_c, sqrt(x), coloured by phi (Fig. 3c)
figS1_p_phi_zoom           low-|p| zoom of p(phi) for cohesive packings (Fig. S1)
figS2_G_p                  G(p) for cohesive packings, p < 0 shaded (Fig. S2)
figS3_dZ_phi               Z - Z_iso against phi, cohesive main panel, repulsive inset (Fig. S3)
figS4_gr                   g(r) of cohesive packings with the regimes shaded (Fig. S4)
figS5_psi_p                Psi against p for cohesive packings (Fig. S5)
figS6_vdos_repulsive       D(omega) of M and M_un, repulsive (Fig. S6)
figS7_vdos_cohesive        D(omega) of M and M_un, cohesive (Fig. S7)
figS8_area_S               area S against p^{1/2} (Fig. S8): bin-free S_modes, binned S as crosses
figS9_pressure_collapse    EMT collapse of pressure-protocol runs, all alpha (Fig. S9)
=========================  ======================================================================

The inset D(omega) of M and M_un (cohesive, the vDOS state nearest phi = 0.60 on compression)
is drawn in Fig. 3(a), where the seed's caption puts it (issue 7 lists it under 3(c)).
Output goes to ``--out`` (default ``<results>/figures``); files are written atomically.

Conventions: units E = k/l_c for stress, tau = sqrt(m/k) for time, l_c for length; Z_iso = 6.
Open symbols are compression and closed symbols decompression everywhere (the seed's Fig. 3
caption states the opposite of its Fig. 1; one convention is kept here). Black pentagons
mark phi_{p=0} (seed mean, error bar = standard error over seeds). "Cohesive" is alpha > 0,
"repulsive" alpha = 0. For the phi protocol each alpha is shown at one system size: ``--N``
or else the largest N stored for that alpha. A granular gas (no contact network) counts as
p = 0, its kinetic pressure aside, as phi_{p=0} takes it (``p_static`` in the CSVs; the raw
p beside it): in the zero-pressure test and on the p axes of Figs. 1(a), 1(c), S1, S2 and S5
(until 2026-12-22 they drew the raw p). Zero-pressure states (|p| < p_tol) are left out of
Fig. 1(a) as in the seed (kept in its CSV, ``plotted`` = False). G < 0 at a few states near
rearrangements is the exact linear-response modulus there (``engine.elasticity``).
Curves of unjammed states (Z = 0: no contact network) are left out of the Z - Z_iso and
vDOS-area plots.

EMT (Fig. 3, S9): Pi0 and E0 are fitted on the repulsive compression states with
0 < Z - Z_iso < 1, E0 on those with G >= 0 (``workflow.analysis.figures_data.emt_fit``);
p_c(Z) = Pi0 (Z - Z_iso)^2 and G_0(Z) = E0 (Z - Z_iso). The collapse quality is the RMS
deviation of the seed-mean points from sqrt(x) over 0 <= x <= 1, i.e. 0 <= p <= p_c
(``workflow.analysis.emt.collapse_quality``), also given over the individual states, and over
the seed means with any x >= 0, which adds the states under tension (p < 0, x > 1; near
isostaticity their x and y grow without bound, which is why they are not in the first number);
all are printed and saved in ``fig3c_collapse.json``.

A figure whose data are not in the results (no cohesive runs, no vDOS or g(r) blocks, no
pressure-protocol runs, too few states for the EMT fit, ...) is skipped with a one-line
reason. Exit code 0 when at least one figure was drawn, 1 when none was (e.g. an empty
results directory), 2 for bad options.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import traceback
from functools import cached_property

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from . import counted
from .analysis import emt
from .analysis import figures_data as fd

Z_ISO = fd.Z_ISO
FORCE_LAW_ALPHA = 0.1
"""alpha of the force-law schematic: exaggerated so the three regimes are visible."""

U_P, U_G = r"[$E$]", r"[$E$]"
LABEL = {
    "phi": r"$\phi$",
    "p": r"$p$ " + U_P,
    "G": r"$G$ " + U_G,
    "sqrtp": r"$p^{1/2}$ [$E^{1/2}$]",
    "dZ": r"$Z - Z_{\rm iso}$",
    "x": r"$(p_{\rm c} - p)/p_{\rm c}$",
    "y": r"$(G - G_0)/G_0$",
    "psi": r"$\Psi$",
    "r": r"$r$ [$\ell_{\rm c}$]",
    "f": r"$f(r)$ [$k\ell_{\rm c}$]",
    "omega": r"$\omega$ [$\tau^{-1}$]",
    "D": r"$D(\omega)$ [$\tau$]",
    "S": r"$S$ [$\tau$]",
    "gr": r"$g(r)$",
}
COLOURS = {0.0: "#1f77b4", 1e-4: "#2ca02c", 1e-3: "#d62728"}
EXTRA_COLOURS = ("#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
MARKERS = {0.0: "o", 1e-4: "^", 1e-3: "s"}
EXTRA_MARKERS = ("D", "v", "<", ">", "h")


MAX_SYMBOLS = 120
"""Largest number of symbols drawn per curve; denser curves get a line and every k-th symbol."""


class Skip(Exception):
    """The figure cannot be drawn from the stored results (the message says why)."""


# --- styles --------------------------------------------------------------------------------------

def _lookup(table, extra, alpha):
    for a, v in table.items():
        if math.isclose(a, alpha, rel_tol=1e-9, abs_tol=1e-15):
            return v
    return extra[int(abs(hash(round(alpha, 12)))) % len(extra)]


def colour(alpha):
    return _lookup(COLOURS, EXTRA_COLOURS, alpha)


def marker(alpha):
    return _lookup(MARKERS, EXTRA_MARKERS, alpha)


def alpha_label(alpha, N=None):
    if alpha == 0:
        a = r"$\alpha = 0$"
    else:
        e = math.floor(math.log10(alpha))
        m = alpha / 10**e
        a = (rf"$\alpha = 10^{{{e}}}$" if math.isclose(m, 1.0)
             else rf"$\alpha = {m:g}\times 10^{{{e}}}$")
    return a if N is None else f"{a}, $N = {N}$"


def _err(e):
    """Error-bar array with NaN (fewer than two seeds) drawn as no bar; None if no bar at all."""
    if e is None:
        return None
    e = np.asarray(e, float)
    if not np.any(np.isfinite(e) & (e > 0)):
        return None
    return np.where(np.isfinite(e), e, 0.0)


def points(ax, x, y, *, alpha, branch, xerr=None, yerr=None, label=None, ms=4.5, c=None,
           mk=None):
    """Seed means with error bars: open symbols compression, closed decompression."""
    c = colour(alpha) if c is None else c
    mk = marker(alpha) if mk is None else mk
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size == 0:
        return
    # Dense curves (the seed's dphi = 1e-4 gives thousands of states): every state on a thin
    # line, a symbol and error bar on every k-th, so that the symbols stay readable.
    k = max(1, int(math.ceil(x.size / MAX_SYMBOLS)))
    line = {"ls": "-", "lw": 0.5, "markevery": k, "errorevery": k} if k > 1 else {"ls": "none"}
    ax.errorbar(x, y, xerr=_err(xerr), yerr=_err(yerr), fmt=mk, color=c, mec=c,
                mfc=c if branch == "decompression" else "white", ms=ms, mew=0.9, elinewidth=0.7,
                capsize=1.5, label=label, zorder=3, **line)


def pentagons(ax, x, y, xerr=None, label=r"$\phi_{p=0}$"):
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return
    ax.errorbar(x[ok], y[ok], xerr=_err(None if xerr is None else np.asarray(xerr)[ok]), fmt="p",
                color="black", ms=8, mfc="black", ecolor="black", elinewidth=0.8, capsize=2,
                label=label, zorder=5)


def _label(key, branch):
    """Legend label of a group: once per group (on its compression points)."""
    return alpha_label(*key) if branch == "compression" else None


def legend(ax, loc="best", branches=True, **kw):
    """The legend, with proxies saying open = compression, closed = decompression."""
    if branches:
        ax.plot([], [], "o", color="0.35", mfc="white", ls="none", label="compression (open)")
        ax.plot([], [], "o", color="0.35", ls="none", label="decompression (closed)")
    ax.legend(fontsize=6, frameon=False, loc=loc, **kw)


def new_figure(w=5.0, h=3.9):
    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


# --- the context: runs, groups and the frames shared by several figures --------------------------

class Context:
    """Runs of a results directory, grouped, with the tidy frames the figures share."""

    def __init__(self, runs, out, N=None, notes=None):
        self.runs = runs
        self.out = out
        self.notes = [] if notes is None else notes
        self.phi_groups = fd.group_runs(runs, "phi")
        self.pressure_groups = fd.group_runs(runs, "pressure")
        self.phi_main = fd.main_groups(self.phi_groups, N)
        self.pressure_main = fd.main_groups(self.pressure_groups)
        for protocol, groups, main in (("phi", self.phi_groups, self.phi_main),
                                       ("pressure", self.pressure_groups, self.pressure_main)):
            for (alpha, n), rs in groups.items():
                if (alpha, n) not in main:  # (a new user missed their smaller runs)
                    how = ("the largest unless --N is given (--N picks it)" if protocol == "phi"
                           else "the largest (--N applies to the phi protocol only)")
                    self.notes.append(
                        f"{protocol} protocol alpha = {alpha:g}, N = {n}: "
                        f"{counted(len(rs), 'run')} not drawn: the figures draw one N per "
                        f"alpha, {how}")
        self.mixed = []  # one line per group whose runs differ in more than the seed
        for groups in (self.phi_main, self.pressure_main):
            for (alpha, n), rs in groups.items():
                mixed = fd.mixed_parameters(rs)
                if mixed:
                    sweeps = sorted({r.sweep for r in rs})
                    self.mixed.append(
                        (f"alpha = {alpha:g}, N = {n}: the {len(rs)} runs "
                         f"({counted(len(sweeps), 'sweep')}: {', '.join(sweeps)}) differ in "
                         f"{', '.join(mixed)}", len(sweeps) > 1))

    # groups ----------------------------------------------------------------------------------
    def phi_keys(self, which="all"):
        keys = list(self.phi_main)
        if which == "cohesive":
            return [k for k in keys if k[0] > 0]
        if which == "repulsive":
            return [k for k in keys if k[0] == 0]
        return keys

    def need_phi(self, which="all"):
        keys = self.phi_keys(which)
        if not keys:
            what = {"all": "", "cohesive": "cohesive (alpha > 0) ",
                    "repulsive": "repulsive (alpha = 0) "}[which]
            raise Skip(f"no {what}phi-protocol runs")
        return keys

    def sub(self, keys):
        return {k: self.phi_main[k] for k in keys}

    def p_tol(self, key, groups=None):
        groups = self.phi_main if groups is None else groups
        return max(r.p_tol for r in groups[key])

    def p_tols(self, frame):
        """p_tol of each row of ``frame`` (its alpha and N), as an array."""
        return np.array([self.p_tol((a, n)) for a, n in zip(frame["alpha"], frame["N"])])

    # frames ----------------------------------------------------------------------------------
    @cached_property
    def hyst(self):
        return fd.hysteresis_frame(self.phi_main, ["p", "G", "Z", "dZ", "psi", "p_static"])

    @cached_property
    def phi_p0_runs(self):
        return fd.phi_p0_runs(self.phi_main)

    @cached_property
    def phi_p0(self):
        return fd.phi_p0_summary(self.phi_p0_runs)

    @cached_property
    def fit(self):
        """The EMT fit (dict), from phi-protocol repulsive runs, else pressure-protocol ones."""
        sources = [("phi", self.phi_main), ("pressure", self.pressure_main)]
        tried = []
        for name, groups in sources:
            rep = [r for (a, _), rs in groups.items() if a == 0 for r in rs]
            if not rep:
                continue
            try:
                fit = fd.emt_fit(rep)
            except ValueError as exc:
                tried.append(f"{name} protocol: {exc}")
                continue
            fit["source"] = f"{name}-protocol repulsive compression states"
            return fit
        if tried:
            raise Skip("EMT fit impossible: " + "; ".join(tried))
        raise Skip("no repulsive (alpha = 0) runs to fit the EMT coefficients Pi0, E0 on")

    @cached_property
    def hyst_emt(self):
        f = self.fit
        return fd.hysteresis_frame(self.phi_main, ["p", "G", "Z", "dZ", "x", "y"], f["Pi0"], f["E0"])

    @cached_property
    def vdos(self):
        return fd.vdos_frame(self.phi_main)

    # output ----------------------------------------------------------------------------------
    def save(self, name, fig, data, meta=None, parts=None):
        """Write name.png, name.pdf, name.csv (+ name.json, name.<part>.csv); return paths."""
        paths = []
        os.makedirs(self.out, exist_ok=True)
        for ext in ("png", "pdf"):
            paths.append(_atomic(os.path.join(self.out, f"{name}.{ext}"),
                                 lambda f, ext=ext: fig.savefig(f, format=ext, dpi=200,
                                                                bbox_inches="tight")))
        paths.append(_write_csv(os.path.join(self.out, f"{name}.csv"), data))
        for part, frame in (parts or {}).items():
            paths.append(_write_csv(os.path.join(self.out, f"{name}.{part}.csv"), frame))
        if meta is not None:
            paths.append(_atomic(os.path.join(self.out, f"{name}.json"),
                                 lambda f: f.write(json.dumps(_jsonable(meta), indent=2).encode())))
        return paths


def _atomic(path, write):
    d = os.path.dirname(path) or "."
    fd_, tmp = tempfile.mkstemp(prefix=".tmp-", dir=d)
    try:
        with os.fdopen(fd_, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def _write_csv(path, frame):
    return _atomic(path, lambda f: f.write(frame.to_csv(index=False).encode()))


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _sel(frame, key, branch=None):
    t = frame[(frame["alpha"] == key[0]) & (frame["N"] == key[1])]
    return t if branch is None else t[t["branch"] == branch]


def _group_points(ax, frame, keys, x, y, ms=4.5):
    """Each (alpha, N) group's rows with ``plotted`` true, y against x, a branch at a time.
    x and y name a column, or a seed mean and its error bar where the frame has the pair
    ``<name>_mean``, ``<name>_sem``."""
    def column(t, name):
        if f"{name}_mean" in t:
            return t[f"{name}_mean"], t[f"{name}_sem"]
        return t[name], None

    for key in keys:
        for branch in fd.BRANCHES:
            t = _sel(frame, key, branch)
            t = t[t["plotted"]]
            (xv, xe), (yv, ye) = column(t, x), column(t, y)
            points(ax, xv, yv, xerr=xe, yerr=ye, alpha=key[0], branch=branch, ms=ms,
                   label=_label(key, branch))


def _hysteresis_panel(ax, frame, keys, var, ms=4.5):
    _group_points(ax, frame, keys, "phi", var, ms=ms)


def _main_and_inset(ctx, var):
    """Keys of the main panel (cohesive, or repulsive if there are none) and of the inset."""
    coh, rep = ctx.phi_keys("cohesive"), ctx.phi_keys("repulsive")
    if not coh and not rep:
        raise Skip("no phi-protocol runs")
    return (coh, rep) if coh else (rep, [])


def _pentagon_table(ctx, keys, frame, column, panel):
    """phi_{p=0} seed means of the groups, with the y at which each pentagon is drawn."""
    rows = []
    for key in keys:
        s = _sel(ctx.phi_p0, key)
        for row in s.itertuples():
            if column is None:
                y = 0.0
            else:
                y = fd.interpolate_on_curve(frame, key[0], key[1], row.branch, f"{column}_mean",
                                            row.phi_p0_mean)
            rows.append(dict(alpha=row.alpha, N=row.N, branch=row.branch,
                             phi_p0_mean=row.phi_p0_mean, phi_p0_sem=row.phi_p0_sem, n=row.n,
                             y=y, panel=panel))
    return pd.DataFrame(rows, columns=["alpha", "N", "branch", "phi_p0_mean", "phi_p0_sem", "n",
                                       "y", "panel"])


def _draw_pentagons(ax, table, panel):
    t = table[table["panel"] == panel]
    pentagons(ax, t["phi_p0_mean"], t["y"], xerr=t["phi_p0_sem"])


def _inset(ax, bounds=(0.2, 0.56, 0.38, 0.36)):
    ins = ax.inset_axes(list(bounds))
    ins.tick_params(which="both", labelsize=5)
    return ins


def _hysteresis_figure(ctx, name, var, ylabel, *, omit_zero_pressure, pentagon_column):
    main, inset = _main_and_inset(ctx, var)
    keys = main + inset
    # p is drawn as p_static, a granular gas's kinetic pressure counted as 0 (module docstring)
    shown = "p_static" if var == "p" else var
    cols = ["alpha", "N", "branch", "phi", "n_runs", f"{var}_mean", f"{var}_sem", f"{var}_n"]
    if var != "p":
        cols += ["p_mean"]
    cols += ["p_static_mean", "p_static_sem"]
    data = ctx.hyst[ctx.hyst.set_index(["alpha", "N"]).index.isin(keys)][cols].copy()
    data["panel"] = np.where(data["alpha"] > 0, "main", "inset") if inset else "main"
    # zero pressure as phi_p0 has it: |p| < p_tol, a granular gas's kinetic p counted as 0
    # (until 2026-12-21 the raw p: gas states with kinetic p above p_tol were drawn)
    data["zero_pressure"] = np.abs(data["p_static_mean"].to_numpy(float)) < ctx.p_tols(data)
    data["plotted"] = np.isfinite(data[f"{shown}_mean"].to_numpy(float))
    if omit_zero_pressure:
        data["plotted"] &= ~data["zero_pressure"]
    if not data["plotted"].any():
        raise Skip(f"no finite {var} in the runs")
    fig = new_figure()
    ax = fig.add_subplot()
    _hysteresis_panel(ax, data, main, shown)
    pent = _pentagon_table(ctx, main, data, pentagon_column, "main")
    if inset:
        pent = pd.concat([pent, _pentagon_table(ctx, inset, data, pentagon_column, "inset")],
                         ignore_index=True)
    _draw_pentagons(ax, pent, "main")
    ax.set_xlabel(LABEL["phi"])
    ax.set_ylabel(ylabel)
    legend(ax, loc="center left", bbox_to_anchor=(0.0, 0.3))
    if inset:
        ins = _inset(ax)
        _hysteresis_panel(ins, data, inset, shown, ms=2.5)
        _draw_pentagons(ins, pent, "inset")
        ins.set_xlabel(LABEL["phi"], fontsize=7)
        ins.set_ylabel(ylabel, fontsize=7)
        ins.set_title("repulsive", fontsize=7)
    meta = {"main_panel": [dict(alpha=a, N=n) for a, n in main],
            "inset": [dict(alpha=a, N=n) for a, n in inset],
            "zero_pressure_omitted": bool(omit_zero_pressure),
            "p_tol": {f"{a:g}": ctx.p_tol((a, n)) for a, n in keys}}
    return ctx.save(name, fig, data, meta, parts={"pentagons": pent})


# --- Fig. 1 ----------------------------------------------------------------------------------------

def fig1a(ctx):
    return _hysteresis_figure(ctx, "fig1a_p_phi", "p", LABEL["p"], omit_zero_pressure=True,
                              pentagon_column=None)


def fig1b(ctx):
    return _hysteresis_figure(ctx, "fig1b_G_phi", "G", LABEL["G"], omit_zero_pressure=False,
                              pentagon_column="G")


def fig1c(ctx):
    keys = ctx.need_phi()
    data = ctx.hyst[ctx.hyst.set_index(["alpha", "N"]).index.isin(keys)][
        ["alpha", "N", "branch", "phi", "n_runs", "p_mean", "p_sem", "G_mean", "G_sem", "G_n",
         "p_static_mean"]].copy()
    tol = ctx.p_tols(data)
    # p_static, as in Fig. 1a and phi_p0: a granular gas's kinetic pressure counted as 0, so
    # that its G = 0 is drawn at p = 0 (until 2026-12-22 at the raw p's square root)
    p = data["p_static_mean"].to_numpy(float)
    data["zero_pressure"] = np.abs(p) < tol
    data["sqrt_p"] = np.where(p > -tol, np.sqrt(np.clip(p, 0.0, None)), np.nan)
    data["plotted"] = np.isfinite(data["sqrt_p"]) & np.isfinite(data["G_mean"].to_numpy(float))
    if not data["plotted"].any():
        raise Skip("no state with p >= 0 and a measured G")
    fig = new_figure()
    ax = fig.add_subplot()
    _group_points(ax, data, keys, "sqrt_p", "G")
    meta = {"line": "G = c p^(1/2), least squares through the origin on the repulsive seed-mean "
                    "points with p >= p_tol (both branches) and G >= 0 (as the EMT fit leaves "
                    "out packings unstable to shear)"}
    rep = data[(data["alpha"] == 0) & data["plotted"] & ~data["zero_pressure"]]
    meta["n_G_negative"] = int((rep["G_mean"].to_numpy(float) < 0).sum())
    rep = rep[rep["G_mean"].to_numpy(float) >= 0]
    line = pd.DataFrame(columns=["sqrt_p", "G"])
    if len(rep) >= 2:
        x, y = rep["sqrt_p"].to_numpy(float), rep["G_mean"].to_numpy(float)
        c = float(np.dot(x, y) / np.dot(x, x))
        xs = np.linspace(0.0, float(np.nanmax(data.loc[data["plotted"], "sqrt_p"])) * 1.05, 50)
        line = pd.DataFrame({"sqrt_p": xs, "G": c * xs})
        ax.plot(xs, c * xs, "k-", lw=1, label=rf"$G \propto p^{{1/2}}$ ($c = {c:.3g}$)", zorder=2)
        meta.update(slope=c, n=int(len(rep)))
    else:
        meta.update(slope=None, n=int(len(rep)), note="fewer than 2 repulsive states with p > 0")
    ax.set_xlabel(LABEL["sqrtp"])
    ax.set_ylabel(LABEL["G"])
    ax.set_xlim(left=0)
    legend(ax)
    return ctx.save("fig1c_G_sqrtp", fig, data, meta, parts={"line": line})


# --- Fig. 2 ----------------------------------------------------------------------------------------

REGIME_COLOURS = {"i": "#fdd0a2", "ii": "#c7e9c0", "iii": "#c6dbef"}
REGIME_NAMES = {"i": "(i) repulsive", "ii": "(ii) stabilising\nattractive",
                "iii": "(iii) locally\ndestabilising"}


def shade_regimes(ax, r_rep, r_stab, r_cut, xlim, labels="long", fontsize=7):
    """Shade the force-law regimes (i) r < r_rep, (ii) r_rep..r_stab, (iii) r_stab..r_cut.

    Shades and labels the visible part of each (``xlim``), and sets ``xlim``. ``labels``:
    "long" (names in the axes), "short" ("(i)" ... in the axes, names in the legend) or None.
    """
    x0, x1 = xlim
    spans = (("i", x0, r_rep), ("ii", r_rep, r_stab), ("iii", r_stab, r_cut))
    for key, a, b in spans:
        a, b = max(a, x0), min(b, x1)
        if b <= a:
            continue
        ax.axvspan(a, b, color=REGIME_COLOURS[key], alpha=0.7, lw=0, zorder=0,
                   label=REGIME_NAMES[key].replace("\n", " ") if labels == "short" else None)
        if labels:
            text = REGIME_NAMES[key] if labels == "long" else f"({key})"
            ax.text(0.5 * (a + b), 0.97, text, transform=ax.get_xaxis_transform(),
                    ha="center", va="top", fontsize=fontsize, clip_on=True)
    ax.set_xlim(x0, x1)


def fig2(ctx):
    a = FORCE_LAW_ALPHA
    data = fd.force_law_frame(a)
    fig = new_figure(4.6, 3.4)
    ax = fig.add_subplot()
    shade_regimes(ax, 1 - 2 * a, 1 - a, 1.0, (float(data["r"].min()), float(data["r"].max())))
    ax.plot(data["r"], data["f"], "k-", lw=1.5)
    ax.axhline(0.0, color="0.4", lw=0.6)
    ax.set_ylim(-1.6 * a, 1.6 * a * 1.5)
    ax.set_xlabel(LABEL["r"])
    ax.set_ylabel(LABEL["f"])
    ax.text(0.02, 0.03, rf"$\alpha = {a:g}$ (exaggerated for visibility; the study uses "
            r"$\alpha \leq 10^{-3}$)", transform=ax.transAxes, fontsize=6)
    meta = {"alpha": a, "note": "alpha exaggerated for visibility; the seed's cohesive runs use 1e-3",
            "r_repulsive": 1 - 2 * a, "r_stabilising": 1 - a, "r_cutoff": 1.0,
            "regimes": {"i": "r < (1 - 2 alpha) l_c, f >= 0",
                        "ii": "(1 - 2 alpha) l_c <= r < (1 - alpha) l_c, f < 0, f' < 0",
                        "iii": "(1 - alpha) l_c <= r < l_c, f < 0, f' > 0"}}
    return ctx.save("fig2_force_law", fig, data, meta)


# --- Fig. 3 ----------------------------------------------------------------------------------------

def _emt_points(ctx, keys, xvar, yvar):
    h = ctx.hyst_emt
    cols = ["alpha", "N", "branch", "phi", "n_runs"]
    for v in ("p", "G", "Z", "dZ", "x", "y"):
        cols += [f"{v}_mean", f"{v}_sem", f"{v}_n"]
    data = h[h.set_index(["alpha", "N"]).index.isin(keys)][cols].copy()
    data["plotted"] = _paired(data, xvar, yvar)
    return data


def _paired(data, xvar, yvar):
    """Points whose two coordinates are finite seed means over the same runs."""
    return (np.isfinite(data[f"{xvar}_mean"].to_numpy(float))
            & np.isfinite(data[f"{yvar}_mean"].to_numpy(float))
            & (data[f"{xvar}_n"] == data[f"{yvar}_n"]).to_numpy()
            & (data[f"{xvar}_n"] == data["n_runs"]).to_numpy())


def _fit_meta(fit):
    return {k: fit[k] for k in ("Pi0", "E0", "Pi0_se", "E0_se", "n_p", "n_G", "n_G_negative",
                                "Z_iso", "dZ_max", "source")} | {"fit_runs": fit["runs"]}


def _vdos_choice(ctx, cohesive=True, phi_target=0.60, branch="compression"):
    """(key, branch, phi, rows) of the vDOS state nearest phi_target, or None."""
    v = ctx.vdos
    if v.empty:
        return None
    v = v[(v["alpha"] > 0) if cohesive else (v["alpha"] == 0)]
    v = v[v["alpha"].isin([k[0] for k in ctx.phi_main]) & (v["D_M_mean"] > 0)]
    if v.empty:
        return None
    on = v[v["branch"] == branch] if (v["branch"] == branch).any() else v
    states = on[["alpha", "N", "branch", "phi"]].drop_duplicates()
    d = (states["phi"] - phi_target).abs() + np.where(states["alpha"] == 1e-3, 0, 1e-9)
    best = states.iloc[int(np.argmin(d.to_numpy()))]
    rows = v[(v["alpha"] == best["alpha"]) & (v["N"] == best["N"]) & (v["branch"] == best["branch"])
             & (v["phi"] == best["phi"])]
    return (best["alpha"], int(best["N"])), best["branch"], float(best["phi"]), rows


def fig3a(ctx):
    keys = ctx.need_phi()
    fit = ctx.fit
    data = _emt_points(ctx, keys, "dZ", "p")
    if not data["plotted"].any():
        raise Skip("no state with a contact network")
    fig = new_figure()
    ax = fig.add_subplot()
    _group_points(ax, data, keys, "dZ", "p")
    t = data[data["plotted"]]
    xmax = max(float(t["dZ_mean"].max()), 0.1) * 1.05
    dz = np.linspace(0.0, xmax, 200)
    pc = emt.p_c(dz + Z_ISO, fit["Pi0"])
    ax.plot(dz, pc, "k-", lw=1.2, label=r"$p_{\rm c}(Z) = \Pi_0 (Z - Z_{\rm iso})^2$", zorder=2)
    y0, y1 = ax.get_ylim()
    y0 = min(y0, 0.0)
    ax.fill_between(dz, y0, pc, color="0.8", lw=0, zorder=0, label=r"EMT-stable, $p \leq p_{\rm c}$")
    ax.set_ylim(y0, y1)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel(LABEL["dZ"])
    ax.set_ylabel(LABEL["p"])
    legend(ax, loc="lower right")
    meta = _fit_meta(fit)
    parts = {"pc_line": pd.DataFrame({"dZ": dz, "p_c": pc})}
    choice = _vdos_choice(ctx, cohesive=True)
    if choice is None:
        msg = "inset skipped: no cohesive vDOS block in the runs"
        meta["inset"] = msg
        ctx.notes.append(f"fig3a_p_dZ: {msg}")
    else:
        key, branch, phi, rows = choice
        ins = _inset(ax, (0.2, 0.56, 0.34, 0.36))
        _vdos_axes(ins, rows, alpha=key[0], small=True)
        ins.tick_params(which="both", labelsize=5)
        ins.set_title(rf"{alpha_label(key[0])}, $\phi = {phi:.3f}$, {branch}", fontsize=5)
        meta["inset"] = dict(alpha=key[0], N=key[1], branch=branch, phi=phi)
        parts["inset"] = rows
    return ctx.save("fig3a_p_dZ", fig, data, meta, parts)


def fig3b(ctx):
    keys = ctx.need_phi()
    fit = ctx.fit
    data = _emt_points(ctx, keys, "dZ", "G")
    if not data["plotted"].any():
        raise Skip("no state with a contact network and a measured G")
    fig = new_figure()
    ax = fig.add_subplot()
    _group_points(ax, data, keys, "dZ", "G")
    t = data[data["plotted"]]
    dz = np.linspace(0.0, max(float(t["dZ_mean"].max()), 0.1) * 1.05, 200)
    g0 = emt.G0(dz + Z_ISO, fit["E0"])
    ax.plot(dz, g0, "k-", lw=1.2, label=r"$G_0(Z) = E_0 (Z - Z_{\rm iso})$", zorder=2)
    ax.set_xlabel(LABEL["dZ"])
    ax.set_ylabel(LABEL["G"])
    legend(ax)
    return ctx.save("fig3b_G_dZ", fig, data, _fit_meta(fit),
                    {"G0_line": pd.DataFrame({"dZ": dz, "G0": g0})})


def _collapse_axes(ax, data, *, by_phi, keys):
    t = data[data["plotted"]]
    norm = Normalize(float(t["phi"].min()), float(t["phi"].max()) + 1e-12) if by_phi else None
    cmap = None
    if by_phi:
        from matplotlib import colormaps
        cmap = colormaps["viridis"]
    sc = None
    for key in keys:
        for branch in fd.BRANCHES:
            s = _sel(t, key, branch)
            if s.empty:
                continue
            ex, ey = _err(s["x_sem"]), _err(s["y_sem"])
            if by_phi:
                if ex is not None or ey is not None:
                    ax.errorbar(s["x_mean"], s["y_mean"], xerr=ex, yerr=ey, fmt="none",
                                ecolor="0.6", elinewidth=0.6, zorder=2)
                cols = cmap(norm(s["phi"].to_numpy(float)))
                sc = ax.scatter(s["x_mean"], s["y_mean"], s=22, marker=marker(key[0]),
                                facecolors=cols if branch == "decompression" else "white",
                                edgecolors=cols, linewidths=0.9, zorder=3,
                                label=_label(key, branch))
            else:
                points(ax, s["x_mean"], s["y_mean"], xerr=s["x_sem"], yerr=s["y_sem"],
                       alpha=key[0], branch=branch, label=_label(key, branch))
    xlim, ylim = collapse_view(t["x_mean"].to_numpy(float), t["y_mean"].to_numpy(float))
    xs = np.linspace(0.0, xlim[1], 300)
    ax.plot(xs, np.sqrt(xs), "k-", lw=1.2, label=r"EMT: $\sqrt{x}$", zorder=4)
    ax.axhline(0.0, color="0.6", lw=0.5, zorder=1)
    ax.axvline(0.0, color="0.6", lw=0.5, zorder=1)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel(LABEL["x"])
    ax.set_ylabel(LABEL["y"])
    legend(ax, loc="best")
    if by_phi and sc is not None:
        cb = ax.figure.colorbar(_mappable(norm, cmap), ax=ax)
        cb.set_label(LABEL["phi"])
    return pd.DataFrame({"x": xs, "sqrt_x": np.sqrt(xs)})


def collapse_view(x, y):
    """Axis limits of a collapse plot: the EMT range 0 <= x <= 1 and the bulk of the data.

    States barely above isostaticity (p_c, G_0 -> 0) have x and y without bound; the view
    is x in [-0.2, X], y in [-0.2, Y] with X (Y) the 95th percentile of the data, at least 1.2
    (1.5) and at most 3 (4). Points outside are counted in the figure's JSON.
    """
    X = float(np.clip(np.nanpercentile(x, 95) * 1.05, 1.2, 3.0)) if x.size else 1.2
    Y = float(np.clip(np.nanpercentile(y, 95) * 1.05, 1.5, 4.0)) if y.size else 1.5
    lo_x = float(np.clip(np.nanpercentile(x, 5) * 1.05, -1.0, -0.2)) if x.size else -0.2
    lo_y = float(np.clip(np.nanpercentile(y, 5) * 1.05, -1.0, -0.2)) if y.size else -0.2
    return (lo_x, X), (lo_y, Y)


def _mappable(norm, cmap):
    from matplotlib.cm import ScalarMappable
    m = ScalarMappable(norm=norm, cmap=cmap)
    m.set_array([])
    return m


def _collapse_meta(fit, data, states):
    shown = data[data["plotted"]]
    seed_mean = fd.collapse_numbers(shown)
    per_state = fd.collapse_numbers(states)
    seed_mean_all = fd.collapse_numbers(shown, x_max=np.inf)
    (x0, x1), (y0, y1) = collapse_view(shown["x_mean"].to_numpy(float),
                                       shown["y_mean"].to_numpy(float))
    x, y = shown["x_mean"].to_numpy(float), shown["y_mean"].to_numpy(float)
    outside = int(np.sum((x < x0) | (x > x1) | (y < y0) | (y > y1)))
    return _fit_meta(fit) | {
        "view": {"xlim": [x0, x1], "ylim": [y0, y1], "points_outside_view": outside},
        "collapse_rms": seed_mean["rms"], "collapse_n": seed_mean["n"],
        "collapse_rms_states": per_state["rms"], "collapse_n_states": per_state["n"],
        "collapse_rms_all": seed_mean_all["rms"], "collapse_n_all": seed_mean_all["n"],
        "collapse_definition": "RMS of y - sqrt(x) over the points with 0 <= x <= 1, i.e. "
                               "0 <= p <= p_c (workflow.analysis.emt.collapse_quality); "
                               "collapse_rms over the plotted seed means, collapse_rms_states "
                               "over every state; collapse_rms_all over the plotted seed means "
                               "with any x >= 0, p < 0 included (x > 1)"}


def fig3c(ctx):
    keys = ctx.need_phi("cohesive")
    fit = ctx.fit
    data = _emt_points(ctx, keys, "x", "y")
    if not data["plotted"].any():
        raise Skip("no cohesive state with Z > Z_iso and a measured G")
    fig = new_figure(5.4, 3.9)
    ax = fig.add_subplot()
    line = _collapse_axes(ax, data, by_phi=True, keys=keys)
    states = fd.collapse_states(ctx.sub(keys), fit["Pi0"], fit["E0"])
    meta = _collapse_meta(fit, data, states)
    ctx.emt_summary = meta
    return ctx.save("fig3c_collapse", fig, data, meta, {"sqrt_line": line})


# --- Supplemental figures --------------------------------------------------------------------------

def figS1(ctx):
    keys = ctx.need_phi("cohesive")
    data = ctx.hyst[ctx.hyst.set_index(["alpha", "N"]).index.isin(keys)][
        ["alpha", "N", "branch", "phi", "n_runs", "p_mean", "p_sem", "p_n",
         "p_static_mean", "p_static_sem"]].copy()
    tol = ctx.p_tols(data)
    p = data["p_static_mean"].to_numpy(float)  # (as Fig. 1a: a gas at p = 0)
    data["zero_pressure"] = np.abs(p) < tol
    neg = -p[p < 0]
    p_zoom = max(3.0 * float(neg.max()) if neg.size else 0.0, 0.01 * float(np.nanmax(np.abs(p))),
                 10.0 * float(tol.max()))
    pent = _pentagon_table(ctx, keys, data, None, "main")
    f = pent["phi_p0_mean"].to_numpy(float)
    f = f[np.isfinite(f)]
    lo, hi = float(data["phi"].min()), float(data["phi"].max())
    if f.size:
        lo, hi = max(lo, float(f.min()) - 0.04), min(hi, float(f.max()) + 0.04)
    data["plotted"] = (data["phi"] >= lo) & (data["phi"] <= hi) & (np.abs(p) <= p_zoom)
    fig = new_figure()
    ax = fig.add_subplot()
    _hysteresis_panel(ax, data, keys, "p_static")
    _draw_pentagons(ax, pent, "main")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlim(lo - 0.002, hi + 0.002)
    ax.set_ylim(-p_zoom, p_zoom)
    ax.set_xlabel(LABEL["phi"])
    ax.set_ylabel(LABEL["p"])
    legend(ax, loc="upper left")
    meta = {"xlim": [lo, hi], "ylim": [-p_zoom, p_zoom],
            "window": "phi within 0.04 of the phi_{p=0} values, |p| <= max(3 max(-p), "
                      "0.01 max|p|, 10 p_tol)"}
    return ctx.save("figS1_p_phi_zoom", fig, data, meta, {"pentagons": pent})


def figS2(ctx):
    keys = ctx.need_phi("cohesive")
    data = ctx.hyst[ctx.hyst.set_index(["alpha", "N"]).index.isin(keys)][
        ["alpha", "N", "branch", "phi", "n_runs", "p_mean", "p_sem", "p_static_mean",
         "p_static_sem", "G_mean", "G_sem", "G_n"]].copy()
    data["plotted"] = np.isfinite(data["G_mean"].to_numpy(float))
    if not data["plotted"].any():
        raise Skip("no measured G in the cohesive runs")
    fig = new_figure()
    ax = fig.add_subplot()
    _group_points(ax, data, keys, "p_static", "G")  # (a gas's G = 0 at p = 0, as in Fig. 1c)
    x0, x1 = ax.get_xlim()
    if x0 < 0:
        ax.axvspan(x0, 0.0, color="#9ecae1", alpha=0.35, lw=0, zorder=0, label=r"$p < 0$")
    ax.set_xlim(x0, x1)
    ax.axvline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel(LABEL["p"])
    ax.set_ylabel(LABEL["G"])
    legend(ax)
    return ctx.save("figS2_G_p", fig, data, {"shaded": "p < 0"})


def figS3(ctx):
    main, inset = _main_and_inset(ctx, "dZ")
    keys = main + inset
    data = ctx.hyst[ctx.hyst.set_index(["alpha", "N"]).index.isin(keys)][
        ["alpha", "N", "branch", "phi", "n_runs", "dZ_mean", "dZ_sem", "dZ_n", "Z_mean"]].copy()
    data["panel"] = np.where(data["alpha"] > 0, "main", "inset") if inset else "main"
    data["plotted"] = np.isfinite(data["dZ_mean"].to_numpy(float))
    if not data["plotted"].any():
        raise Skip("no state with a contact network (Z > 0)")
    fig = new_figure()
    ax = fig.add_subplot()
    _hysteresis_panel(ax, data, main, "dZ")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel(LABEL["phi"])
    ax.set_ylabel(LABEL["dZ"])
    legend(ax, loc="lower right")
    if inset:
        ins = _inset(ax)
        _hysteresis_panel(ins, data, inset, "dZ", ms=2.5)
        ins.axhline(0.0, color="0.5", lw=0.5)
        ins.set_xlabel(LABEL["phi"], fontsize=7)
        ins.set_ylabel(LABEL["dZ"], fontsize=7)
        ins.set_title("repulsive", fontsize=7)
    return ctx.save("figS3_dZ_phi", fig, data,
                    {"plotted": "states where at least one run has a contact network; dZ_mean "
                     "is over those runs (dZ_n of n_runs)"})


def figS4(ctx):
    g = fd.gr_frame(ctx.phi_main)
    if g.empty:
        raise Skip("no g(r) block in the phi-protocol runs (measure.gr.phi is empty)")
    coh = g[g["alpha"] > 0]
    note = None
    if coh.empty:
        note = "no cohesive g(r) block; repulsive g(r) shown"
        coh = g
    alphas = sorted(coh["alpha"].unique(), key=lambda a: (abs(math.log10(a) + 3) if a > 0 else 99))
    alpha = alphas[0]
    t = coh[coh["alpha"] == alpha]
    N = int(t["N"].max())
    t = t[t["N"] == N]
    if (t["branch"] == "compression").any():
        t = t[t["branch"] == "compression"]
    data = t.reset_index(drop=True)
    r_rep, r_stab, r_cut = (float(data[k].iloc[0]) for k in ("r_repulsive", "r_stabilising",
                                                              "r_cutoff"))
    dr = float(np.median(np.diff(np.unique(data["r"]))))
    w = max(alpha, 2 * dr)
    zoom = (r_rep - 3 * w, r_cut + 2 * w)
    fig = new_figure(8.0, 3.4)
    axes = [fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)]
    from matplotlib import colormaps
    states = data[["branch", "phi"]].drop_duplicates().sort_values("phi")
    cmap = colormaps["viridis"]
    for k, (b, phi) in enumerate(states.itertuples(index=False)):
        s = data[(data["branch"] == b) & (data["phi"] == phi)]
        c = cmap(0.9 * k / max(1, len(states) - 1))
        for ax in axes:
            ax.plot(s["r"], s["gr_mean"], "-", drawstyle="steps-mid", color=c, lw=0.9,
                    label=rf"$\phi = {phi:.3f}$" if ax is axes[0] else None)
    r_lo = float(data["r"].min())
    for ax, labels, (x0, x1) in ((axes[0], None, (max(0.8 * r_rep, r_lo), float(data["r"].max()))),
                                 (axes[1], "short", zoom)):
        shade_regimes(ax, r_rep, r_stab, r_cut, (x0, x1), labels=labels, fontsize=6)
        ax.set_xlabel(LABEL["r"])
        ax.set_ylabel(LABEL["gr"])
    axes[1].legend(fontsize=5, frameon=False, loc="center right")
    axes[0].legend(fontsize=6, frameon=False)
    axes[1].set_title("zoom on the force-law regimes", fontsize=7)
    fig.suptitle(f"{alpha_label(alpha, N)}, {data['branch'].iloc[0]}", fontsize=8)
    data["plotted"] = True
    meta = {"alpha": alpha, "N": N, "r_repulsive": r_rep, "r_stabilising": r_stab,
            "r_cutoff": r_cut, "zoom_xlim": list(zoom), "note": note}
    if note:
        ctx.notes.append(f"figS4_gr: {note}")
    return ctx.save("figS4_gr", fig, data, meta)


def figS5(ctx):
    keys = ctx.need_phi("cohesive")
    data = ctx.hyst[ctx.hyst.set_index(["alpha", "N"]).index.isin(keys)][
        ["alpha", "N", "branch", "phi", "n_runs", "p_mean", "p_sem", "p_static_mean",
         "p_static_sem", "psi_mean", "psi_sem", "psi_n", "Z_mean"]].copy()
    data["plotted"] = data["Z_mean"].to_numpy(float) > 0
    if not data["plotted"].any():
        raise Skip("no cohesive state with a contact network")
    fig = new_figure()
    ax = fig.add_subplot()
    _group_points(ax, data, keys, "p_static", "psi")  # (seeds without a network at p = 0)
    ax.set_xlabel(LABEL["p"])
    ax.set_ylabel(LABEL["psi"])
    top = float(np.nanmax(data.loc[data["plotted"], "psi_mean"]))
    ax.set_ylim(-0.05 * max(top, 0.02), max(top, 0.02) * 1.2)
    legend(ax)
    return ctx.save("figS5_psi_p", fig, data,
                    {"plotted": "states with a contact network (seed-mean Z > 0)",
                     "psi_max": top})


def _vdos_axes(ax, rows, *, alpha, small=False, c="k"):
    w = rows["omega"].to_numpy(float)
    dm, du = rows["D_M_mean"].to_numpy(float), rows["D_Mun_mean"].to_numpy(float)
    ms = 2.5 if small else 4
    okm, oku = dm > 0, du > 0
    ax.loglog(w[okm], dm[okm], marker(alpha), color=c, ms=ms, ls="none",
              label=r"$M$" if small else None)
    if small:
        ax.loglog(w[oku], du[oku], "-", color="0.4", lw=1, label=r"$M^{\rm (un)}$")
        ax.legend(fontsize=5, frameon=False)
        ax.set_xlabel(LABEL["omega"], fontsize=6)
        ax.set_ylabel(LABEL["D"], fontsize=6)
    else:
        ax.loglog(w[oku], du[oku], marker(alpha), color=c, mfc="white", ms=ms, ls="none")
    if not small:
        ax.loglog(w[okm], dm[okm], "-", color=c, lw=0.5, alpha=0.6)
    # excess modes of M over M_un (where M_un has none, down to the smallest D drawn)
    floor = 0.5 * float(np.min(np.concatenate([dm[okm], du[oku]]))) if (okm | oku).any() else 0.0
    excess = okm & (dm > du)
    if excess.any():
        ax.fill_between(w, np.where(excess, np.maximum(du, floor), np.nan),
                        np.where(excess, dm, np.nan), color=c, alpha=0.15, lw=0)


def _vdos_figure(ctx, name, cohesive):
    v = ctx.vdos
    what = "cohesive" if cohesive else "repulsive"
    if v.empty:
        raise Skip("no vDOS block in the phi-protocol runs (measure.vdos.phi is empty)")
    v = v[(v["alpha"] > 0) if cohesive else (v["alpha"] == 0)]
    if v.empty:
        raise Skip(f"no {what} vDOS block")
    if cohesive:
        alpha = sorted(v["alpha"].unique(), key=lambda a: abs(math.log10(a) + 3))[0]
        v = v[v["alpha"] == alpha]
    alpha = float(v["alpha"].iloc[0])
    N = int(v["N"].max())
    v = v[v["N"] == N]
    branch = "compression" if (v["branch"] == "compression").any() else "decompression"
    data = v[v["branch"] == branch].copy()
    modes = data.groupby("phi")["D_M_mean"].transform(lambda s: (s > 0).any())
    data["plotted"] = modes.to_numpy(bool)
    if not data["plotted"].any():
        raise Skip(f"the {what} vDOS states have no vibrational modes (no contact network)")
    fig = new_figure()
    ax = fig.add_subplot()
    from matplotlib import colormaps
    cmap = colormaps["plasma"]
    phis = sorted(data.loc[data["plotted"], "phi"].unique())
    for k, phi in enumerate(phis):
        c = cmap(0.85 * k / max(1, len(phis) - 1))
        _vdos_axes(ax, data[data["phi"] == phi], alpha=alpha, c=c)
        ax.plot([], [], marker(alpha), color=c, label=rf"$\phi = {phi:.3f}$")
    ax.plot([], [], marker(alpha), color="0.3", label=r"$M$ (closed)")
    ax.plot([], [], marker(alpha), color="0.3", mfc="white", label=r"$M^{\rm (un)}$ (open)")
    ax.set_xlabel(LABEL["omega"])
    ax.set_ylabel(LABEL["D"])
    ax.set_title(f"{what}: {alpha_label(alpha, N)}, {branch}", fontsize=8)
    legend(ax, branches=False)
    meta = {"alpha": alpha, "N": N, "branch": branch,
            "shaded": "omega where D_M > D_Mun (excess modes of the stressed Hessian)",
            "left_out": [float(p) for p in sorted(set(data["phi"]) - set(phis))]}
    return ctx.save(name, fig, data, meta)


def figS6(ctx):
    return _vdos_figure(ctx, "figS6_vdos_repulsive", cohesive=False)


def figS7(ctx):
    return _vdos_figure(ctx, "figS7_vdos_cohesive", cohesive=True)


def figS8(ctx):
    a = fd.area_frame(ctx.phi_main)
    if a.empty:
        raise Skip("no vDOS block in the phi-protocol runs (measure.vdos.phi is empty)")
    tol = np.array([ctx.p_tol((al, n)) for al, n in zip(a["alpha"], a["N"])])
    p = a["p_mean"].to_numpy(float)
    a["sqrt_p"] = np.where(p > -tol, np.sqrt(np.clip(p, 0.0, None)), np.nan)
    a["plotted"] = np.isfinite(a["sqrt_p"].to_numpy(float)) & (a["Z_mean"].to_numpy(float) > 0)
    if not a["plotted"].any():
        raise Skip("no vDOS state with a contact network and p >= 0")
    fig = new_figure()
    ax = fig.add_subplot()
    for (alpha, n) in sorted({(x, y) for x, y in zip(a["alpha"], a["N"])}):
        for branch in fd.BRANCHES:
            t = a[(a["alpha"] == alpha) & (a["N"] == n) & (a["branch"] == branch) & a["plotted"]]
            points(ax, t["sqrt_p"], t["S_modes_mean"], yerr=t["S_modes_sem"], alpha=alpha,
                   branch=branch, label=_label((alpha, n), branch))
            ax.plot(t["sqrt_p"], t["S_mean"], "x", color=colour(alpha), ms=3, mew=0.6, zorder=2)
    ax.plot([], [], "x", color="0.3", ms=3, mew=0.6, label="binned (measure.vdos.bins)")
    ax.set_xlabel(LABEL["sqrtp"])
    ax.set_ylabel(LABEL["S"])
    ax.set_xlim(left=0)
    ax.axhline(0.0, color="0.5", lw=0.5)
    legend(ax)
    meta = {"S": "int d(ln omega tau) [D_M - D_Mun] (engine.spectra), seed mean per (branch, phi) "
                 "over the seeds with a spectrum: symbols S_modes, the integral without bins; "
                 "crosses S on the run's log bins, exactly 0 where no mode crosses a bin edge",
            "left_out": int((~a["plotted"]).sum()),
            "left_out_reason": "p < -p_tol (p^(1/2) undefined) or no contact network"}
    return ctx.save("figS8_area_S", fig, a, meta)


def figS9(ctx):
    if not ctx.pressure_main:
        raise Skip("no pressure-protocol runs")
    fit = ctx.fit
    keys = list(ctx.pressure_main)
    data = fd.pressure_frame(ctx.pressure_main, ["p", "G", "Z", "dZ", "x", "y"], fit["Pi0"],
                             fit["E0"])
    data["plotted"] = _paired(data, "x", "y")
    if not data["plotted"].any():
        raise Skip("no pressure-protocol state with Z > Z_iso and a measured G")
    fig = new_figure()
    ax = fig.add_subplot()
    line = _collapse_axes(ax, data, by_phi=False, keys=keys)
    states = fd.collapse_states(ctx.pressure_main, fit["Pi0"], fit["E0"])
    meta = _collapse_meta(fit, data, states)
    meta["alphas"] = [k[0] for k in keys]
    return ctx.save("figS9_pressure_collapse", fig, data, meta, {"sqrt_line": line})


FIGURES = (
    ("fig1a_p_phi", fig1a, "p(phi)"),
    ("fig1b_G_phi", fig1b, "G(phi)"),
    ("fig1c_G_sqrtp", fig1c, "G against p^1/2"),
    ("fig2_force_law", fig2, "force-law schematic"),
    ("fig3a_p_dZ", fig3a, "stability diagram p against Z - Z_iso"),
    ("fig3b_G_dZ", fig3b, "G against Z - Z_iso"),
    ("fig3c_collapse", fig3c, "EMT collapse of cohesive packings"),
    ("figS1_p_phi_zoom", figS1, "low-|p| zoom"),
    ("figS2_G_p", figS2, "G(p), p < 0 shaded"),
    ("figS3_dZ_phi", figS3, "Z - Z_iso against phi"),
    ("figS4_gr", figS4, "g(r) with regimes"),
    ("figS5_psi_p", figS5, "Psi against p"),
    ("figS6_vdos_repulsive", figS6, "vDOS, repulsive"),
    ("figS7_vdos_cohesive", figS7, "vDOS, cohesive"),
    ("figS8_area_S", figS8, "area S against p^1/2"),
    ("figS9_pressure_collapse", figS9, "pressure-protocol collapse"),
)
FIGURE_NAMES = tuple(n for n, _, _ in FIGURES)


# --- command line ----------------------------------------------------------------------------------

def _size(text):
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 2, got {text!r}") from None
    if n < 2:
        raise argparse.ArgumentTypeError(f"must be an integer >= 2, got {n}")
    return n


def build_parser():
    ap = argparse.ArgumentParser(
        prog="jamsweep figures",
        description="Draw the seed's figures (PNG, PDF and the tidy CSV behind each) from the "
                    "runs stored in a results directory.")
    ap.add_argument("--results", default="results", metavar="DIR",
                    help="results directory holding <sweep>/runs/<run_id>.nc (default: results)")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="where the figures go (default: <results>/figures)")
    ap.add_argument("--sweep", action="append", default=None, metavar="NAME",
                    help="use only this sweep's runs (repeatable; default: every sweep)")
    ap.add_argument("--N", type=_size, default=None,
                    help="system size of the phi-protocol figures (default: the largest per alpha)")
    ap.add_argument("--pool", action="store_true",
                    help="average runs of one (alpha, N) that differ in more than the seed "
                         "(e.g. from several sweeps); without it that is an error")
    ap.add_argument("--only", default=None, metavar="NAMES",
                    help="comma-separated figure names or prefixes (e.g. fig1,figS4); "
                         "default: all")
    ap.add_argument("--traceback", action="store_true",
                    help="print the traceback of a figure that fails")
    return ap


def _selected(only):
    if not only:
        return list(FIGURES)
    wanted = [w.strip() for w in only.split(",") if w.strip()]
    bad = [w for w in wanted if not any(n.startswith(w) for n in FIGURE_NAMES)]
    if bad:
        raise ValueError(f"--only: unknown figure(s) {', '.join(bad)}; known: "
                         f"{', '.join(FIGURE_NAMES)}")
    return [f for f in FIGURES if any(f[0].startswith(w) for w in wanted)]


def _g(v, fmt=".4g"):
    return "n/a" if v is None else format(v, fmt)


def emt_line(m):
    """One line with the EMT coefficients and the collapse quality."""
    return (f"EMT: Pi0/E = {_g(m['Pi0'])} +- {_g(m['Pi0_se'], '.2g')}, "
            f"E0/E = {_g(m['E0'])} +- {_g(m['E0_se'], '.2g')} "
            f"(fit on {m['n_p']} / {m['n_G']} states: {m['source']}"
            + (f"; {m['n_G_negative']} with G < 0 left out of E0" if m.get("n_G_negative") else "")
            + "); collapse RMS "
            f"{_g(m['collapse_rms'], '.3g')} over {m['collapse_n']} seed-mean points, "
            f"{_g(m['collapse_rms_states'], '.3g')} over {m['collapse_n_states']} states "
            f"(0 <= x <= 1); {_g(m['collapse_rms_all'], '.3g')} over the "
            f"{m['collapse_n_all']} seed-mean points with any x >= 0, p < 0 included")


def main(args=None):
    """``jamsweep figures``; returns the exit code (0 drawn, 1 nothing drawn, 2 bad options)."""
    ap = build_parser()
    try:
        ns = ap.parse_args(args)
    except SystemExit as e:
        return int(e.code or 0)
    try:
        figures = _selected(ns.only)
    except ValueError as e:
        print(f"jamsweep figures: error: {e}", file=sys.stderr)
        return 2
    out = ns.out or os.path.join(ns.results, "figures")
    if os.path.isdir(ns.results):
        from .store import sweeps_in
        present = sweeps_in(ns.results)
        missing = [name for name in ns.sweep or [] if name not in present]
        if missing:
            print(f"jamsweep figures: error: --sweep {', '.join(missing)}: no such sweep in "
                  f"{ns.results} (sweeps: {', '.join(present) or 'none'})", file=sys.stderr)
            return 2
    notes = []
    try:
        runs = fd.load_runs(ns.results, ns.sweep, notes)
    except (FileNotFoundError, fd.NoRunsError) as e:
        for n in notes:
            print(f"note: {n}", file=sys.stderr)
        print(f"jamsweep figures: {e}; no figure drawn", file=sys.stderr)
        # a results directory that is not there is bad input (2), as for status and catalog;
        # one without a complete run is a sweep that has nothing to show yet (1)
        return 2 if isinstance(e, FileNotFoundError) else 1
    if ns.N is not None and ns.N not in {r.N for r in runs if r.protocol == "phi"}:
        have = sorted({r.N for r in runs if r.protocol == "phi"})
        print(f"jamsweep figures: error: --N {ns.N}: no phi-protocol run has N = {ns.N} "
              f"(N of the phi-protocol runs: {', '.join(map(str, have)) or 'none'})",
              file=sys.stderr)
        return 2
    ctx = Context(runs, out, N=ns.N, notes=notes)
    if ctx.mixed and not ns.pool:
        for line, _ in ctx.mixed:
            print(f"jamsweep figures: {line}", file=sys.stderr)
        select = ("select one sweep with --sweep NAME, or " if any(several for _, several
                                                                  in ctx.mixed) else "")
        print("jamsweep figures: error: the figures draw one curve per alpha and N, the mean "
              f"over seeds, which would average these different runs; {select}pass --pool to "
              "average them anyway (a notebook can plot them apart: notebooks/query.ipynb)",
              file=sys.stderr)
        return 2
    for line, _ in ctx.mixed:
        ctx.notes.append(f"{line}, averaged together (--pool)")
    n_phi = sum(r.protocol == "phi" for r in runs)
    print(f"jamsweep figures: {len(runs)} complete runs ({n_phi} phi-protocol, "
          f"{len(runs) - n_phi} pressure-protocol) from {ns.results} -> {out}")
    for label, groups in (("phi protocol", ctx.phi_main), ("pressure    ", ctx.pressure_main)):
        for key, rs in groups.items():
            print(f"  {label}  alpha = {key[0]:g}, N = {key[1]}: {counted(len(rs), 'run')}")
    drawn, skipped, failed = [], [], []
    for name, fn, what in figures:
        try:
            paths = fn(ctx)
        except Skip as s:
            skipped.append(name)
            print(f"skipped {name}: {s}")
            continue
        except Exception as exc:  # one figure's failure must not stop the others
            failed.append(name)
            print(f"failed  {name}: {type(exc).__name__}: {exc}", file=sys.stderr)
            if ns.traceback:
                traceback.print_exc()
            continue
        drawn.append(name)
        print(f"drew    {name} ({what}): {', '.join(os.path.basename(p) for p in paths)}")
    if ctx.phi_main:
        try:
            _write_csv(os.path.join(out, "phi_p0.csv"), ctx.phi_p0_runs)
        except Exception as exc:
            print(f"failed  phi_p0.csv: {type(exc).__name__}: {exc}", file=sys.stderr)
    summary = getattr(ctx, "emt_summary", None)
    if summary is not None:
        print(emt_line(summary))
    for n in ctx.notes:
        print(f"note: {n}")
    print(f"{len(drawn)} drawn, {len(skipped)} skipped, {len(failed)} failed")
    if not drawn:
        print("jamsweep figures: no figure drawn", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
