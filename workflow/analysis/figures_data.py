"""Tidy data behind the paper's figures, built from stored run datasets.

Every figure of :mod:`workflow.figures` is drawn from a :class:`pandas.DataFrame` made here, and
that same frame is written beside the figure as CSV: what is plotted is what is saved.

Runs and groups
---------------
:func:`load_runs` reads every complete run of a results directory (through
:func:`catalog.open_catalog`, or directly from ``<results>/<sweep>/runs/*.nc`` when the catalog
package cannot be used) into memory as :class:`Run` records.  The runs of one
(protocol, alpha, N) are the seeds of one *group*, averaged together.

Decisions (the seed is silent on them)
--------------------------------------
- Seed averages are taken state by state at equal control value: (branch, phi) for the phi
  protocol, (branch, p_target) for the pressure protocol.  The seeds of one group share that
  grid, so nothing is interpolated; a grid point's mean is over the runs with a finite value
  there.  (:func:`workflow.analysis.hysteresis.seed_average` interpolates each run across the
  states where a variable is NaN, e.g. G measured every k-th state; the figures must not show
  such filled-in points as data.  On a grid without gaps the two agree exactly, which
  tests/test_figures.py checks.)  Derived per-state quantities (Z - Z_iso, the EMT coordinates
  x and y) are computed per run first and averaged afterwards, so their error bars are the
  spread over seeds of the quantity plotted.
- Standard errors use ddof = 1 and are NaN where fewer than two runs contribute.
- phi_{p=0} is :func:`workflow.analysis.hysteresis.phi_p0` with each run's own ``p_tol``; its
  seed mean uses the runs where it was found (finite).
- The EMT coefficients Pi0 and E0 are fitted (:func:`workflow.analysis.emt.fit_marginal`) on the
  individual compression states, 0 < Z - Z_iso < 1, of the repulsive (alpha = 0) runs given:
  the phi-protocol runs when there are any, else the pressure-protocol ones. E0 leaves out the
  states with G < 0: packings unstable to shear, which small systems near jamming can be
  (Dagois-Bohy et al., PRL 109, 095703 (2012)); G_0 = E0 (Z - Z_iso) describes packings stable
  to shear, and a few such states (in the demo, |G| up to more than ten times G_0) would decide a
  least-squares E0. Their number is reported as ``n_G_negative``. Leaving out only that tail
  biases E0 up by the states close to, but not past, an instability, far less than keeping it
  biases E0 down. Their p and Z are unaffected, so Pi0 is fitted on all states.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import xarray as xr

from .. import counted
from . import emt, hysteresis

Z_ISO = 6.0
"""Isostatic coordination number of frictionless spheres in three dimensions."""
BRANCHES = hysteresis.BRANCHES


@dataclass
class Run:
    """One stored run, loaded into memory."""
    run_id: str
    sweep: str
    protocol: str
    alpha: float
    N: int
    seed: int
    p_tol: float
    ds: xr.Dataset = field(repr=False)

    @property
    def key(self):
        return (self.protocol, self.alpha, self.N)


class NoRunsError(LookupError):
    """The results directory holds no complete run."""


def _attr(ds, name, default=None):
    v = ds.attrs.get(name, default)
    return v.item() if isinstance(v, np.generic) else v


def _run_from_dataset(ds, run_id=None, sweep=None):
    return Run(run_id=str(run_id or _attr(ds, "run_id", "?")),
               sweep=str(sweep or _attr(ds, "sweep", "?")),
               protocol=str(_attr(ds, "protocol", "phi")),
               alpha=float(_attr(ds, "alpha", 0.0)),
               N=int(_attr(ds, "N", 0)),
               seed=int(_attr(ds, "seed", 0)),
               p_tol=float(_attr(ds, "p_tol", hysteresis.P_TOL)),
               ds=ds)


def load_runs(results_dir, sweeps=None, notes=None):
    """Every complete run under ``results_dir`` (optionally only the named sweeps) that its
    sweep's plan.json lists, if it has one (``_planned``).

    Uses the catalog when it is importable and works; otherwise reads the files directly
    (:func:`scan_run_files`).  ``notes`` (a list) collects one-line remarks for the user.

    Raises
    ------
    FileNotFoundError
        ``results_dir`` does not exist.
    NoRunsError
        No complete run was found (after the sweep filter).
    """
    notes = [] if notes is None else notes
    if not os.path.isdir(results_dir):
        raise FileNotFoundError(f"results directory {results_dir!s} does not exist")
    runs = None
    try:
        runs = _load_via_catalog(results_dir, sweeps, notes)
    except (ImportError, AttributeError) as exc:
        notes.append(f"catalog unavailable ({type(exc).__name__}: {exc}); reading run files directly")
    if runs is None:
        runs = scan_run_files(results_dir, sweeps, notes)
    runs = _planned(results_dir, runs, notes)
    # a run shared by several sweeps (``jamsweep run`` adopts a finished run with the same id,
    # i.e. the same RunSpec) is one run, not one seed per sweep
    runs.sort(key=lambda r: (r.sweep, r.run_id))
    seen, unique = {}, []
    for r in runs:
        if r.run_id in seen:
            notes.append(f"run {r.run_id} is in sweeps {seen[r.run_id]} and {r.sweep}: "
                         "counted once")
            continue
        seen[r.run_id] = r.sweep
        unique.append(r)
    runs = unique
    if not runs:
        where = f" of sweep(s) {', '.join(sweeps)}" if sweeps else ""
        raise NoRunsError(f"no complete run{where} in {results_dir!s} "
                          "(expected <results>/<sweep>/runs/<run_id>.nc)")
    runs.sort(key=lambda r: (r.protocol, r.alpha, r.N, r.seed, r.sweep, r.run_id))
    return runs


def _planned(results_dir, runs, notes):
    """The runs that their sweep's plan.json lists (written by ``jamsweep run``: the runs of the
    sweep file as last run); a run file left from an earlier version of the sweep file is left
    out, with a note, so that it is not averaged with the runs that replaced it. A sweep
    without a plan.json keeps all its runs."""
    from catalog.catalog import planned_run_ids
    planned, kept, stale = {}, [], {}
    for r in runs:
        if r.sweep not in planned:
            ids = planned_run_ids(results_dir, r.sweep)
            if ids is not None and not ids:
                notes.append(f"the plan.json of sweep {r.sweep} lists no run ids (not written "
                             "by jamsweep run?): all its runs kept")
            planned[r.sweep] = ids or None
        if planned[r.sweep] is None or r.run_id in planned[r.sweep]:
            kept.append(r)
        else:
            stale[r.sweep] = stale.get(r.sweep, 0) + 1
    for sweep, n in sorted(stale.items()):
        notes.append(f"{counted(n, 'run')} of sweep {sweep} not in its plan.json (from an "
                     "earlier version of the sweep file) left out")
    return kept


def _load_via_catalog(results_dir, sweeps, notes):
    import catalog
    cat = catalog.open_catalog(results_dir)
    df = cat.df
    if df.empty:
        return []
    bad = df[df["status"] != "complete"]
    if sweeps:
        df = df[df["sweep"].isin(list(sweeps))]
        bad = bad[bad["sweep"].isin(list(sweeps))]
    if len(bad):
        notes.append(f"{counted(len(bad), 'run')} not complete (failed or corrupt) left out")
    runs = []
    for row in df[df["status"] == "complete"].itertuples():
        try:
            with cat.load(row.run_id, sweep=row.sweep) as ds:
                loaded = ds.load()
        except Exception as exc:  # a file damaged since it was indexed: leave it out, say so
            notes.append(f"run {row.run_id} ({row.sweep}) left out: {type(exc).__name__}: {exc}")
            continue
        runs.append(_run_from_dataset(loaded, row.run_id, row.sweep))
    return runs


def scan_run_files(results_dir, sweeps=None, notes=None):
    """Adapter without the catalog: read ``<results>/<sweep>/runs/*.nc`` with xarray.

    Files that do not open, or whose ``status`` attribute is not "complete", are left out
    (with a note).
    """
    notes = [] if notes is None else notes
    runs = []
    for path in sorted(glob.glob(os.path.join(str(results_dir), "*", "runs", "*.nc"))):
        if ".tmp" in os.path.basename(path):
            continue
        sweep = os.path.basename(os.path.dirname(os.path.dirname(path)))
        if sweeps and sweep not in sweeps:
            continue
        try:
            with xr.open_dataset(path) as ds:
                loaded = ds.load()
        except Exception as exc:
            notes.append(f"{path}: unreadable, left out ({type(exc).__name__}: {exc})")
            continue
        if _attr(loaded, "status", "complete") != "complete":
            notes.append(f"{path}: status {_attr(loaded, 'status')!r}, left out")
            continue
        run_id = os.path.basename(path)[:-3]
        runs.append(_run_from_dataset(loaded, run_id, sweep))
    return runs


# --- groups ------------------------------------------------------------------------------------

def group_runs(runs, protocol):
    """{(alpha, N): [runs]} of one protocol, sorted by alpha then N."""
    out = {}
    for r in runs:
        if r.protocol == protocol:
            out.setdefault((r.alpha, r.N), []).append(r)
    return dict(sorted(out.items()))


def main_groups(groups, N=None):
    """One group per alpha: the requested N, or else the largest N run for that alpha.

    Returns {(alpha, N): runs}, sorted by alpha.
    """
    best = {}
    for (alpha, n), runs in groups.items():
        if N is not None:
            if n == N:
                best[alpha] = (n, runs)
        elif alpha not in best or n > best[alpha][0]:
            best[alpha] = (n, runs)
    return {(a, n): runs for a, (n, runs) in sorted(best.items())}


def mixed_parameters(runs):
    """RunSpec fields (other than the seed) whose values differ between the runs of one group."""
    from engine.spec import flat_paths
    out = []
    for k in sorted(set(flat_paths()) - {"seed"}):
        if len({str(r.ds.attrs.get(k)) for r in runs}) > 1:
            out.append(k)
    return out


# --- per-run derived variables -----------------------------------------------------------------

def derived(ds, Pi0=None, E0=None, Z_iso=Z_ISO):
    """The run dataset's per-state variables with the derived ones of the figures added.

    ``dZ`` = Z - Z_iso, NaN where there is no contact network (Z = 0: every particle a
    rattler; the coordination of a network that does not exist is undefined, and averaging
    its 0 with other seeds' Z ~ 6 would make states that exist in no run); ``p_static``, p
    with the granular gas's kinetic pressure taken as 0, as phi_p0 takes it; with Pi0 and E0,
    the EMT coordinates ``x`` = (p_c - p)/p_c and ``y`` = (G - G_0)/G_0
    (:func:`workflow.analysis.emt.excess_rigidity`; NaN where Z <= Z_iso).
    """
    state = [v for v in ds.data_vars if ds[v].dims == ("state",)]
    out = ds[state]
    Z = ds["Z"].values.astype(float)
    out["dZ"] = ("state", np.where(Z > 0, Z - Z_iso, np.nan),
                 {"units": "1", "long_name": "Z - Z_iso (NaN without a contact network)"})
    out["p_static"] = hysteresis.static_pressure(ds)["p"].assign_attrs(
        long_name="pressure, 0 for a granular gas (hysteresis.static_pressure)")
    if Pi0 is not None and E0 is not None:
        x, y = emt.excess_rigidity(ds["G"].values, ds["Z"].values, ds["p"].values, Pi0, E0, Z_iso)
        out["x"] = ("state", x, {"units": "1", "long_name": "(p_c - p)/p_c"})
        out["y"] = ("state", y, {"units": "1", "long_name": "(G - G_0)/G_0"})
    return out


# --- seed averages -----------------------------------------------------------------------------

def hysteresis_frame(groups, variables, Pi0=None, E0=None):
    """Seed means of ``variables`` on both branches of each phi-protocol group.

    Columns: ``alpha, N, branch, phi, n_runs`` and, per variable v, ``v_mean, v_sem, v_n``.
    The runs of a group share their phi grid (same phi_initial and dphi; the engine rounds phi
    to 10 decimals), so the mean at each grid point is over the runs with a finite value
    there, never interpolated: where no run measured v (G not measured, or x, y undefined at
    Z <= Z_iso), v_mean is NaN.  On a shared grid without gaps this is exactly
    :func:`workflow.analysis.hysteresis.seed_average`.  Derived variables (``dZ``, ``x``,
    ``y``) may be asked for; ``x`` and ``y`` need Pi0 and E0.  A variable a run does not
    have counts as not measured (NaN) there.
    """
    return _exact_mean(groups, variables, "phi", lambda v: np.round(v, 10), Pi0, E0)


def pressure_frame(groups, variables, Pi0=None, E0=None):
    """Seed means of ``variables`` at equal (branch, p_target) of pressure-protocol groups.

    Columns: ``alpha, N, branch, p_target, n_runs`` and ``v_mean, v_sem, v_n`` per variable;
    targets are matched after rounding to 12 significant digits.
    """
    return _exact_mean(groups, variables, "p_target",
                       lambda v: np.array([float(f"{x:.11e}") for x in v]), Pi0, E0)


def _exact_mean(groups, variables, coord, rounding, Pi0, E0):
    frames = []
    for (alpha, n), runs in groups.items():
        rows = []
        for r in runs:
            d = derived(r.ds, Pi0, E0)
            t = pd.DataFrame({"branch": d["branch"].values.astype(str),
                              coord: rounding(d[coord].values.astype(float)),
                              **{v: (d[v].values.astype(float) if v in d
                                     else np.full(d.sizes["state"], np.nan))
                                 for v in variables}})
            t["run_id"] = r.run_id
            rows.append(t)
        t = pd.concat(rows, ignore_index=True)
        g = t.groupby(["branch", coord], sort=True)
        out = g["run_id"].nunique().rename("n_runs").reset_index()
        for v in variables:
            out[f"{v}_mean"] = g[v].mean().values
            out[f"{v}_sem"] = g[v].sem(ddof=1).values
            out[f"{v}_n"] = g[v].count().values
        out.insert(0, "N", n)
        out.insert(0, "alpha", alpha)
        frames.append(out)
    return _concat(frames)


def _concat(frames):
    frames = [f for f in frames if len(f)]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


# --- phi_{p=0} --------------------------------------------------------------------------------

def phi_p0_runs(groups):
    """phi_{p=0} of every run and branch: ``run_id, sweep, alpha, N, seed, branch, p_tol, phi_p0``.

    NaN where the branch has no crossing (see :func:`~workflow.analysis.hysteresis.phi_p0`).
    """
    rows = []
    for (alpha, n), runs in groups.items():
        for r in runs:
            for branch in BRANCHES:
                if not np.any(r.ds["branch"].values == branch):
                    continue
                rows.append(dict(run_id=r.run_id, sweep=r.sweep, alpha=alpha, N=n, seed=r.seed,
                                 branch=branch, p_tol=r.p_tol,
                                 phi_p0=hysteresis.phi_p0(r.ds, branch, p_tol=r.p_tol)))
    return pd.DataFrame(rows, columns=["run_id", "sweep", "alpha", "N", "seed", "branch", "p_tol",
                                       "phi_p0"])


def phi_p0_summary(per_run):
    """Seed mean of phi_{p=0}: ``alpha, N, branch, phi_p0_mean, phi_p0_sem, n`` (finite values)."""
    rows = []
    for (alpha, n, branch), t in per_run.groupby(["alpha", "N", "branch"], sort=True):
        v = t["phi_p0"].to_numpy(float)
        v = v[np.isfinite(v)]
        rows.append(dict(alpha=alpha, N=n, branch=branch,
                         phi_p0_mean=float(v.mean()) if v.size else np.nan,
                         phi_p0_sem=float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else np.nan,
                         n=int(v.size)))
    return pd.DataFrame(rows, columns=["alpha", "N", "branch", "phi_p0_mean", "phi_p0_sem", "n"])


def interpolate_on_curve(frame, alpha, N, branch, column, phi):
    """The seed-mean ``column`` of a hysteresis frame at ``phi`` (linear; NaN outside)."""
    t = frame[(frame["alpha"] == alpha) & (frame["N"] == N) & (frame["branch"] == branch)]
    t = t[np.isfinite(t[column])]
    if t.empty or not np.isfinite(phi):
        return np.nan
    x, y = t["phi"].to_numpy(float), t[column].to_numpy(float)
    if phi < x.min() or phi > x.max():
        return np.nan
    return float(np.interp(phi, x, y))


# --- EMT fit -----------------------------------------------------------------------------------

def emt_fit(runs, Z_iso=Z_ISO, dZ_max=1.0):
    """Pi0 and E0 from the compression states of repulsive runs (module docstring).

    Returns a JSON-ready dict: ``Pi0, E0, Pi0_se, E0_se, n_p, n_G, n_G_negative, Z_iso,
    dZ_max, runs``. Raises ValueError (from fit_marginal) when fewer than two states qualify.
    """
    Z, p, G = [], [], []
    for r in runs:
        on = r.ds["branch"].values == "compression"
        Z.append(r.ds["Z"].values[on])
        p.append(r.ds["p"].values[on])
        G.append(r.ds["G"].values[on])
    Z, p, G = (np.concatenate(v).astype(float) for v in (Z, p, G))
    dZ = Z - Z_iso
    negative = (dZ > 0) & (dZ < dZ_max) & (G < 0)  # unstable to shear (module docstring)
    Pi0, E0, info = emt.fit_marginal(Z, p, np.where(negative, np.nan, G), Z_iso=Z_iso,
                                     dZ_max=dZ_max)
    return dict(Pi0=Pi0, E0=E0, Pi0_se=info["Pi0_se"], E0_se=info["E0_se"], n_p=info["n_p"],
                n_G=info["n_G"], n_G_negative=int(negative.sum()), Z_iso=Z_iso, dZ_max=dZ_max,
                runs=[dict(run_id=r.run_id, sweep=r.sweep, protocol=r.protocol, alpha=r.alpha,
                           N=r.N, seed=r.seed) for r in runs])


def collapse_numbers(frame, prefix="", x_max=1.0):
    """Collapse quality of the points of a frame with columns x_mean, y_mean (or x, y) with
    0 <= x <= x_max (``emt.collapse_quality``)."""
    x = frame[f"{prefix}x_mean" if f"{prefix}x_mean" in frame else "x"].to_numpy(float)
    y = frame[f"{prefix}y_mean" if f"{prefix}y_mean" in frame else "y"].to_numpy(float)
    try:
        rms, n = emt.collapse_quality(x, y, x_max)
    except ValueError:
        return dict(rms=None, n=0)
    return dict(rms=rms, n=n)


def collapse_states(groups, Pi0, E0, Z_iso=Z_ISO):
    """x, y of every individual state of the runs (for the per-state collapse quality)."""
    rows = []
    for (alpha, n), runs in groups.items():
        for r in runs:
            d = derived(r.ds, Pi0, E0, Z_iso)
            rows.append(pd.DataFrame({"alpha": alpha, "N": n, "run_id": r.run_id,
                                      "branch": d["branch"].values.astype(str),
                                      "phi": d["phi"].values, "x": d["x"].values,
                                      "y": d["y"].values}))
    return _concat(rows)


# --- force law ---------------------------------------------------------------------------------

def force_law_frame(alpha=0.1, r_min=None, r_max=None, n=1201):
    """f(r), U(r), s(r) and the regime of each r for the schematic of seed Fig. 2.

    Regimes (DESIGN.md): (i) repulsive r < (1 - 2 alpha), (ii) stabilising attractive
    (1 - 2 alpha) <= r < (1 - alpha), (iii) locally destabilising (1 - alpha) <= r < 1,
    "none" beyond the cutoff l_c = 1.  The kinks are included as grid points.
    """
    import engine
    r_min = max(0.0, 1.0 - 3.5 * alpha) if r_min is None else r_min  # (distances are >= 0)
    r_max = 1.0 + 1.0 * alpha if r_max is None else r_max
    r = np.union1d(np.linspace(r_min, r_max, n), [1 - 2 * alpha, 1 - alpha, 1.0])
    r = r[(r >= r_min) & (r <= r_max)]
    f = np.asarray(engine.pair_force(r, alpha), float)
    U = np.asarray(engine.pair_energy(r, alpha), float)
    s = np.asarray(engine.stiffness_sign(r, alpha), float)
    regime = np.where(r < 1 - 2 * alpha, "i", np.where(r < 1 - alpha, "ii",
                                                       np.where(r < 1.0, "iii", "none")))
    return pd.DataFrame({"alpha": alpha, "r": r, "f": f, "U": U, "s": s, "regime": regime})


# --- vDOS, area S, g(r) ------------------------------------------------------------------------

def has_block(run, dim):
    return dim in run.ds.dims and run.ds.sizes[dim] > 0


def _spectrum_exists(ds):
    """Per vdos_state: has the spectrum vibrational modes? A state without a contact network
    is stored with D = 0, S = 0 and n_modes_M = 0 (``engine.spectra``): no spectrum, which the
    seed means leave out rather than average in as zeros."""
    if "n_modes_M" not in ds:
        return np.ones(ds.sizes["vdos_state"], bool)
    return np.asarray(ds["n_modes_M"].values, int).reshape(-1) > 0


def vdos_frame(groups):
    """Seed mean of the vDOS at equal (branch, phi) over the seeds whose state has a spectrum
    (``_spectrum_exists``): ``alpha, N, branch, phi, omega, D_M_mean, D_M_sem, D_Mun_mean,
    D_Mun_sem, n`` (seeds with a spectrum; the means are NaN where none has one).  Empty
    without vdos blocks."""
    rows = []
    for (alpha, n), runs in groups.items():
        for r in runs:
            if not has_block(r, "vdos_state"):
                continue
            ds = r.ds
            exists = _spectrum_exists(ds)
            for k in range(ds.sizes["vdos_state"]):
                v = ds.isel(vdos_state=k)
                D = {m: np.where(exists[k], v[m].values, np.nan) for m in ("D_M", "D_Mun")}
                rows.append(pd.DataFrame({
                    "alpha": alpha, "N": n, "branch": str(v["vdos_branch"].values),
                    "phi": round(float(v["vdos_phi"].values), 10), "run_id": r.run_id,
                    "omega": ds["omega"].values, **D}))
    if not rows:
        return pd.DataFrame()
    t = pd.concat(rows, ignore_index=True)
    g = t.groupby(["alpha", "N", "branch", "phi", "omega"], sort=True)
    out = g["D_M"].count().rename("n").reset_index()
    for v in ("D_M", "D_Mun"):
        out[f"{v}_mean"] = g[v].mean().values
        out[f"{v}_sem"] = g[v].sem(ddof=1).values
    return out[["alpha", "N", "branch", "phi", "omega", "D_M_mean", "D_M_sem", "D_Mun_mean",
                "D_Mun_sem", "n"]]


def area_frame(groups):
    """Seed mean of the area S, its bin-free value S_modes, and of p and Z at the vDOS states,
    over the seeds whose state has a spectrum (``_spectrum_exists``): ``alpha, N, branch, phi,
    S_mean, S_sem, S_modes_mean, S_modes_sem, p_mean, p_sem, Z_mean, Z_sem, n`` (n: seeds with
    a spectrum; NaN means where none has one).  Empty without vdos blocks."""
    rows = []
    for (alpha, n), runs in groups.items():
        for r in runs:
            if not has_block(r, "vdos_state") or "S" not in r.ds:
                continue
            ds = r.ds
            idx = ds["vdos_index"].values.astype(int)
            # (the seeds without a spectrum: NaN, so that every mean is over the same seeds)
            exists = _spectrum_exists(ds)
            S_modes = ds["S_modes"].values if "S_modes" in ds else np.full(exists.shape, np.nan)
            values = {"S": ds["S"].values, "S_modes": S_modes, "p": ds["p"].values[idx],
                      "Z": ds["Z"].values[idx]}
            rows.append(pd.DataFrame({
                "alpha": alpha, "N": n, "branch": ds["vdos_branch"].values.astype(str),
                "phi": np.round(ds["vdos_phi"].values.astype(float), 10), "run_id": r.run_id,
                **{k: np.where(exists, v.astype(float), np.nan) for k, v in values.items()}}))
    if not rows:
        return pd.DataFrame()
    t = pd.concat(rows, ignore_index=True)
    g = t.groupby(["alpha", "N", "branch", "phi"], sort=True)
    out = g["S"].count().rename("n").reset_index()
    for v in ("S", "S_modes", "p", "Z"):
        out[f"{v}_mean"] = g[v].mean().values
        out[f"{v}_sem"] = g[v].sem(ddof=1).values
    return out


def gr_frame(groups):
    """Seed mean of g(r) at equal (branch, phi): ``alpha, N, branch, phi, r, gr_mean, gr_sem,
    n, r_repulsive, r_stabilising, r_cutoff``.  Empty without gr blocks."""
    rows = []
    for (alpha, n), runs in groups.items():
        for r in runs:
            if not has_block(r, "gr_state"):
                continue
            ds = r.ds
            # on the gr variable; on the dataset in files written before 2026-12-21
            bounds = {k: float(ds["gr"].attrs.get(k, ds.attrs.get(k, default))) for k, default in
                      (("r_repulsive", 1 - 2 * alpha), ("r_stabilising", 1 - alpha),
                       ("r_cutoff", 1.0))}
            for k in range(ds.sizes["gr_state"]):
                v = ds.isel(gr_state=k)
                rows.append(pd.DataFrame({
                    "alpha": alpha, "N": n, "branch": str(v["gr_branch"].values),
                    "phi": round(float(v["gr_phi"].values), 10), "run_id": r.run_id,
                    "r": ds["r"].values, "gr": v["gr"].values, **bounds}))
    if not rows:
        return pd.DataFrame()
    t = pd.concat(rows, ignore_index=True)
    keys = ["alpha", "N", "branch", "phi", "r"]
    g = t.groupby(keys, sort=True)
    out = g.size().rename("n").reset_index()
    out["gr_mean"] = g["gr"].mean().values
    out["gr_sem"] = g["gr"].sem(ddof=1).values
    for k in ("r_repulsive", "r_stabilising", "r_cutoff"):
        out[k] = g[k].first().values
    return out[keys + ["gr_mean", "gr_sem", "n", "r_repulsive", "r_stabilising", "r_cutoff"]]
