"""The catalog index: one JSON file beside the results, derived from the run files only.

Format
------
``<results_dir>/catalog-index.json``::

    {"format": "jamsweep-catalog-index", "version": 2, "written": "<ISO time>",
     "records": [{"file": "<sweep>/runs/<run_id>.nc", "size": ..., "mtime_ns": ...,
                  "ino": ..., "run_id": ..., "sweep": ..., "status": ..., <RunSpec fields>,
                  "error": ..., "n_states": ..., "total_wall_time": ...}, ...]}

JSON keeps each field's type (an ``int`` seed stays an ``int``, a ``str`` protocol a ``str``),
which a CSV would not.

Freshness
---------
Every ``<results_dir>/<sweep>/runs/*.nc`` and ``*.error.json`` is listed (names containing
``.tmp`` are writers' temporaries and are skipped). A file is taken from the index when a record
for the same relative path has the same size, modification time (ns) and inode; otherwise it is
read again. Records of files that are gone are dropped. A missing, unreadable or
other-version index is treated as empty, so nothing is ever lost: the files are the truth.

The index is rewritten only when something changed, atomically (a temporary file in the same
directory, then ``os.replace``), so a concurrent reader sees the old or the new index, never a
half-written one. A read-only results directory is fine: the index is then not saved.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import tempfile
import warnings
from pathlib import Path

from . import records as rec

INDEX_NAME = "catalog-index.json"
INDEX_FORMAT = "jamsweep-catalog-index"
#: Bump when the way records are derived changes: older indexes are then rebuilt.
INDEX_VERSION = 2  # 2: unset optional fields are missing, not "none" (records.UNSET)


def index_path(results_dir) -> Path:
    """Where the index of ``results_dir`` lives."""
    return Path(results_dir) / INDEX_NAME


def list_run_files(results_dir) -> list[tuple[Path, str, str, os.stat_result]]:
    """Every stored run file: ``(path, relpath, sweep, stat)``, sorted by relpath."""
    root = Path(results_dir)
    found = []
    with os.scandir(root) as sweeps:
        for sweep in sweeps:
            if not sweep.is_dir():
                continue
            runs = Path(sweep.path) / "runs"
            try:
                entries = list(os.scandir(runs))
            except (FileNotFoundError, NotADirectoryError):
                continue
            for entry in entries:
                if not rec.is_candidate(entry.name):
                    continue
                try:
                    stat = entry.stat()
                except FileNotFoundError:  # renamed or removed since listed
                    continue
                if not entry.is_file():
                    continue
                relpath = f"{sweep.name}/runs/{entry.name}"
                found.append((Path(entry.path), relpath, sweep.name, stat))
    found.sort(key=lambda item: item[1])
    return found


def read_index(results_dir) -> dict[str, dict] | None:
    """The stored records by relative path; None if the index is missing or damaged."""
    path = index_path(results_dir)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        warnings.warn(f"catalog index {path} is unreadable ({exc}); rescanning the run files",
                      stacklevel=3)
        return None
    if (not isinstance(data, dict) or data.get("format") != INDEX_FORMAT
            or data.get("version") != INDEX_VERSION or not isinstance(data.get("records"), list)):
        return None
    records = {}
    for record in data["records"]:
        if isinstance(record, dict) and _well_formed(record):
            records[record["file"]] = record
    return records


def _well_formed(record: dict) -> bool:
    return (isinstance(record.get("file"), str) and isinstance(record.get("run_id"), str)
            and record.get("status") in (rec.COMPLETE, rec.FAILED, rec.CORRUPT)
            and all(isinstance(record.get(k), int) for k in rec.FILE_COLUMNS[1:]))


def write_index(results_dir, records: list[dict]) -> bool:
    """Write the index atomically; return False (with a warning) if it cannot be written."""
    path = index_path(results_dir)
    head = {
        "format": INDEX_FORMAT,
        "version": INDEX_VERSION,
        "written": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    # One record a line: the file stays greppable and diffable.
    text = json.dumps(head)[:-1] + ', "records": [\n' + ",\n".join(
        json.dumps(r, sort_keys=True) for r in records) + "\n]}\n"
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{INDEX_NAME}.tmp-", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        tmp = None
        return True
    except OSError as exc:
        warnings.warn(f"could not write the catalog index {path}: {exc}", stacklevel=3)
        return False
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def update_index(results_dir, rebuild: bool = False, write: bool = True) -> list[dict]:
    """Bring the index up to date with the run files and return its records.

    Parameters
    ----------
    results_dir : path-like
        The results directory (holding ``<sweep>/runs/``).
    rebuild : bool
        Ignore the stored index and read every file again.
    write : bool
        Store the updated index (False: leave the directory as it is, for read-only callers
        such as ``jamsweep validate``).

    Returns
    -------
    list of dict
        One record per stored file, sorted by relative path.
    """
    root = Path(results_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"results directory {root} does not exist")
    stored = None if rebuild else read_index(root)
    changed = stored is None
    stored = stored or {}
    records = []
    for path, relpath, sweep, stat in list_run_files(root):
        old = stored.pop(relpath, None)
        if old is not None and all(old[k] == v for k, v in rec.file_stamp(path, stat).items()):
            records.append(old)
            continue
        record = rec.read_record(path, relpath, sweep, stat)
        if record["status"] == rec.CORRUPT and not path.exists():
            continue  # removed while being read: gone, not corrupt
        records.append(record)
        changed = True
    if stored:  # files that have gone
        changed = True
    if changed and write:
        write_index(root, records)
    return records

