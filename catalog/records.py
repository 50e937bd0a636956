"""One stored file -> one catalog record.

A *record* is a flat ``dict`` of JSON-friendly scalars describing one stored run file:
the run's identity (``run_id``, ``sweep``), its ``status``, every scalar RunSpec field found
in the file, and book-keeping (``file``, ``size``, ``mtime_ns``, ``ino``, ``error``,
``n_states``, ``total_wall_time``). Records are derived from the netCDF attributes (and the
``.error.json`` of a failed run) only, so the index built from them can always be rebuilt.

Two kinds of file are read (see ``docs`` / DESIGN.md, "Run dataset"):

- ``<sweep>/runs/<run_id>.nc``: a finished run. It is checked before it is called
  ``"complete"``: it must open, carry the required attributes and the per-state variables on a
  ``state`` dimension, and their data must be readable (a truncated file fails here). Anything
  else makes it ``"corrupt"``, with the reason in ``error``.
- ``<sweep>/runs/<run_id>.error.json``: a failed run, ``{"run_id", "sweep", "status": "failed",
  "error", "spec": {...}}``. An unreadable one is ``"corrupt"`` too.
"""

from __future__ import annotations

import json
import math
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import xarray as xr

try:  # the lock xarray holds around netCDF4 calls: holding it serialises us with xarray too
    from xarray.backends.netCDF4_ import NETCDF4_PYTHON_LOCK as NC_LOCK
except ImportError:  # pragma: no cover - a future xarray without it
    NC_LOCK = threading.Lock()

RUN_SUFFIX = ".nc"
ERROR_SUFFIX = ".error.json"
TMP_MARKER = ".tmp"

COMPLETE, FAILED, CORRUPT = "complete", "failed", "corrupt"
BRANCHES = ("compression", "decompression")

#: Attributes a run file must carry to be "complete".
REQUIRED_ATTRS = ("run_id", "protocol", "status")
#: The optional RunSpec fields, all numbers: a run file stores one that is unset as the
#: attribute UNSET (netCDF has no null; ``engine.driver.spec_attrs``), which the catalog reads as
#: missing, so that the column stays numeric (tests check this list against RunSpec).
OPTIONAL_NUMBERS = frozenset({"stop_after_unjammed", "p_min", "relax_time_max", "relax_ke_tol"})
UNSET = "none"
#: Per-state variables a run file must carry (DESIGN.md, "Run dataset").
STATE_VARS = (
    "p", "sigma_xy", "G", "Z", "n_rattlers", "psi", "energy", "kinetic_energy",
    "max_force", "relax_time", "converged", "wall_time",
)
#: The state coordinate that labels the protocol grid, by protocol.
GRID_COORD = {"phi": "phi", "pressure": "p_target"}

#: Columns the catalog itself defines; every other column is a RunSpec field (or an extra
#: scalar attribute of the run).
FILE_COLUMNS = ("file", "size", "mtime_ns", "ino")
#: Record keys kept in the index but not shown as catalog columns.
HIDDEN_KEYS = FILE_COLUMNS + ("data_vars",)
CATALOG_COLUMNS = ("run_id", "sweep", "status", "in_plan", "error", "n_states",
                   "total_wall_time")
#: Scalar attributes that describe the stored file rather than the run's parameters.
PROVENANCE_COLUMNS = ("spec_json", "jamsweep_version", "git_commit", "engine_sources", "created")
#: Scalar attributes that are not RunSpec fields either: the run's planned number of states
#: and what ended it ("plan", "stop_after_unjammed" or "tensile_failure"; files before
#: 2026-12-21 lack it), and g(r)'s regime boundaries and normalisation, which files written
#: before 2026-12-21 kept on the dataset (derived from alpha, they would otherwise become
#: false grid axes).
DERIVED_COLUMNS = ("n_planned_states", "ended_by", "r_repulsive", "r_stabilising", "r_cutoff",
                   "gr_normalisation")
NON_PARAMETER_COLUMNS = frozenset(HIDDEN_KEYS + CATALOG_COLUMNS + PROVENANCE_COLUMNS
                                  + DERIVED_COLUMNS + ("path",))


@contextmanager
def open_run(path) -> Iterator[xr.Dataset]:
    """Open a run file for one short read; whatever is needed must be loaded inside the block.

    The netCDF-C library is not thread-safe and xarray does not lock every call it makes
    (attribute reads, for one), so concurrent opens in threads can crash the process. Here the
    whole open-read-close runs under xarray's netCDF lock, with xarray's own locking off.
    """
    with NC_LOCK:
        with xr.open_dataset(path, engine="netcdf4", lock=False, cache=False,
                             decode_timedelta=False) as ds:
            yield ds


def is_candidate(name: str) -> bool:
    """True for a finished run file or a failure record; False for temporaries and others."""
    if TMP_MARKER in name:
        return False
    return name.endswith(RUN_SUFFIX) or name.endswith(ERROR_SUFFIX)


def run_id_from_name(name: str) -> str:
    """The run id a file name stands for (``abc.nc`` and ``abc.error.json`` -> ``abc``)."""
    for suffix in (ERROR_SUFFIX, RUN_SUFFIX):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    raise ValueError(f"not a run file name: {name!r}")


def to_scalar(value):
    """A netCDF/JSON attribute as a plain Python scalar, or ``None`` if it is not a scalar."""
    if isinstance(value, np.ndarray):
        if value.ndim != 0 and value.size != 1:
            return None
        value = value.reshape(()).item()
    elif isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return None


