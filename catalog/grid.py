"""Runs -> one labelled, lazily loaded dataset on a common state grid.

Each run's ``state`` dimension is replaced by two: ``branch`` ("compression",
"decompression") and the protocol's control parameter, ``phi`` for the φ protocol and
``p_target`` for the pressure protocol (where the measured ``phi`` becomes a data variable).
The grid is the union of every run's values; a run that lacks a state has NaN there. The
runs are laid out on one dimension per run label (α, N, seed, ...), NaN for a combination
that was not run.

Alignment rule
--------------
Runs compute their grid values in floating point (φ from the box length, or accumulated
steps of Δφ), so the same nominal φ differs by round-off between runs. Grid values are
therefore rounded to ``GRID_DIGITS`` = 10 significant decimal digits before they are matched.
Round-off (≲1e-12 relative even after thousands of accumulated steps) is far below that
resolution, while any grid step down to ~1e-9 relative stays distinct; a run whose states
still collide after rounding raises ``ValueError`` instead of being merged. The dataset's
``phi`` (``p_target``) coordinate holds the rounded values.

Types: per-state variables become float64 so that a missing state can be NaN
(``converged`` is 1.0/0.0/NaN, ``n_rattlers`` a float count).

Laziness
--------
Building the dataset reads only each run's state labels (``branch`` and ``phi`` /
``p_target``). Every per-state variable is a dask array with one chunk per run, read by one
task per run that opens the file, checks that it is still the run that was indexed, and
places its states on the grid. Variables on other dimensions (``vdos``, ``gr``, ...) are
combined by xarray from files opened with ``chunks={}``, aligned by an outer join.
"""

from __future__ import annotations

import operator
import os
from collections.abc import Sequence

import dask.array as da
import numpy as np
import pandas as pd
import xarray as xr
from dask.base import tokenize
from dask.highlevelgraph import HighLevelGraph

from .records import BRANCHES, GRID_COORD, open_run

GRID_DIGITS = 10


def round_grid(values, digits: int = GRID_DIGITS) -> np.ndarray:
    """Round to ``digits`` significant decimal digits (correctly rounded, via the decimal form)."""
    return np.array([float(f"{float(v):.{digits - 1}e}") + 0.0 for v in np.ravel(values)])


def combine_runs(paths: Sequence, labels: pd.DataFrame, protocol: str,
                 vars: Sequence[str] | None = None, digits: int = GRID_DIGITS,
                 attrs: dict | None = None) -> xr.Dataset:
    """Lay runs out on one grid, lazily.

    Parameters
    ----------
    paths : sequence of path-like
        One netCDF file per run, all of the same ``protocol``.
    labels : pandas.DataFrame
        One row per path (same order): ``run_id`` and one column per run dimension.
        The label combinations must be unique.
    protocol : {"phi", "pressure"}
    vars : sequence of str, optional
        Data variables to keep; default every variable on the ``state`` dimension.
    digits : int
        Significant digits of the grid coordinate (see the module's alignment rule).
    attrs : dict, optional
        Attributes of the result.

    Returns
    -------
    xarray.Dataset
        Dimensions ``(*run dims, branch, phi | p_target)`` (and those of other blocks),
        dask-backed, with a ``run_id`` coordinate on the run dimensions ("" where a
        combination was not run).
    """
    key = GRID_COORD[protocol]
    paths = [str(p) for p in paths]
    run_ids = labels["run_id"].astype(str).tolist()
    dims = [c for c in labels.columns if c != "run_id"]
    heads = [_read_head(p, r, key, digits) for p, r in zip(paths, run_ids)]
    state_vars, other_vars = _select_vars(heads, vars, key)
    branches = sorted({b for h in heads for b in h["branch"]},
                      key=lambda b: (BRANCHES.index(b) if b in BRANCHES else len(BRANCHES), b))
    values = np.unique(np.concatenate([h["value"] for h in heads]))

    coords, cells = _run_cells(labels, dims)
    info = {n: h["vars"][n] for h in reversed(heads) for n in state_vars if n in h["vars"]}
    data = _state_arrays(paths, run_ids, state_vars, cells, branches, values, key, digits)
    out = xr.Dataset(
        {n: ((*dims, "branch", key), data[n], info[n]["attrs"]) for n in state_vars},
        coords={"branch": ("branch", np.array(branches, dtype=object)),
                key: (key, values, heads[0]["key_attrs"]), **coords})
    ids = np.where(cells >= 0, np.array(run_ids, dtype=object)[np.clip(cells, 0, None)], "")
    out = out.assign_coords(run_id=(dims, ids.astype(object)) if dims else ids.item())
    if other_vars:
        out = out.merge(_other_blocks(paths, other_vars, dims, cells))
    out.attrs = dict(attrs or {})
    out.attrs["grid_rounding"] = f"{key} rounded to {digits} significant digits"
    return out


