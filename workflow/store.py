"""The results directory: layout, atomic writes, failure records, corrupt-file detection.

Layout (the catalog reads exactly this)::

    RESULTS/<sweep>/sweep.toml                 a copy of the sweep file (an older, different copy is
                                               kept as sweep.<UTC time>.toml)
    RESULTS/<sweep>/plan.json                  {"sweep", "n_runs", "varying", "checkpoint", "runs":
                                               [{"run_id", "params", "spec": flat RunSpec}]}
    RESULTS/<sweep>/runs/<run_id>.nc           a finished run (netCDF4 via xarray), the truth
    RESULTS/<sweep>/runs/<run_id>.error.json   a failed run: {"run_id", "sweep", "status": "failed",
                                               "error", "spec", "traceback", "host", "time"}
    RESULTS/<sweep>/runs/<run_id>.nc.corrupt   a damaged .nc moved aside (the run is recomputed)
    RESULTS/<sweep>/checkpoints/<run_id>.npz   engine checkpoint of an unfinished run (numpy .npz,
                                               no pickle: positions, velocities, box, next state,
                                               the rows so far); removed when the run finishes
    RESULTS/<sweep>/checkpoints/<run_id>.progress.json   a running run's progress: {"run_id",
                                               "sweep", "state", "n_states", "branch", "phi",
                                               "p_target", "host", "pid", "started", "updated"},
                                               rewritten at every state and every 5 s (heartbeat)
    RESULTS/<sweep>/checkpoints/<run_id>.engine.json   which engine code writes the checkpoint
                                               ({"sources": SHA-256 of engine/*.py, "version",
                                               "git_commit"}); a checkpoint is resumed only by
                                               the same engine code, else moved aside
                                               (.npz.stale-engine) and the run starts over
    RESULTS/<sweep>/checkpoints/<run_id>.lock  held (flock) by the process computing the run

Every file is written to a temporary name in the same directory (``<name>.tmp-<random>``) and
renamed over its final name with ``os.replace``, so a reader sees the old file or the new one,
never a partial one; a crash leaves at most a ``.tmp-`` file, which readers ignore and
``Store.clean_temporaries`` removes.

A ``.nc`` counts as complete only if it opens with the netCDF4 engine, carries the attributes
``run_id`` (equal to its name) and ``status = "complete"``, has the ``state`` dimension, and every
per-state variable can be read (a truncated file can keep its header and lose its data).

Shared runs: a run id is a hash of the full RunSpec, so the same id in two sweeps is the same
computation. Before computing a run, the store looks for a complete ``<run_id>.nc`` under the
other sweep directories of the same results directory and, if there is one, hard-links it into
this sweep (a copy where hard links are impossible, e.g. across file systems). Its ``sweep``
attribute still names the sweep that computed it; the catalog takes the sweep from the directory.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import json
import os
import secrets
import shutil
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import dask
import numpy as np

COMPLETE, FAILED, CORRUPT, RUNNING, PENDING = "complete", "failed", "corrupt", "running", "pending"

#: Per-state variables (DESIGN.md "Run dataset") whose data must be readable in a complete file.
STATE_VARS = ("p", "sigma_xy", "G", "Z", "n_rattlers", "psi", "energy", "kinetic_energy",
              "max_force", "relax_time", "converged", "wall_time")
REQUIRED_ATTRS = ("run_id", "status")

#: A progress file not rewritten for this long (seconds) belongs to a process that is gone (the
#: heartbeat thread can be held up while a Numba kernel holds the GIL, so this is generous).
PROGRESS_STALE_S = 120.0
HEARTBEAT_S = 5.0


#: HDF5 (under netCDF4) is not thread-safe: every netCDF open/write in this process goes through
#: this lock, so that workers with several threads (dask worker --nthreads 4) are safe too.
NC_LOCK = threading.RLock()


def utcnow():
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def atomic_write_bytes(path, data: bytes, fsync=True):
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp-{secrets.token_hex(4)}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)


def atomic_write_json(path, obj, fsync=True):
    atomic_write_bytes(path, (json.dumps(obj, indent=1, sort_keys=False, default=_jsonable)
                              + "\n").encode("utf-8"), fsync=fsync)


def _jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def check_run_file(path, run_id=None, info=None):
    """None if ``path`` is a complete run file, else the reason it is not (a short string).

    ``info``: a dict that receives ``n_states``, ``protocol`` and ``attrs`` (the dataset's
    attributes: the flat RunSpec fields) of a complete file.
    """
    import xarray as xr
    try:
        with NC_LOCK, xr.open_dataset(path, engine="netcdf4", cache=False,
                                      decode_timedelta=False) as ds:
            missing = [a for a in REQUIRED_ATTRS if a not in ds.attrs]
            if missing:
                return f"missing attributes {', '.join(missing)}"
            if run_id is not None and ds.attrs["run_id"] != run_id:
                return f"run_id attribute {ds.attrs['run_id']!r} does not match the file name"
            if ds.attrs["status"] != COMPLETE:
                return f"status attribute is {ds.attrs['status']!r}"
            if "state" not in ds.dims:
                return "no 'state' dimension"
            absent = [v for v in STATE_VARS + ("phi", "branch") if v not in ds.variables]
            if absent:
                return f"missing variables {', '.join(absent)}"
            for name in ds.variables:
                ds[name].load()
            if info is not None:
                info.update(n_states=int(ds.sizes["state"]), protocol=ds.attrs.get("protocol"),
                            attrs=dict(ds.attrs))
    except FileNotFoundError:
        return "no such file"
    except Exception as e:   # any damage: unreadable header, truncated data, wrong format
        return f"unreadable ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
    return None


def _gone(progress):
    """Whether a progress file's writer is known to be dead: it ran on this host and its pid is
    no longer a process (a killed client's workers; on another host only the heartbeat's age
    can tell, PROGRESS_STALE_S)."""
    if progress.get("host") != socket.gethostname() or not isinstance(progress.get("pid"), int):
        return False
    try:
        os.kill(progress["pid"], 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # (alive, another user's)
        pass
    return False


@dataclass(frozen=True)
class PlanChange:
    """What writing a sweep's new plan.json changed: ``dropped``, the number of run ids of the
    earlier plan that the new one does not list (their files stay, "not in plan.json"), and
    ``source``, the earlier plan's sweep file where it was another file than ``now``'s (two
    sweep files with one name share a directory, and each run replaces the other's plan)."""
    dropped: int = 0
    source: Optional[str] = None
    now: Optional[str] = None


def _source(sweep):
    """The sweep file, resolved (symbolic links followed), or None for a sweep not read from a
    file (``parse_sweep``'s label)."""
    p = Path(sweep.path) if sweep.path else None
    return str(p.resolve()) if p is not None and p.is_file() else None


class Store:
    """The part of a results directory that belongs to one sweep."""

    def __init__(self, results_dir, sweep_name):
        self.results = Path(results_dir)
        self.sweep = sweep_name
        self.root = self.results / sweep_name
        self.runs = self.root / "runs"
        self.checkpoints = self.root / "checkpoints"

    # --- paths -------------------------------------------------------------------------------
    def nc_path(self, run_id):
        return self.runs / f"{run_id}.nc"

    def error_path(self, run_id):
        return self.runs / f"{run_id}.error.json"

    def checkpoint_path(self, run_id):
        return self.checkpoints / f"{run_id}.npz"

    def progress_path(self, run_id):
        return self.checkpoints / f"{run_id}.progress.json"

    def lock_path(self, run_id):
        return self.checkpoints / f"{run_id}.lock"

    # --- setting up --------------------------------------------------------------------------
    def prepare(self, sweep):
        """Create the directories; write the sweep file's copy and plan.json. Returns what the
        new plan changes for the user to hear of (``PlanChange``)."""
        self.runs.mkdir(parents=True, exist_ok=True)
        self.checkpoints.mkdir(parents=True, exist_ok=True)
        before = self.read_plan() or {}
        was, now = before.get("source"), _source(sweep)
        change = PlanChange(
            dropped=len({r.get("run_id") for r in before.get("runs", [])} - set(sweep.run_ids)),
            source=was if was is not None and now is not None and was != now else None, now=now)
        copy = self.root / "sweep.toml"
        if copy.exists():
            old = copy.read_text(encoding="utf-8", errors="replace")
            if old != sweep.text:
                stamp = _dt.datetime.fromtimestamp(copy.stat().st_mtime, _dt.timezone.utc)
                os.replace(copy, self.root / f"sweep.{stamp.strftime('%Y%m%dT%H%M%SZ')}.toml")
        if not copy.exists():
            atomic_write_bytes(copy, sweep.text.encode("utf-8"))
        atomic_write_json(self.root / "plan.json",
                          {"written": utcnow(), "source": now, **sweep.plan()})
        return change

    def read_plan(self):
        """plan.json of this sweep, or None."""
        try:
            return json.loads((self.root / "plan.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None

    def clean_temporaries(self, older_than_s=3600.0):
        """Remove writers' temporaries (``*.tmp-*``) left by crashed processes."""
        now = time.time()
        for d in (self.runs, self.checkpoints):
            if not d.is_dir():
                continue
            for p in d.iterdir():
                if ".tmp-" in p.name:
                    with contextlib.suppress(OSError):
                        if now - p.stat().st_mtime > older_than_s:
                            p.unlink()

    # --- state of one run --------------------------------------------------------------------
    def status(self, run_id):
        """(status, detail): complete / corrupt (with reason) / failed (error) / running /
        pending (with the checkpoint's state if there is one). Reads; moves nothing."""
        nc = self.nc_path(run_id)
        if nc.exists():
            info = {}
            why = check_run_file(nc, run_id, info)
            return (COMPLETE, info) if why is None else (CORRUPT, why)
        prog = self.read_progress(run_id)
        if (prog is not None and time.time() - prog.get("_mtime", 0) < PROGRESS_STALE_S
                and not _gone(prog)):
            return RUNNING, prog
        if self.error_path(run_id).exists():
            try:
                rec = json.loads(self.error_path(run_id).read_text(encoding="utf-8"))
                return FAILED, str(rec.get("error", ""))
            except (OSError, ValueError) as e:
                return FAILED, f"unreadable failure record ({e})"
        ck = self.checkpoint_state(run_id)
        return PENDING, ({"checkpoint_state": ck} if ck is not None else "")

    def is_complete(self, run_id):
        return check_run_file(self.nc_path(run_id), run_id) is None

    def checkpoint_state(self, run_id):
        """Index of the next state recorded in the run's checkpoint, or None."""
        path = self.checkpoint_path(run_id)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                return int(z["next"])
        except Exception:
            return None

    def quarantine(self, run_id, suffix=".corrupt"):
        """Move a damaged ``<run_id>.nc`` aside (``.nc.corrupt``, numbered if taken); return it."""
        src = self.nc_path(run_id)
        dst = src.with_name(src.name + suffix)
        k = 1
        while dst.exists():
            dst = src.with_name(f"{src.name}{suffix}.{k}")
            k += 1
        os.replace(src, dst)
        return dst

    def quarantine_checkpoint(self, run_id, suffix=".corrupt"):
        src = self.checkpoint_path(run_id)
        dst = src.with_name(src.name + suffix)
        os.replace(src, dst)
        return dst

    def engine_stamp_path(self, run_id):
        return self.checkpoints / f"{run_id}.engine.json"

    def write_engine_stamp(self, run_id, stamp):
        """Record which engine code writes this run's checkpoints (see runner.engine_stamp)."""
        self.checkpoints.mkdir(parents=True, exist_ok=True)
        atomic_write_json(self.engine_stamp_path(run_id), stamp)

    def read_engine_stamp(self, run_id):
        try:
            return json.loads(self.engine_stamp_path(run_id).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None

    def find_elsewhere(self, run_id):
        """A complete ``<run_id>.nc`` of another sweep in the same results directory, or None."""
        if not self.results.is_dir():
            return None
        for d in sorted(self.results.iterdir()):
            if d.name == self.sweep or not d.is_dir():
                continue
            p = d / "runs" / f"{run_id}.nc"
            if p.exists() and check_run_file(p, run_id) is None:
                return p
        return None

    def adopt(self, run_id, src):
        """Put another sweep's complete run file into this sweep (hard link, else copy)."""
        dst = self.nc_path(run_id)
        tmp = dst.with_name(f"{dst.name}.tmp-{secrets.token_hex(4)}")
        try:
            try:
                os.link(src, tmp)
                how = "linked"
            except OSError as e:
                if e.errno not in (errno.EXDEV, errno.EPERM, errno.EMLINK, errno.ENOTSUP,
                                   errno.EACCES):
                    raise
                shutil.copy2(src, tmp)
                how = "copied"
            os.replace(tmp, dst)
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.remove(tmp)
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.error_path(run_id))
        return how

    # --- writing -----------------------------------------------------------------------------
    def write_dataset(self, ds, run_id):
        """Write a finished run atomically; remove any older failure record."""
        self.runs.mkdir(parents=True, exist_ok=True)
        dst = self.nc_path(run_id)
        tmp = dst.with_name(f"{dst.name}.tmp-{secrets.token_hex(4)}")
        try:
            # in a Dask worker xarray would guard the write with a distributed.Lock (a scheduler
            # round trip per file access, ~0.4 s per run); the data are in memory and the file is
            # this task's own, so a process-local lock is enough
            with NC_LOCK, dask.config.set(scheduler="synchronous"):
                ds.to_netcdf(tmp, engine="netcdf4")
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
            why = check_run_file(tmp, run_id)
            if why is not None:
                raise OSError(f"the file just written does not read back: {why}")
            os.replace(tmp, dst)
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.remove(tmp)
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.error_path(run_id))
        return dst

    def write_failure(self, run_id, spec_flat, error, traceback_text="", attempts=None):
        self.runs.mkdir(parents=True, exist_ok=True)
        record = {"run_id": run_id, "sweep": self.sweep, "status": FAILED, "error": str(error),
                  "spec": spec_flat, "traceback": traceback_text, "host": socket.gethostname(),
                  "time": utcnow()}
        if attempts is not None:
            record["attempts"] = attempts
        atomic_write_json(self.error_path(run_id), record)
        return self.error_path(run_id)

    # --- progress ----------------------------------------------------------------------------
    def write_progress(self, run_id, info):
        atomic_write_json(self.progress_path(run_id), {**info, "updated": utcnow()}, fsync=False)

    def read_progress(self, run_id):
        p = self.progress_path(run_id)
        try:
            mtime = p.stat().st_mtime
            data = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        data["_mtime"] = mtime
        return data

    def clear_progress(self, run_id):
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.progress_path(run_id))

    def remove_lock(self, run_id):
        """Remove a finished run's lock file (call while holding the lock)."""
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.lock_path(run_id))

    @contextlib.contextmanager
    def lock(self, run_id):
        """Hold an exclusive lock on the run while it is computed (released if the process dies).

        A second process asking for the same run waits until the first one is done.
        """
        self.checkpoints.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock_path(run_id), os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            with contextlib.suppress(OSError):
                fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


