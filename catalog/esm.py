"""Export the catalog as an ESM collection (JSON + CSV) for ``intake.open_esm_datastore``.

The collection lists the complete runs, one asset (netCDF file, absolute path) per row, with
every catalog column except the long ``spec_json``. Datasets are grouped by ``sweep`` and
``run_id`` with no aggregation: the runs' state grids differ, so they are combined by
:meth:`catalog.Catalog.to_dataset`, not by intake-esm. The ``variable_id`` column holds each
run's data variables as a Python list literal; to search on it, open the collection with
``read_csv_kwargs={"converters": {"variable_id": ast.literal_eval}}``.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import tempfile
from pathlib import Path

from . import index as idx
from . import records as rec
from .catalog import Catalog, _frame

ESMCAT_VERSION = "0.1.0"


def export_intake_esm(results_dir, path) -> Path:
    """Write ``<path>.json`` (the collection) and ``<path>.csv`` (its table).

    Parameters
    ----------
    results_dir : path-like
        The results directory; its index is brought up to date first.
    path : path-like
        The collection's JSON file (``.json`` is added if missing); the CSV goes beside it
        with the same stem.

    Returns
    -------
    Path
        The JSON file, for ``intake.open_esm_datastore(str(path))``.
    """
    json_path = Path(path)
    if json_path.suffix != ".json":
        json_path = json_path.with_name(json_path.name + ".json")
    json_path = json_path.resolve()
    csv_path = json_path.with_suffix(".csv")
    records = idx.update_index(results_dir)
    cat = Catalog(_frame(records, results_dir), results_dir).search(status=rec.COMPLETE)
    df = cat.df.drop(columns=["status", "error", "spec_json"], errors="ignore")
    data_vars = {(r["sweep"], r["run_id"]): r.get("data_vars") or [] for r in records
                 if r["status"] == rec.COMPLETE}
    df["variable_id"] = [repr(list(data_vars.get((s, r), [])))
                         for s, r in zip(df["sweep"], df["run_id"])]
    columns = [c for c in df.columns if c not in ("path", "variable_id")]
    collection = {
        "esmcat_version": ESMCAT_VERSION,
        "id": f"jamsweep-{Path(results_dir).resolve().name}",
        "description": f"jamsweep runs stored in {Path(results_dir).resolve()}",
        "catalog_file": str(csv_path),
        "attributes": [{"column_name": c, "vocabulary": ""} for c in columns],
        "assets": {"column_name": "path", "format": "netcdf"},
        "aggregation_control": {
            "variable_column_name": "variable_id",
            "groupby_attrs": ["sweep", "run_id"],
            "aggregations": [],
        },
        "last_updated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    _atomic_write(csv_path, df.to_csv(index=False))
    _atomic_write(json_path, json.dumps(collection, indent=2) + "\n")
    return json_path


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f"{path.name}.tmp-", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