def _read_head(path: str, run_id: str, key: str, digits: int) -> dict:
    """A run's state labels and the names, dimensions and attributes of its variables."""
    with open_run(path) as ds:
        _check_identity(ds, path, run_id)
        branch, value = _state_labels(ds, key, digits, run_id)
        return {
            "branch": branch, "value": value, "key_attrs": dict(ds[key].attrs),
            "vars": {n: {"dims": v.dims, "attrs": dict(v.attrs), "numeric": v.dtype.kind in "biuf"}
                     for n, v in ds.variables.items() if n not in ds.dims},
        }


def _check_identity(ds: xr.Dataset, path: str, run_id: str) -> None:
    if ds.attrs.get("run_id") != run_id:
        raise RuntimeError(f"{path} now holds run {ds.attrs.get('run_id')!r}, not {run_id!r}; "
                           "open the catalog again")


def _state_labels(ds: xr.Dataset, key: str, digits: int, run_id) -> tuple[np.ndarray, np.ndarray]:
    """The (branch, rounded grid value) of every state; raises if two states collide."""
    branch = np.asarray(ds["branch"].values).astype(str)
    value = round_grid(ds[key].values, digits)
    pairs = pd.MultiIndex.from_arrays([branch, value])
    if pairs.has_duplicates:
        dup = pairs[pairs.duplicated()][0]
        raise ValueError(
            f"run {run_id}: two states on branch {dup[0]!r} share {key} = {dup[1]!r} after "
            f"rounding to {digits} significant digits; pass a larger digits= to to_dataset")
    return branch, value


def _select_vars(heads: list[dict], vars, key: str) -> tuple[list[str], list[str]]:
    """(per-state variables, variables on other dimensions) to include."""
    on_state = {n for h in heads for n, v in h["vars"].items() if v["dims"] == ("state",)}
    on_state -= {"branch", key} | ({"phi"} if key == "phi" else set())
    present = {n for h in heads for n in h["vars"]} - {"branch", key}
    text = {n for h in heads for n, v in h["vars"].items() if n in on_state and not v["numeric"]}
    if vars is None:
        return sorted(on_state - text), []
    names = [vars] if isinstance(vars, str) else list(dict.fromkeys(vars))
    unknown = [v for v in names if v not in present]
    if unknown:
        raise KeyError(f"unknown variables {unknown}; the runs hold {sorted(present)}")
    if text & set(names):
        raise ValueError(f"per-state variables {sorted(text & set(names))} are not numeric and "
                         "cannot be placed on the grid; read them per run with Catalog.load")
    state = [n for n in names if n in on_state]
    if key != "phi" and "phi" not in state:
        state.append("phi")  # the measured φ of each pressure-protocol state
    return state, [n for n in names if n not in on_state]


def _run_cells(labels: pd.DataFrame, dims: list[str]) -> tuple[dict, np.ndarray]:
    """Coordinates of the run dimensions, and the run index in each cell (-1: not run)."""
    if not dims:
        if len(labels) != 1:
            raise ValueError("several runs but no dimension to tell them apart")
        return {}, np.zeros((), dtype=np.int64)
    coords, codes = {}, []
    for dim in dims:
        code, uniques = pd.factorize(labels[dim], sort=True, use_na_sentinel=False)
        codes.append(code)
        coords[dim] = (dim, _plain(uniques), {"long_name": f"RunSpec field {dim}"})
    cells = np.full(tuple(len(coords[d][1]) for d in dims), -1, dtype=np.int64)
    cells[tuple(codes)] = np.arange(len(labels))
    return coords, cells


