"""Hysteresis of one run: branches, the zero-pressure packing fraction, loop areas, seed means.

All functions act on a run dataset as described in DESIGN.md ("Run dataset"): dimension
``state`` in protocol order, coordinates ``branch`` ("compression"/"decompression") and
``phi`` on ``state``, data variables ``p``, ``G``, ``Z`` with NaN where not measured.
States where the requested variable is NaN are dropped: ``phi_p0`` looks only at the measured
states, and ``loop_area`` and ``seed_average`` interpolate linearly between the measured states
on either side of a gap. States without a contact network (``n_contacts == 0``) have zero
pressure in ``phi_p0`` and ``loop_area`` (``static_pressure``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

BRANCHES = ("compression", "decompression")
P_TOL = 1e-7
"""The seed's zero-pressure tolerance p_tol/E."""


def zero_pressure_mask(p, p_tol=P_TOL):
    """True where the pressure counts as zero, |p| < p_tol (the seed's criterion).

    Works on numpy arrays and xarray objects alike; NaN gives False.
    """
    return np.abs(p) < p_tol


def branch_view(ds: xr.Dataset, branch: str) -> xr.Dataset:
    """The states of one branch, sorted by phi (stable sort: ties keep protocol order).

    Raises
    ------
    ValueError
        If ``branch`` is not one of :data:`BRANCHES` or the run has no state on it.
    """
    if branch not in BRANCHES:
        raise ValueError(f"branch must be one of {BRANCHES}, got {branch!r}")
    on = np.flatnonzero(ds["branch"].values == branch)
    if on.size == 0:
        raise ValueError(f"the run has no state on the {branch} branch")
    sub = ds.isel(state=on)
    return sub.isel(state=np.argsort(sub["phi"].values, kind="stable"))


def _curve(ds, var, branch):
    """(phi, values) of var on a branch, sorted by phi, NaN states dropped."""
    sub = branch_view(ds, branch)
    phi = np.asarray(sub["phi"].values, dtype=float)
    val = np.asarray(sub[var].values, dtype=float)
    ok = np.isfinite(phi) & np.isfinite(val)
    return phi[ok], val[ok]


def phi_p0(ds: xr.Dataset, branch: str, p_tol=P_TOL) -> float:
    """Packing fraction at which the pressure vanishes on a branch.

    Definition (the same on both branches).  Sort the branch by phi and take the
    contiguous run of highest-phi states with p >= p_tol: the jammed states (on
    compression those after jamming, on decompression those before the pressure is lost).
    phi_p0 is where the piecewise-linear p(phi) crosses the level p_tol between the lowest
    of those states, (phi_a, p_a), and the state just below it in phi, (phi_b, p_b < p_tol):

        phi_p0 = phi_b + (p_tol - p_b) (phi_a - phi_b) / (p_a - p_b).

    * Compression, repulsive or cohesive: the state below is at zero pressure
      (|p_b| < p_tol) or in tension (p_b <= -p_tol); phi_p0 is where p rises above the
      zero-pressure band, within one phi step of the last unjammed state. Since p jumps
      across the band between two states, phi_p0 lies close to phi_b: up to one step below
      the jamming point, where the cohesive decompression crossing below is resolved.
    * Decompression: going down in phi, the first state that has lost positive pressure.
      For repulsive runs it has |p| < p_tol (unjamming); for cohesive runs p typically goes
      negative, and the crossing is that of p through (practically) zero: level p_tol
      instead of 0 shifts it by p_tol / |dp/dphi|, far below a phi step.

    States without a non-rattler contact network (``n_contacts == 0``, when the dataset has
    that variable) are granular-gas states whose pressure is purely kinetic; they count as
    zero pressure.

    The level p_tol rather than 0 is used because states with |p| < p_tol count as zero
    pressure: p(phi) need not cross 0 between an unjammed and a jammed state.  Using only
    the contiguous top run makes the result insensitive to an isolated state with
    p >= p_tol in the dilute regime (e.g. incompletely relaxed) below the jamming point.

    Returns
    -------
    float
        phi_p0, or NaN when the branch has no such crossing: its highest-phi state has
        p < p_tol (it never jammed), or every state has p >= p_tol (it never reached zero
        pressure, e.g. a decompression stopped early or a pressure-controlled run).  NaN
        here is a result "not found", not a numerical failure.
    """
    phi, p = _curve(static_pressure(ds), "p", branch)
    if phi.size == 0:
        raise ValueError(f"no finite pressure on the {branch} branch")
    below = np.flatnonzero(p < p_tol)
    if p[-1] < p_tol or below.size == 0:
        return float("nan")
    b = int(below[-1])
    a = b + 1
    return float(phi[b] + (p_tol - p[b]) * (phi[a] - phi[b]) / (p[a] - p[b]))