def sweeps_in(results_dir):
    """The sweep directories of a results directory (those with plan.json or runs/)."""
    root = Path(results_dir)
    if not root.is_dir():
        return []
    return sorted(d.name for d in root.iterdir()
                  if d.is_dir() and ((d / "plan.json").exists() or (d / "runs").is_dir()))


def run_ids_in(store):
    """Run ids of a sweep directory: those of its plan, then any other file in runs/, then any
    other checkpoint (an unfinished run of an earlier version of the sweep file, whose
    checkpoint nothing will resume or remove)."""
    ids = []
    plan = store.read_plan()
    if plan:
        ids = [r["run_id"] for r in plan.get("runs", [])]
    seen = set(ids)
    if store.runs.is_dir():
        for p in sorted(store.runs.iterdir()):
            n = p.name
            if ".tmp" in n:
                continue
            for suffix in (".error.json", ".nc"):
                if n.endswith(suffix):
                    rid = n[:-len(suffix)]
                    if rid not in seen:
                        seen.add(rid)
                        ids.append(rid)
    if store.checkpoints.is_dir():
        for p in sorted(store.checkpoints.glob("*.npz")):
            if ".tmp" not in p.name and p.stem not in seen:
                seen.add(p.stem)
                ids.append(p.stem)
    return ids