def _state_arrays(paths, run_ids, names, cells, branches, values, key, digits) -> dict:
    """One dask array per variable, shape ``(*cells.shape, branch, key)``, a chunk per cell."""
    token = tokenize(paths, [_stamp(p) for p in paths], names, branches, values, digits)
    read = f"jamsweep-read-{token}"
    nd = cells.ndim
    grid_shape = (len(branches), len(values))
    layers = {read: {(read, i): (_read_run, paths[i], run_ids[i], tuple(names), tuple(branches),
                                 values, key, digits, nd)
                     for i in range(len(paths))}}
    deps = {read: set()}
    chunks = tuple((1,) * n for n in cells.shape) + ((grid_shape[0],), (grid_shape[1],))
    empty = (np.full, (1,) * nd + grid_shape, np.nan)
    arrays = {}
    for name in names:
        layer = f"{name}-{token}"
        layers[layer] = {
            (layer, *cell, 0, 0): (operator.getitem, (read, int(i)), name) if i >= 0 else empty
            for cell, i in np.ndenumerate(cells)}
        deps[layer] = {read}
        arrays[name] = layer
    graph = HighLevelGraph(layers, deps)
    meta = np.empty((0,) * (nd + 2), dtype=np.float64)
    return {n: da.Array(graph, layer, chunks=chunks, dtype=np.float64, meta=meta)
            for n, layer in arrays.items()}


def _stamp(path: str):
    try:
        st = os.stat(path)
        return st.st_size, st.st_mtime_ns, st.st_ino
    except OSError:
        return None


def _read_run(path, run_id, names, branches, values, key, digits, nd) -> dict[str, np.ndarray]:
    """Task: one run's per-state variables placed on the grid, NaN where it has no state."""
    with open_run(path) as ds:
        _check_identity(ds, path, run_id)
        branch, value = _state_labels(ds, key, digits, run_id)
        b = np.array([branches.index(x) for x in branch], dtype=np.int64)
        k = np.searchsorted(values, value)
        if len(k) and (k.max() >= len(values) or not np.array_equal(values[k], value)):
            raise RuntimeError(f"run {run_id}: {path} changed since the dataset was built; "
                               "build it again")
        out = {}
        for name in names:
            grid = np.full((len(branches), len(values)), np.nan)
            if name in ds.variables:
                grid[b, k] = np.asarray(ds[name].values, dtype=np.float64)
            out[name] = grid.reshape((1,) * nd + grid.shape)
        return out


def _other_blocks(paths, names, dims: list[str], cells) -> xr.Dataset:
    """Variables on their own dimensions, concatenated over runs and placed on the run grid."""
    runs = [xr.open_dataset(p, engine="netcdf4", chunks={}, decode_timedelta=False) for p in paths]
    parts = []
    for ds in runs:
        keep = [n for n in names if n in ds.variables]
        sub = ds[keep]
        sub = sub.drop_vars([c for c in sub.coords if "state" in sub[c].dims])
        parts.append(sub)
    combined = xr.concat(parts, dim="run", data_vars="all", coords="minimal", compat="override",
                         join="outer", fill_value=np.nan, combine_attrs="drop_conflicts")
    if not dims:
        return combined.isel(run=0, drop=True)
    out = combined.isel(run=xr.DataArray(np.clip(cells, 0, None), dims=dims))
    if (cells < 0).any():
        mask = xr.DataArray(cells >= 0, dims=dims)
        for name in out.data_vars:
            var = out[name]
            out[name] = (var.astype("float64") if var.dtype.kind in "biu" else var).where(mask)
    for var in out.variables.values():
        var.encoding = {}
    return out


def _plain(uniques: pd.Index) -> np.ndarray:
    """Index values as a plain numpy array (int, float, bool or object of str)."""
    values = uniques.to_numpy()
    if values.dtype != object:
        return values
    items = [None if pd.isna(v) else v for v in values]
    real = [v for v in items if v is not None]
    if real and all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool)
                    for v in real):
        if len(real) == len(items) and all(isinstance(v, (int, np.integer)) for v in real):
            return np.array(items, dtype=np.int64)
        return np.array([np.nan if v is None else v for v in items], dtype=np.float64)
    return np.array(items, dtype=object)