def static_pressure(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` with p = 0 at the states without a non-rattler contact network
    (``n_contacts == 0``, when the dataset has that variable): a granular gas, whose only
    pressure is kinetic (the seed's states are at rest)."""
    if "n_contacts" not in ds:
        return ds
    return ds.assign(p=ds["p"].where(ds["n_contacts"] > 0, 0.0))


def loop_area(ds: xr.Dataset, var: str = "p") -> float:
    """Signed area between the compression and decompression curves of var(phi).

    A = integral over the common phi range of [var_compression(phi) - var_decompression(phi)]
    dphi, positive when the compression curve lies above the decompression curve (as p
    does for cohesive runs, whose decompression pressure drops below the compression one).
    Both curves are linearly interpolated between their measured states (NaN states
    dropped) onto the union of their phi values in the common range, and integrated by the
    trapezoid rule, which is exact for the piecewise-linear curves. For p the granular-gas
    states count as zero pressure (``static_pressure``), as in ``phi_p0``.

    Raises
    ------
    ValueError
        If the two branches share no phi interval.
    """
    if var == "p":
        ds = static_pressure(ds)
    curves = [_curve(ds, var, b) for b in BRANCHES]
    if any(phi.size < 2 for phi, _ in curves):
        raise ValueError(f"loop_area: each branch needs at least 2 finite {var} states")
    lo = max(phi[0] for phi, _ in curves)
    hi = min(phi[-1] for phi, _ in curves)
    if not hi > lo:
        raise ValueError(f"loop_area: the branches of {var} share no phi range")
    grid = np.union1d(*(phi[(phi >= lo) & (phi <= hi)] for phi, _ in curves))
    grid = np.union1d(grid, [lo, hi])
    (pc, vc), (pd, vd) = curves
    diff = np.interp(grid, pc, vc) - np.interp(grid, pd, vd)
    return float(np.trapezoid(diff, grid))


def loop_summary(ds: xr.Dataset, p_tol=P_TOL) -> dict:
    """phi_p0 on each branch and the p and G loop areas of one run (NaN where undefined):
    keys ``phi_p0_compression``, ``phi_p0_decompression``, ``loop_p``, ``loop_G``."""
    out = {f"phi_p0_{b}": phi_p0(ds, b, p_tol) for b in BRANCHES}
    for v in ("p", "G"):
        try:
            out[f"loop_{v}"] = loop_area(ds, v)
        except ValueError:
            out[f"loop_{v}"] = float("nan")
    return out


def seed_average(datasets: Sequence[xr.Dataset], var: str, branch: str, phi_grid=None) -> xr.Dataset:
    """Mean and standard error of var over runs (seeds) on a common phi grid.

    Each run's branch (NaN states dropped) is linearly interpolated onto ``phi_grid`` only
    within its own phi range; outside it the run does not contribute.

    Parameters
    ----------
    datasets : sequence of xarray.Dataset
        Run datasets, typically the seeds of one (alpha, N, protocol).
    var : str
        Data variable, e.g. "p", "G", "Z".
    branch : str
        "compression" or "decompression".
    phi_grid : array_like, optional
        Default: the sorted union of the runs' phi values on the branch.

    Returns
    -------
    xarray.Dataset
        On dimension ``phi``: ``<var>_mean``, ``<var>_sem`` (sample standard deviation with
        ddof=1 over sqrt(n)) and ``n`` (runs contributing).  ``<var>_mean`` is NaN where
        n = 0 and ``<var>_sem`` where n < 2: there is nothing to average there.
    """
    if len(datasets) == 0:
        raise ValueError("seed_average: no datasets")
    curves = [_curve(ds, var, branch) for ds in datasets]
    if phi_grid is None:
        phi_grid = np.unique(np.concatenate([phi for phi, _ in curves]))
    phi_grid = np.asarray(phi_grid, dtype=float)
    values = np.full((len(curves), phi_grid.size), np.nan)
    for row, (phi, val) in zip(values, curves):
        if phi.size:
            inside = (phi_grid >= phi[0]) & (phi_grid <= phi[-1])
            row[inside] = np.interp(phi_grid[inside], phi, val)
    n = np.sum(np.isfinite(values), axis=0)
    total = np.nansum(values, axis=0)
    mean = np.divide(total, n, out=np.full(phi_grid.size, np.nan), where=n > 0)
    sq = np.nansum((values - np.where(n > 0, mean, 0.0)) ** 2, axis=0)
    sem = np.sqrt(np.divide(sq, n * (n - 1.0), out=np.full(phi_grid.size, np.nan), where=n > 1))
    attrs = dict(datasets[0][var].attrs)
    units = {"units": attrs["units"]} if "units" in attrs else {}
    name = attrs.get("long_name", var)
    return xr.Dataset(
        {
            f"{var}_mean": ("phi", mean, {**units, "long_name": f"seed mean of {name}"}),
            f"{var}_sem": ("phi", sem, {**units, "long_name": f"standard error of {name}"}),
            "n": ("phi", n.astype(np.int64), {"long_name": "number of runs contributing"}),
        },
        coords={"phi": ("phi", phi_grid, {"long_name": "packing fraction"})},
        attrs={"branch": branch, "var": var, "n_runs": len(datasets)},
    )