def file_stamp(path: Path, stat: os.stat_result | None = None) -> dict:
    """Size, modification time and inode: what decides whether an indexed record is fresh."""
    st = stat if stat is not None else path.stat()
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "ino": st.st_ino}


def read_record(path: Path, relpath: str, sweep: str, stat: os.stat_result | None = None) -> dict:
    """Read one stored file into a record; never raises for a damaged file.

    Parameters
    ----------
    path : Path
        The file (``.nc`` or ``.error.json``).
    relpath : str
        Its path relative to the results directory (POSIX separators), stored in the index.
    sweep : str
        The sweep directory it lives in; this, not any attribute, is the record's ``sweep``.
    stat : os.stat_result, optional
        A stat taken by the caller; taken here otherwise.
    """
    run_id = run_id_from_name(path.name)
    base = {"run_id": run_id, "sweep": sweep, "file": relpath, "error": None,
            "n_states": None, "total_wall_time": None}
    base.update(file_stamp(path, stat))
    reader = _read_error_json if path.name.endswith(ERROR_SUFFIX) else _read_run_nc
    try:
        fields = reader(path)
    except Exception as exc:  # a damaged file of any kind is reported, never raised
        return {**_planned_fields(path, run_id), **base, "status": CORRUPT,
                "error": f"{type(exc).__name__}: {exc}"}
    if fields.get("run_id", run_id) != run_id:
        return {**base, "status": CORRUPT,
                "error": f"run_id attribute {fields['run_id']!r} does not match the file name"}
    # The catalog's own columns win over same-named fields of the file.
    return {**fields, **{k: v for k, v in base.items() if v is not None or k not in fields}}


def _planned_fields(path: Path, run_id: str) -> dict:
    """The RunSpec fields of ``run_id`` from its sweep's plan.json (``RESULTS/<sweep>/plan.json``,
    written by ``jamsweep run``), so that a corrupt file's run can still be found by its
    parameters; {} if there is no such plan or entry."""
    try:
        plan = json.loads((path.parent.parent / "plan.json").read_text(encoding="utf-8"))
        spec = next(r["spec"] for r in plan["runs"] if r.get("run_id") == run_id)
    except (OSError, ValueError, KeyError, TypeError, StopIteration):
        return {}
    return {k: s for k, v in spec.items() if (s := to_scalar(v)) is not None}


def _read_run_nc(path: Path) -> dict:
    """Fields of a finished run; raises if the file is not a complete, readable run."""
    with open_run(path) as ds:
        missing = [a for a in REQUIRED_ATTRS if a not in ds.attrs]
        if missing:
            raise ValueError(f"missing attributes {missing}")
        if ds.attrs["status"] != COMPLETE:
            raise ValueError(f"status attribute is {ds.attrs['status']!r}, not {COMPLETE!r}")
        protocol = ds.attrs["protocol"]
        if protocol not in GRID_COORD:
            raise ValueError(f"unknown protocol {protocol!r}")
        if "state" not in ds.dims:
            raise ValueError("no 'state' dimension")
        needed = list(STATE_VARS) + ["branch", "phi"]
        if protocol == "pressure":
            needed.append("p_target")
        missing = [v for v in needed if v not in ds.variables]
        if missing:
            raise ValueError(f"missing variables {missing}")
        wrong = [v for v in needed if ds[v].dims != ("state",)]
        if wrong:
            raise ValueError(f"variables {wrong} are not on the 'state' dimension alone")
        # Reading every per-state value proves the data chunks are intact (a truncated file
        # can keep its header and lose its data).
        for name in needed:
            ds[name].load()
        branches = set(np.asarray(ds["branch"].values).astype(str).tolist())
        if not branches <= set(BRANCHES):
            raise ValueError(f"unknown branch labels {sorted(branches - set(BRANCHES))}")
        if not np.all(np.isfinite(ds[GRID_COORD[protocol]].values)):
            raise ValueError(f"non-finite {GRID_COORD[protocol]} coordinate")
        fields = {}
        for key, value in ds.attrs.items():
            scalar = to_scalar(value)
            if scalar is not None and not (key in OPTIONAL_NUMBERS and scalar == UNSET):
                fields[key] = scalar
        fields["n_states"] = int(ds.sizes["state"])
        fields["data_vars"] = sorted(str(v) for v in ds.data_vars)
    fields["status"] = COMPLETE
    return fields


def _read_error_json(path: Path) -> dict:
    """Fields of a failed run; raises if the JSON is unreadable or not a failure record."""
    data = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(data, dict):
        raise ValueError("not a JSON object")
    spec = data.get("spec") or {}
    if not isinstance(spec, dict):
        raise ValueError("'spec' is not a JSON object")
    fields = {}
    for key, value in spec.items():
        scalar = to_scalar(value)
        if scalar is not None:
            fields[key] = scalar
    for key in ("run_id", "total_wall_time"):
        if data.get(key) is not None:
            fields[key] = to_scalar(data[key])
    if isinstance(data.get("time"), str):  # when the failure was recorded
        fields["created"] = data["time"]
    error = data.get("error")
    fields["error"] = str(error) if error is not None else "failed (no error text recorded)"
    fields["status"] = FAILED
    return fields


def is_missing(value) -> bool:
    """None or a float NaN."""
    return value is None or (isinstance(value, float) and math.isnan(value))
