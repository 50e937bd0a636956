"""The catalog of stored runs: a table to search, and the runs as labelled datasets.

>>> cat = open_catalog("results")
>>> cat.search(alpha=0.001, N=[256, 1024], seed=slice(1, 4), protocol="phi")
>>> ds = cat.search(protocol="phi").to_dataset(vars=["p", "G", "Z"])   # lazy, dask-backed
>>> ds.p.sel(branch="compression").mean("seed")

The catalog only reads files; it never runs the engine.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from . import grid
from . import index as idx
from . import records as rec

#: Parameter columns shown first (and used first as dimensions), in this order.
LEADING_PARAMETERS = ("protocol", "alpha", "N", "seed")
#: Status priority when one run id has several files in a sweep (a stale failure record
#: beside a finished run, say): the first status found wins.
STATUS_PRIORITY = (rec.COMPLETE, rec.CORRUPT, rec.FAILED)
#: pandas >= 3 has a string dtype whose missing value is NaN; before, dtype=str turns None
#: into "None", so strings with gaps stay object there.
_PANDAS_STR_DTYPE = int(pd.__version__.split(".")[0]) >= 3


class RunUnavailableError(LookupError):
    """A run is in the catalog but has no loadable data (it failed, or its file is corrupt)."""


def open_catalog(results_dir="results") -> Catalog:
    """Open the catalog of a results directory, bringing its index up to date first.

    Parameters
    ----------
    results_dir : path-like
        The directory holding ``<sweep>/runs/<run_id>.nc`` (default ``./results``).

    Returns
    -------
    Catalog
        Every stored run; new or changed files are read, unchanged ones come from the index
        (see :mod:`catalog.index` for the freshness rule).
    """
    return Catalog(_frame(idx.update_index(results_dir), results_dir), results_dir)


def rebuild_index(results_dir="results") -> Catalog:
    """Read every run file again, rewrite the index, and return the fresh catalog."""
    return Catalog(_frame(idx.update_index(results_dir, rebuild=True), results_dir), results_dir)


class Catalog:
    """A selection of stored runs.

    Parameters
    ----------
    df : pandas.DataFrame
        One row per run (see :attr:`df`).
    results_dir : path-like
        The results directory the runs come from.
    """

    def __init__(self, df: pd.DataFrame, results_dir):
        self._df = df.reset_index(drop=True)
        self.results_dir = Path(results_dir)

    @property
    def df(self) -> pd.DataFrame:
        """One row per run: ``run_id, sweep, status, in_plan``, every RunSpec field, ``n_states,
        total_wall_time, error, path`` and the provenance attributes. A copy.

        ``in_plan``: the run is one of its sweep's plan.json (the sweep file as last run; True
        where there is none). A run file left from an earlier version of an edited sweep file
        is False: ``.search(in_plan=True)`` leaves such runs out, as ``jamsweep figures`` and
        ``status`` do."""
        return self._df.copy()

    @property
    def run_ids(self) -> list[str]:
        """The run ids, in table order, each once (a run shared between sweeps has one id)."""
        return list(dict.fromkeys(self._df["run_id"].tolist()))

    def __len__(self) -> int:
        return len(self._df)

    def __repr__(self) -> str:
        df = self._df
        counts = df["status"].value_counts() if len(df) else pd.Series(dtype=int)
        status = ", ".join(f"{counts[s]} {s}" for s in (rec.COMPLETE, rec.FAILED, rec.CORRUPT)
                           if s in counts)
        runs = f"{len(df)} run{'s' if len(df) != 1 else ''}"
        lines = [f"<jamsweep Catalog of {self.results_dir}: {runs}"
                 + (f" ({status})" if status else "")]
        if len(df):
            sweeps = df["sweep"].value_counts().sort_index()
            lines.append("  sweep     " + ", ".join(f"{s} ({n})" for s, n in sweeps.items()))
            for col in _parameter_columns(df):
                values = df[col].dropna().unique()
                if col in LEADING_PARAMETERS or len(values) > 1:
                    lines.append(f"  {col:<9} {_summary(values)}")
        return "\n".join(lines) + ">"

    def search(self, **criteria) -> Catalog:
        """The runs matching every criterion.

        Parameters
        ----------
        **criteria
            ``column=value`` pairs, all of which must hold:

            - a scalar: equality (exact; use a range for floats you computed);
            - a list, tuple, set or array: membership;
            - ``slice(lo, hi)``: ``lo <= value <= hi``, inclusive; either end may be None;
            - a callable: called with the column (a pandas Series), it returns a boolean
              mask; if it raises or does not return one, it is applied to each value.

        Returns
        -------
        Catalog
            The narrower selection. Missing values never match.

        Raises
        ------
        KeyError
            For an unknown column, naming it and the available ones.
        """
        mask = pd.Series(True, index=self._df.index)
        for column, criterion in criteria.items():
            if column not in self._df.columns:
                raise KeyError(f"unknown column {column!r}; available columns: "
                               f"{', '.join(map(str, self._df.columns))}")
            mask &= _match(self._df[column], criterion)
        return Catalog(self._df[mask.to_numpy(dtype=bool)], self.results_dir)

    def load(self, run_id: str, sweep: str | None = None, **open_kwargs) -> xr.Dataset:
        """One run's dataset, as ``xarray.open_dataset`` opens it (lazily).

        Parameters
        ----------
        run_id : str
        sweep : str, optional
            Which sweep's copy to open. Without it, a run stored in several sweeps (shared
            between them, the same RunSpec) opens from the first sweep that holds it complete.
        **open_kwargs
            Passed to ``xarray.open_dataset`` (``chunks={}`` for dask, say).

        Raises
        ------
        KeyError
            Unknown run id.
        RunUnavailableError
            The run failed, or its file is corrupt (now or since it was indexed).
        """
        rows = self._df[self._df["run_id"] == run_id]
        if sweep is not None:
            rows = rows[rows["sweep"] == sweep]
        where = f" in sweep {sweep!r}" if sweep is not None else ""
        if rows.empty:
            raise KeyError(f"unknown run id {run_id!r}{where}; this catalog has {len(self)} runs")
        if len(rows) > 1:  # the same run id is the same RunSpec: any complete copy will do
            complete = rows[rows["status"] == rec.COMPLETE]
            rows = complete if len(complete) else rows
        row = rows.iloc[0]
        if row["status"] != rec.COMPLETE:
            raise RunUnavailableError(_unavailable(row))
        path = Path(row["path"])
        _check_unchanged(row, path)
        open_kwargs.setdefault("engine", "netcdf4")
        return xr.open_dataset(path, **open_kwargs)

    def to_dataset(self, vars: Sequence[str] | None = None, dims: Sequence[str] | None = None,
                   digits: int = grid.GRID_DIGITS) -> xr.Dataset:
        """The selected complete runs as one lazily loaded, labelled dataset.

        Parameters
        ----------
        vars : sequence of str, optional
            Data variables to include; default every per-state variable.
        dims : sequence of str, optional
            Catalog columns that become dimensions. Default: every RunSpec field whose value
            varies among the selected complete runs, ``protocol, alpha, N, seed`` first and
            the others in alphabetical order. A field named like a per-state variable
            (``relax_time``, the RunSpec's T_R, against the relaxation time each state used)
            becomes the dimension ``spec_<name>``, since one name cannot be both.
        digits : int
            Significant digits to which the grid coordinate is rounded before runs are
            aligned (see :mod:`catalog.grid`).

        Returns
        -------
        xarray.Dataset
            Dask-backed, dimensions ``(*dims, branch, phi)`` (``p_target`` instead of ``phi``
            for the pressure protocol) on the union of the runs' grids, NaN where a run lacks
            a state or a combination was not run; a ``run_id`` coordinate on ``dims``;
            the RunSpec fields common to all runs as attributes. A run stored in several
            sweeps (shared between them) counts once, unless ``dims`` has ``sweep``.

        Raises
        ------
        ValueError
            No complete run selected; runs of both protocols; or two runs with the same
            values of ``dims``.
        """
        runs = self._df[self._df["status"] == rec.COMPLETE]
        if runs.empty:
            counts = self._df["status"].value_counts().to_dict()
            raise ValueError(f"no complete run in this selection ({counts or 'empty'})")
        # (a run is one run id: a failed copy in one sweep of a run complete in another is
        # not left out)
        other = self._df[~self._df["run_id"].isin(runs["run_id"])].drop_duplicates("run_id")
        if len(other):
            counts = ", ".join(f"{n} {k}" for k, n in other["status"].value_counts().items())
            n_all = self._df["run_id"].nunique()
            warnings.warn(f"to_dataset: {len(other)} of {n_all} selected runs are not complete "
                          f"and are left out ({counts}); .search(status='complete') selects the "
                          "complete ones only", stacklevel=2)
        protocols = sorted(runs["protocol"].astype(str).unique())
        if len(protocols) > 1:
            raise ValueError(
                f"the selection mixes protocols {protocols}: φ-protocol runs live on a phi grid "
                "and pressure-protocol runs on a p_target grid, which cannot be shared. "
                "Select one first, e.g. .search(protocol='phi').to_dataset()")
        dims = _varying(runs) if dims is None else ([dims] if isinstance(dims, str) else list(dims))
        unknown = [d for d in dims if d not in runs.columns]
        if unknown:
            raise KeyError(f"unknown columns {unknown}; available columns: "
                           f"{', '.join(map(str, runs.columns))}")
        if "sweep" not in dims:  # a run shared between sweeps is one run
            runs = runs.drop_duplicates("run_id")
        _check_unique(runs, dims)
        labels = runs[["run_id", *dims]].reset_index(drop=True).rename(
            columns={d: f"spec_{d}" for d in dims if d in rec.STATE_VARS})
        attrs = _common_attrs(runs, dims)
        return grid.combine_runs(runs["path"].tolist(), labels, protocols[0],
                                 vars=vars, digits=digits, attrs=attrs)


def planned_run_ids(results_dir, sweep) -> set[str] | None:
    """The run ids that ``<sweep>/plan.json`` lists (``jamsweep run`` writes it: the runs of the
    sweep file as last run), or None where there is no readable plan.json; an empty set where
    it lists none."""
    import json
    try:
        plan = json.loads((Path(results_dir) / sweep / "plan.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    listed = plan.get("runs") if isinstance(plan, dict) else None
    return ({x["run_id"] for x in listed if isinstance(x, dict) and "run_id" in x}
            if isinstance(listed, list) else set())


def _frame(records: list[dict], results_dir) -> pd.DataFrame:
    """The catalog table: one row per (sweep, run id), typed columns in a fixed order."""
    root = Path(results_dir).resolve()
    best: dict[tuple[str, str], dict] = {}
    for record in records:
        key = (record["sweep"], record["run_id"])
        old = best.get(key)
        if old is None or (STATUS_PRIORITY.index(record["status"])
                           < STATUS_PRIORITY.index(old["status"])):
            best[key] = record
    rows, planned = [], {}
    for record in best.values():
        row = {k: v for k, v in record.items() if k not in rec.HIDDEN_KEYS}
        row["path"] = str(root / record["file"])
        sweep = record["sweep"]
        if sweep not in planned:
            planned[sweep] = planned_run_ids(root, sweep) or None  # (none listed: all count)
        row["in_plan"] = planned[sweep] is None or record["run_id"] in planned[sweep]
        rows.append(row)
    names = list(dict.fromkeys(k for row in rows for k in row))
    if rows:  # (a field no run sets is still a column, all missing)
        names += sorted(rec.OPTIONAL_NUMBERS - set(names))
    params = [c for c in LEADING_PARAMETERS if c in names] + sorted(
        c for c in names if c not in rec.NON_PARAMETER_COLUMNS and c not in LEADING_PARAMETERS)
    order = (["run_id", "sweep", "status", "in_plan"] + params
             + ["n_states", "total_wall_time", "error", "path"]
             + [c for c in rec.PROVENANCE_COLUMNS if c in names])
    order += [c for c in names if c not in order]
    df = pd.DataFrame({c: _column([row.get(c) for row in rows], c in rec.OPTIONAL_NUMBERS)
                       for c in order})
    if len(df):
        df = df.sort_values(["sweep", "run_id"], kind="stable").reset_index(drop=True)
    return df


def _column(values: list, number: bool = False) -> pd.Series:
    """A typed column from plain Python values, None meaning missing (``number``: a numeric
    column even when every value is missing)."""
    real = [v for v in values if not rec.is_missing(v)]
    if number and not real:
        return pd.Series([np.nan] * len(values), dtype="float64")
    full = len(real) == len(values)
    if real and all(isinstance(v, bool) for v in real):
        return pd.Series(values, dtype=bool if full else "boolean")
    if real and all(isinstance(v, int) and not isinstance(v, bool) for v in real):
        return pd.Series(values, dtype="int64" if full else "Int64")
    if real and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in real):
        return pd.Series([np.nan if v is None else v for v in values], dtype="float64")
    values = [None if rec.is_missing(v) else v for v in values]
    if all(isinstance(v, str) for v in real) and (full or _PANDAS_STR_DTYPE):
        return pd.Series(values, dtype="str" if _PANDAS_STR_DTYPE else object)
    return pd.Series(values, dtype=object)


def _parameter_columns(df: pd.DataFrame) -> list[str]:
    return [c for c in df.columns if c not in rec.NON_PARAMETER_COLUMNS]


def _varying(runs: pd.DataFrame) -> list[str]:
    return [c for c in _parameter_columns(runs)
            if runs[c].notna().any() and runs[c].nunique(dropna=False) > 1]


def _check_unique(runs: pd.DataFrame, dims: list[str]) -> None:
    """Raise if two runs would land on the same cell of the dims grid."""
    if not dims:
        if len(runs) < 2:
            return
        clash = runs
    else:
        keys = runs[dims].astype(str)
        dup = keys.duplicated(keep=False)
        if not dup.any():
            return
        clash = runs[(keys == keys[dup].iloc[0]).all(axis=1)]
    first = clash.iloc[0]
    differ = [c for c in ["sweep", *_parameter_columns(clash)] if clash[c].astype(str).nunique() > 1]
    raise ValueError(
        f"runs {', '.join(clash['run_id'].astype(str))} share "
        + (", ".join(f"{d}={first[d]!r}" for d in dims) if dims else "every parameter")
        + f" (they differ in {differ or 'nothing but their files'}); narrow the selection "
        "with search(...) or pass dims=[...] including a column that tells them apart")


def _common_attrs(runs: pd.DataFrame, dims: list[str]) -> dict:
    attrs = {}
    for col in ["sweep", *_parameter_columns(runs)]:
        if col in dims:
            continue
        values = runs[col].dropna().unique()
        if len(values) == 1 and runs[col].notna().all():
            value = values[0]
            attrs[col] = value.item() if isinstance(value, np.generic) else value
    return attrs


def _check_kind(column: pd.Series, criterion):
    """A string criterion on a numeric column matched nothing, silently (alpha='0.01')."""
    if isinstance(criterion, slice):
        values = [criterion.start, criterion.stop]
    elif isinstance(criterion, (list, tuple, set, frozenset, np.ndarray, pd.Index, pd.Series)):
        values = list(criterion)
    else:
        values = [criterion]
    if (pd.api.types.is_numeric_dtype(column) and not pd.api.types.is_bool_dtype(column)
            and any(isinstance(v, str) for v in values)):
        raise TypeError(f"{column.name} holds numbers; {criterion!r} has a string: give numbers "
                        f"({column.name}=0.01, not {column.name}='0.01'; None matches a missing "
                        "value)")


def _match(column: pd.Series, criterion) -> pd.Series:
    if not callable(criterion):
        _check_kind(column, criterion)
    if isinstance(criterion, slice):
        if criterion.step is not None:
            raise ValueError("a range is slice(lo, hi); a step has no meaning here")
        mask = pd.Series(True, index=column.index)
        if criterion.start is not None:
            mask &= column >= criterion.start
        if criterion.stop is not None:
            mask &= column <= criterion.stop
        return _as_mask(mask)
    if callable(criterion):
        return _predicate(column, criterion)
    if isinstance(criterion, (list, tuple, set, frozenset, np.ndarray, pd.Index, pd.Series)):
        values = list(criterion)
        mask = column.isin([v for v in values if not rec.is_missing(v)])
        if any(rec.is_missing(v) for v in values):
            mask |= column.isna()
        return _as_mask(mask)
    if rec.is_missing(criterion):
        return column.isna()
    return _as_mask(column == criterion)


def _predicate(column: pd.Series, func: Callable) -> pd.Series:
    try:
        result = func(column)
    except Exception:
        result = None
    if isinstance(result, (pd.Series, np.ndarray)) and len(result) == len(column):
        try:
            return _as_mask(pd.Series(np.asarray(result), index=column.index))
        except (TypeError, ValueError):
            pass
    return _as_mask(column.map(lambda v: bool(func(v)) if not rec.is_missing(v) else False))


def _as_mask(mask: pd.Series) -> pd.Series:
    """A plain bool Series, missing (NA) meaning False."""
    if mask.dtype == bool:
        return mask
    return mask.astype("boolean").fillna(False).astype(bool)


def _summary(values, limit: int = 6) -> str:
    try:
        values = sorted(values)
    except TypeError:
        values = list(values)
    shown = ", ".join(str(v.item() if isinstance(v, np.generic) else v) for v in values[:limit])
    return shown + (f", … ({len(values)} values)" if len(values) > limit else "")


def _unavailable(row: pd.Series) -> str:
    what = "failed" if row["status"] == rec.FAILED else "is corrupt"
    return (f"run {row['run_id']!r} (sweep {row['sweep']!r}) {what}: {row['error']}"
            + (f" [{row['path']}]" if row["status"] == rec.CORRUPT else ""))


def _check_unchanged(row: pd.Series, path: Path) -> None:
    """Check the run file again (it may have changed since it was indexed); raise if bad."""
    results = path.parents[2]
    relpath = path.relative_to(results).as_posix()
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise FileNotFoundError(f"run {row['run_id']!r}: {path} has gone since the catalog "
                                "was opened; open it again") from None
    record = rec.read_record(path, relpath, row["sweep"], stat)
    if record["status"] != rec.COMPLETE:
        raise RunUnavailableError(_unavailable(pd.Series({**row.to_dict(), **record})))
