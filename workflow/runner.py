"""Dask fan-out of a sweep: one run = one task, results written by the task, progress on disk.

``run_sweep(sweep, results_dir)``:

1. writes ``plan.json`` and the sweep file's copy (``workflow.store``);
2. sorts the runs: a complete ``.nc`` is skipped; a corrupt one is reported, moved aside
   (``.nc.corrupt``) and recomputed; a run complete under another sweep of the same results
   directory is hard-linked (or copied) instead of recomputed; failed runs are retried;
3. starts the embedded cluster, ``LocalCluster(n_workers=N, threads_per_worker=1,
   processes=True)`` listening on 127.0.0.1 only (scheduler and dashboard), with
   ``NUMBA_NUM_THREADS = OMP_NUM_THREADS = 1`` in the workers — or connects to
   ``--scheduler ADDRESS`` (optionally with TLS ``Security``);
4. submits one ``execute_run`` task per run (largest estimated cost first) with Dask
   ``retries=``; a task lost with its worker is rescheduled by the scheduler (up to
   ``distributed.scheduler.allowed-failures`` times, then recorded as failed);
5. shows progress until every task is finished (``Display``).

Everything that crosses to the workers is text (the RunSpec's JSON, paths, the sweep name);
everything on disk is TOML, JSON, netCDF or the engine's ``.npz`` checkpoints. The workers write
the results, so on a multi-machine cluster the results directory must be on a file system that
the workers and the client share (docs/running.md).

Each task publishes its progress by rewriting a small JSON file beside its checkpoint
(``<run_id>.progress.json``) at most twice a second and every few seconds as a heartbeat; the
client and ``jamsweep status`` read those files. That works for any cluster that shares the
results directory, survives worker restarts and needs no extra Dask machinery.

SIGINT and SIGTERM: the client stops submitting, cancels what is queued, shuts the embedded
cluster down (its workers die; every run keeps its last atomic checkpoint) and exits with
130 / 143. A rerun skips every finished run and resumes the others from their checkpoints.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import logging
import math
import os
import signal
import socket
import sys
import threading
import time
import traceback

from . import counted
from .store import (COMPLETE, FAILED, HEARTBEAT_S, PROGRESS_STALE_S, Store, _gone,
                    check_run_file, utcnow)
from .sweep import estimate_cost, measured_times

#: Environment of the embedded cluster's workers: one thread each (DESIGN.md).
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1"}
DEFAULT_RETRIES = 2


def default_workers():
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _engine():
    try:
        from engine.driver import Checkpoint, run
    except ImportError:     # the engine's earlier module name
        from engine.run import Checkpoint, run
    return Checkpoint, run


# --- the task ---------------------------------------------------------------------------------

_STAMP = None


def engine_stamp():
    """Identity of the engine code in this process: SHA-256 of engine/*.py, version, commit.

    A checkpoint is resumed only by the engine that wrote it (a resumed run must be identical to
    an uninterrupted one); the run id names the parameters only.
    """
    global _STAMP
    if _STAMP is None:
        from engine.driver import VERSION, engine_sources, git_commit
        _STAMP = {"sources": engine_sources(), "version": VERSION, "git_commit": git_commit()}
    return _STAMP


class _Reporter:
    """The engine's progress callback: keeps ``<run_id>.progress.json`` current."""

    def __init__(self, store, run_id, n_states, resumed_from):
        self.store, self.run_id = store, run_id
        self.info = {"run_id": run_id, "sweep": store.sweep, "state": resumed_from or 0,
                     "n_states": n_states, "branch": None, "phi": None, "p_target": None,
                     "resumed_from": resumed_from, "host": socket.gethostname(),
                     "pid": os.getpid(), "started": utcnow()}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._last = 0.0
        self._thread = threading.Thread(target=self._beat, daemon=True,
                                        name=f"jamsweep-progress-{run_id}")

    def __call__(self, i, n, step):
        with self._lock:
            self.info.update(state=int(i), n_states=int(n), branch=step.branch,
                             phi=_finite(step.phi), p_target=_finite(step.p_target))
        if time.monotonic() - self._last >= 0.5:
            self._write()

    def _write(self):
        with self._lock:
            info = dict(self.info)
            self._last = time.monotonic()
        with contextlib.suppress(OSError):
            self.store.write_progress(self.run_id, info)

    def _beat(self):
        while not self._stop.wait(HEARTBEAT_S):
            self._write()

    def __enter__(self):
        self._write()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5)
        self.store.clear_progress(self.run_id)


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def execute_run(spec_json, results_dir, sweep, every_states=10, every_seconds=60.0):
    """One Dask task: run one RunSpec and store its result; returns a small status dict.

    Holds the run's lock while it works (a duplicate of the task waits, then finds the result).
    Resumes from ``checkpoints/<run_id>.npz`` if present (an unreadable checkpoint is moved
    aside and the run starts over). An exception from the engine is recorded in
    ``runs/<run_id>.error.json`` and returned as ``status = "failed"``; a failure to write the
    result propagates, so that Dask retries the task.
    """
    from engine.protocols import plan
    from engine.spec import RunSpec
    Checkpoint, run = _engine()
    spec = RunSpec.model_validate_json(spec_json)
    run_id = spec.run_id
    store = Store(results_dir, sweep)
    t0 = time.perf_counter()
    with store.lock(run_id):
        if store.is_complete(run_id):
            return {"run_id": run_id, "status": COMPLETE, "computed": False}
        ck = Checkpoint(store.checkpoint_path(run_id), every_states=every_states,
                        every_seconds=every_seconds)
        resumed_from, note = None, ""
        stamp = engine_stamp()
        if os.path.exists(ck.path):
            try:
                resumed_from = int(ck.load()["next"])
            except Exception as e:
                moved = store.quarantine_checkpoint(run_id)
                note = f"unreadable checkpoint moved to {moved.name} ({type(e).__name__}: {e})"
            else:
                old = store.read_engine_stamp(run_id)
                if old is None or old.get("sources") != stamp["sources"]:
                    moved = store.quarantine_checkpoint(run_id, ".stale-engine")
                    resumed_from = None
                    note = (f"checkpoint written by a different engine moved to {moved.name}; "
                            "the run starts over")
        if resumed_from is None:
            store.write_engine_stamp(run_id, stamp)
        n_states = len(plan(spec))
        try:
            with _Reporter(store, run_id, n_states, resumed_from) as reporter:
                ds = run(spec, checkpoint=ck, progress=reporter, sweep=sweep)
        except Exception as e:
            error = f"{type(e).__name__}: {e}"
            store.write_failure(run_id, spec.flat(), error, traceback.format_exc())
            return {"run_id": run_id, "status": FAILED, "error": error,
                    "resumed_from": resumed_from, "seconds": time.perf_counter() - t0}
        store.write_dataset(ds, run_id)
        ck.remove()
        with contextlib.suppress(FileNotFoundError):
            os.remove(store.engine_stamp_path(run_id))
        store.remove_lock(run_id)   # while holding it: waiters on this inode find the result
        return {"run_id": run_id, "status": COMPLETE, "computed": True,
                "resumed_from": resumed_from, "n_states": int(ds.sizes["state"]),
                "seconds": time.perf_counter() - t0, "note": note}


# --- the client -------------------------------------------------------------------------------

class Interrupted(Exception):
    def __init__(self, signum):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


@dataclasses.dataclass
class Summary:
    """What a ``run_sweep`` call did."""
    sweep: str
    n_runs: int
    complete: int = 0          # complete at the end (skipped, shared or computed)
    computed: int = 0
    skipped: int = 0           # already complete in this sweep
    shared: int = 0            # taken from another sweep
    resumed: int = 0           # computed runs that resumed from a checkpoint
    corrupt: int = 0           # damaged files found, moved aside and recomputed
    failed: list = dataclasses.field(default_factory=list)   # (run_id, error)
    interrupted: str | None = None
    lost: int = 0              # tasks whose outcome is unknown (connection to the cluster lost)

    @property
    def exit_code(self):
        if self.interrupted:
            return 128 + int(getattr(signal, self.interrupted))
        return 1 if (self.failed or self.lost) else 0


def run_sweep(sweep, results_dir="results", *, workers=None, scheduler=None, security=None,
              client=None, retries=DEFAULT_RETRIES, out=None, interval=30.0):
    """Run every run of a validated ``Sweep`` that is not complete; return a ``Summary``.

    ``client``: an existing ``distributed.Client`` to use (it is not closed); otherwise
    ``scheduler`` (address) or an embedded LocalCluster of ``workers`` processes.
    ``interval``: seconds between status lines when ``out`` is not a terminal.
    """
    out = out or sys.stdout
    store = Store(results_dir, sweep.name)
    change = store.prepare(sweep)
    store.clean_temporaries()
    summary = Summary(sweep.name, len(sweep.runs))
    display = Display(out, sweep, interval=interval)
    display.event(f"sweep {sweep.name}: {counted(len(sweep.runs), 'run')}, results in {store.root}")
    if change.source:
        display.event(f"note: sweep {sweep.name} was last run from {change.source}, now from "
                      f"{change.now}: sweep files that share a name share "
                      "its results directory and replace each other's plan")
    if change.dropped:
        display.event(f"note: {counted(change.dropped, 'run')} of the earlier plan of sweep "
                      f"{sweep.name} {'is' if change.dropped == 1 else 'are'} not in this one: "
                      "the files stay, but figures and the catalog's in_plan leave them out "
                      "(jamsweep status lists them); running the earlier sweep file again "
                      "restores them")

    todo = []
    for r in sweep.runs:
        rid = r.run_id
        nc = store.nc_path(rid)
        if nc.exists():
            why = check_run_file(nc, rid)
            if why is None:
                summary.skipped += 1
                continue
            moved = store.quarantine(rid)
            summary.corrupt += 1
            display.event(f"corrupt  {rid} {display.label(r)}: {nc} is {why}; moved aside to "
                          f"{moved.name}, recomputing")
        src = store.find_elsewhere(rid)
        if src is not None:
            how = store.adopt(rid, src)
            summary.shared += 1
            display.event(f"shared   {rid} {display.label(r)}: {how} from sweep "
                          f"{src.parent.parent.name}")
            continue
        if store.error_path(rid).exists():
            display.event(f"retry    {rid} {display.label(r)}: failed before, running again")
        todo.append(r)
    if summary.skipped:
        display.event(f"{counted(summary.skipped, 'run')} already complete, skipped")
    if not todo:
        summary.complete = len(sweep.runs)
        display.event(f"all {counted(len(sweep.runs), 'run')} complete" if len(sweep.runs) > 1
                      else "the run is complete")
        display.close()
        return summary

    own_client = client is None
    cluster = None
    previous = {}
    futures = {}
    try:
        if _main_thread():
            previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, _raise_interrupted)
        if own_client:
            try:
                client, cluster = _connect(scheduler, security, workers, len(todo))
            except (OSError, TimeoutError, ValueError) as e:
                where = f"the scheduler at {scheduler}" if scheduler else "a LocalCluster"
                raise ClusterError(f"cannot connect to {where}: {type(e).__name__}: {e}") from e
        display.dashboard = _dashboard(client)
        display.event(f"cluster: {_describe_cluster(client, cluster)}; dashboard "
                      f"{display.dashboard or 'not available'}")
        ck = sweep.checkpoint
        order = sorted(todo, key=lambda r: -estimate_cost(r.spec).atom_steps_low)
        for r in order:
            rid = r.run_id
            futures[rid] = client.submit(
                execute_run, r.spec.model_dump_json(), os.path.abspath(results_dir), sweep.name,
                ck.every_states, ck.every_seconds, key=f"jamsweep-{sweep.name}-{rid}",
                retries=retries, pure=False,
                priority=int(min(estimate_cost(r.spec).atom_steps_low / 1e6, 2**31 - 1)))
        display.start(todo, store, prior=_prior_times(sweep, store, todo))
        _wait(futures, store, display, summary, {r.run_id: r for r in todo}, client)
    except (KeyboardInterrupt, Interrupted) as e:
        name = e.signum if isinstance(e, Interrupted) else signal.SIGINT
        summary.interrupted = signal.Signals(name).name
        note = ("" if own_client and not scheduler else " (on an external cluster a run already "
                "started finishes on its worker: Dask cannot stop a running task)")
        display.event(f"interrupted by {summary.interrupted}: stopping; finished runs are kept and "
                      f"the others resume from their checkpoints when the sweep is run again{note}")
    finally:
        _shutdown(client if own_client else None, cluster, futures, store, previous,
                  display, summary)
    summary.complete = sum(1 for r in sweep.runs if store.nc_path(r.run_id).exists())
    display.final(summary)
    display.close()
    return summary


class ClusterError(RuntimeError):
    """The cluster could not be started or reached."""


def _main_thread():
    return threading.current_thread() is threading.main_thread()


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


CONNECT_TIMEOUT_S = 30.0  # for a Dask scheduler to answer (its handshake as long again: _client_at)


def _client_at(scheduler, kw):
    """A Client of the scheduler at ``scheduler``, or TimeoutError. Client's own timeout covers
    the TCP connection but not the handshake: a server that accepts and never speaks Dask's
    protocol (the dashboard's port, say) would hold it for ever, so it waits in a thread."""
    from distributed import Client
    box = {}

    def connect():
        try:
            box["client"] = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s", **kw)
        except BaseException as e:  # (handed to the caller's thread)
            box["error"] = e

    t = threading.Thread(target=connect, name="jamsweep-connect", daemon=True)
    t.start()
    t.join(2 * CONNECT_TIMEOUT_S)
    if t.is_alive():
        raise TimeoutError(f"no answer in Dask's protocol within {2 * CONNECT_TIMEOUT_S:g} s: "
                           "something listens there that is not a Dask scheduler (the "
                           "dashboard's port? schedulers listen on 8786 unless told otherwise)")
    if "error" in box:
        raise box["error"]
    return box["client"]


def _connect(scheduler, security, workers, n_todo):
    import dask
    from distributed import Client, LocalCluster
    if scheduler:
        kw = {"security": security} if security is not None else {}
        return _client_at(scheduler, kw), None
    n = min(workers or default_workers(), n_todo)
    with dask.config.set({"distributed.scheduler.worker-ttl": "1h",
                          "distributed.admin.tick.limit": "1h"}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0",
                               env=dict(WORKER_ENV), silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _dashboard(client):
    """The dashboard's address, or None when it does not serve its status page: the link is
    made from the configuration alone, and a scheduler started with ``--no-dashboard`` still
    answers on that port (its health and metrics routes), with 404 for the dashboard."""
    from urllib.request import urlopen
    with contextlib.suppress(Exception):
        link = client.dashboard_link
        with urlopen(link, timeout=2.0) as r:
            if r.status == 200:
                return link
    return None


def _describe_cluster(client, cluster):
    try:
        n = len(client.scheduler_info(n_workers=-1).get("workers", {}))
    except TypeError:
        n = len(client.scheduler_info().get("workers", {}))
    except Exception:
        n = "?"
    where = "embedded LocalCluster" if cluster is not None else "scheduler"
    return f"{where} {client.scheduler.address}, {counted(n, 'worker')}"


NO_WORKERS_NOTE_S = 30.0  # a cluster without workers for this long gets a line


def _workers(client):
    """The scheduler's number of workers, or None if it cannot be asked."""
    try:
        return len(client.scheduler_info().get("workers", {}))
    except Exception:
        return None


def _wait(futures, store, display, summary, runs, client=None):
    left = dict(futures)
    idle_since, noted, next_ask = None, False, 0.0
    while left:
        if client is not None and time.monotonic() >= next_ask:  # (every few seconds)
            next_ask = time.monotonic() + 5.0
            n = _workers(client)
            if n == 0:
                idle_since = idle_since or time.monotonic()
                if not noted and time.monotonic() - idle_since >= NO_WORKERS_NOTE_S:
                    noted = True
                    display.event("the scheduler has no workers: the queued runs wait until "
                                  "one connects (batch jobs ended? docs/running.md, 'SLURM or "
                                  "PBS')")
            elif n:
                if noted:
                    display.event(f"{counted(n, 'worker')} connected again")
                idle_since, noted = None, False
        for rid, f in list(left.items()):
            st = f.status
            if st == "finished":
                res = f.result()
                del left[rid]
                if res["status"] == COMPLETE:
                    if res.get("computed", True):
                        summary.computed += 1
                    if res.get("resumed_from"):
                        summary.resumed += 1
                    display.done(rid, res)
                else:
                    summary.failed.append((rid, res.get("error", "")))
                    display.failed(rid, res.get("error", ""))
            elif st == "error":
                del left[rid]
                exc = f.exception()
                error = _task_error(exc)
                store.write_failure(rid, runs[rid].spec.flat(), error,
                                    "".join(traceback.format_exception(exc)))
                summary.failed.append((rid, error))
                display.failed(rid, error)
            elif st in ("cancelled", "lost"):
                del left[rid]
                summary.lost += 1
                display.event(f"lost     {rid}: the task was {st} (connection to the cluster "
                              "lost?); run the sweep again to finish it")
        display.tick(left)
        if left:
            time.sleep(0.25)


def _task_error(exc):
    name = type(exc).__name__
    if name == "KilledWorker":
        return (f"KilledWorker: every worker that ran this task died ({exc}); out of memory or "
                "a crash in the worker process")
    return f"{name}: {exc}"


@contextlib.contextmanager
def _quiet_distributed(quiet=True):
    """Dask's and tornado's loggers at CRITICAL while ``quiet``: an interrupted sweep kills its
    workers (``_kill_workers``), and the connections that closes can print Dask's tracebacks
    (CommClosedError) between the sweep's own lines about the interruption (once, in a
    terminal, in a new-user review). Every such logger, since some have levels and handlers
    of their own (distributed.client); restored afterwards."""
    names = ("distributed", "tornado")
    logs = [logging.getLogger(n) for n in names] + [
        logging.getLogger(n) for n in list(logging.root.manager.loggerDict)
        if n.split(".")[0] in names]
    before = [(log, log.level) for log in logs]
    if quiet:
        for log in logs:
            log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for log, level in before:
            log.setLevel(level)


def _shutdown(client, cluster, futures, store, previous, display, summary):
    """Cancel what is left and close what this call started; a second signal forces the exit."""
    def force(signum, frame):
        os._exit(128 + signum)
    main = _main_thread()
    if main:
        old_int = signal.signal(signal.SIGINT, force)
        signal.signal(signal.SIGTERM, force)
    try:
        with _quiet_distributed(bool(summary.interrupted)):
            _close_all(client, cluster, futures, store, summary)
    finally:
        if main:
            signal.signal(signal.SIGINT, old_int)
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def _close_all(client, cluster, futures, store, summary):
    """Cancel the futures left, kill the embedded workers if interrupted, close the client and
    the cluster (``_shutdown``)."""
    for f in futures.values():
        if f.status not in ("finished", "error"):
            with contextlib.suppress(Exception):
                f.cancel()
    if cluster is not None and summary.interrupted:
        _kill_workers(cluster)
    if client is not None:
        with contextlib.suppress(Exception):
            client.close(timeout=10)
    if cluster is not None:
        with contextlib.suppress(Exception):
            cluster.close(timeout=20)
        # the embedded workers are gone: their runs are no longer running
        for rid in futures:
            store.clear_progress(rid)


def _kill_workers(cluster):
    """SIGKILL the embedded cluster's worker processes (our children) so that an interrupted
    sweep stops at once instead of when the running states end; every run keeps its last
    atomic checkpoint, and a partial write is only a temporary file."""
    import psutil
    for nanny in list(getattr(cluster, "workers", {}).values()):
        with contextlib.suppress(Exception):
            pid = nanny.process.process.pid
            if pid and psutil.Process(pid).ppid() == os.getpid():
                os.kill(pid, signal.SIGKILL)


# --- progress display -------------------------------------------------------------------------

def _prior_times(sweep, store, todo):
    """(weight, wall s) of the sweep's runs that were complete before this session, from their
    stored total_wall_time (``sweep.measured_times``): the ETA's speed until a run finishes
    here. The ETA is only a display, so a catalog that cannot be read gives none."""
    ids = {r.run_id for r in todo}
    try:
        t = {rid: s for g in measured_times(store.results, prefer=sweep.name).values()
             for rid, s in g.items()}
    except (OSError, ValueError):
        return []
    return [(_eta_weight(estimate_cost(r.spec)), t[r.run_id])
            for r in sweep.runs if r.run_id not in ids and r.run_id in t]


def _eta_weight(cost):
    """A run's share of the ETA's work: its estimated atom-steps (the lower bound, at least 1),
    the same for the runs of this session and those complete before it."""
    return max(cost.atom_steps_low, 1.0)


class Display:
    """Live progress: runs done / running / failed, each running run's state, an ETA.

    On a terminal a block of lines is redrawn in place about once a second; otherwise each
    event (start, finish, failure) is one line and a status line follows every ``interval``
    seconds.
    """

    MAX_RUNNING_LINES = 16

    def __init__(self, out, sweep, interval=30.0):
        self.out, self.sweep, self.interval = out, sweep, interval
        self.tty = bool(getattr(out, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self.dashboard = None
        self.block = 0
        self.last_draw = 0.0
        self.last_line = time.monotonic()
        self.runs = {}
        self.weights, self.frac, self.frac0 = {}, {}, {}
        self.started, self.running = {}, {}
        self.resume_seen = set()  # runs whose resumption from a checkpoint a poll announced
        self.n_done = self.n_failed = 0
        self.timed = []          # (weight, seconds) of runs computed from scratch here
        self.prior = []          # (weight, seconds) of the sweep's runs complete before
        self.parallel = 1        # most runs seen running at once
        self.session_start = time.time()

    def label(self, run):
        vary = set(self.sweep.varying)
        return " ".join(f"{k}={_fmt(v)}" for k, v in run.params.items() if k in vary)

    def _stamp(self):
        return str(_dt.timedelta(seconds=int(time.monotonic() - self.t0)))

    def event(self, text):
        self._erase()
        print(f"[{self._stamp()}] {text}", file=self.out, flush=True)
        self.block = 0

    def start(self, todo, store, prior=()):
        """``prior``: (weight, wall seconds) of the sweep's runs already complete
        (``_prior_times``), which set the ETA's speed until runs finish here."""
        self.store = store
        self.prior = list(prior)
        for r in todo:
            rid = r.run_id
            self.runs[rid] = r
            cost = estimate_cost(r.spec)
            self.weights[rid] = _eta_weight(cost)
            ck = store.checkpoint_state(rid)
            self.frac[rid] = self.frac0[rid] = (ck / cost.states) if ck and cost.states else 0.0
        self.tick({rid: None for rid in self.runs}, force=True)

    def done(self, rid, res):
        self.n_done += 1
        if res.get("computed", True) and not res.get("resumed_from") and res.get("seconds"):
            self.timed.append((self.weights.get(rid, 1.0), res["seconds"]))
        self.frac[rid] = 1.0
        self.running.pop(rid, None)
        if res.get("resumed_from") and rid in self.started and rid not in self.resume_seen:
            # it was seen starting here, then resumed on another worker, all between two polls
            n_states = res.get("n_states", "?")
            self.event(f"restarted {rid} {self.label(self.runs[rid])}, resuming from checkpoint "
                       f"at state {res['resumed_from']}/{n_states} (its previous worker was "
                       "lost; seen at its completion)")
        how = "computed" if res.get("computed", True) else "found complete"
        extra = ""
        if res.get("resumed_from"):
            extra = f", resumed from state {res['resumed_from']}"
        secs = f" in {res['seconds']:.1f} s" if "seconds" in res else ""
        n = f"{res['n_states']} states " if "n_states" in res else ""
        self.event(f"complete {rid} {self.label(self.runs[rid])}: {n}{how}{secs}{extra}")

    def failed(self, rid, error):
        self.n_failed += 1
        self.frac[rid] = 1.0
        self.running.pop(rid, None)
        first = str(error).strip().splitlines()[0] if str(error).strip() else "(no message)"
        self.event(f"FAILED   {rid} {self.label(self.runs[rid])}: {first}")

    def _poll(self, left):
        running = {}
        for rid in left:
            p = self.store.read_progress(rid)
            if p is None or p["_mtime"] < self.session_start - 1:
                continue
            if time.time() - p["_mtime"] > PROGRESS_STALE_S:
                continue
            where = (p.get("host"), p.get("pid"), p.get("started"))
            if _gone(p):  # its worker died: not running, but its next start is a restart
                self.started.setdefault(rid, where)
                continue
            running[rid] = p
            n = max(int(p.get("n_states") or 1), 1)
            self.frac[rid] = max(self.frac.get(rid, 0.0), min(int(p.get("state") or 0) / n, 1.0))
            if self.started.get(rid) != where:
                again = rid in self.started
                self.started[rid] = where
                resumed = p.get("resumed_from")
                if resumed:
                    self.resume_seen.add(rid)
                note = f", resuming from checkpoint at state {resumed}/{n}" if resumed else ""
                verb = "restarted" if again else "started "
                self.event(f"{verb} {rid} {self.label(self.runs[rid])} on {where[0]} "
                           f"pid {where[1]}{note}" + (" (its previous worker was lost)"
                                                      if again else ""))
        self.running = running
        self.parallel = max(self.parallel, len(running))

    def eta(self):
        """Remaining work (estimated cost x fraction of states left) at the speed seen so far:
        from the runs finished here when there are any (states differ widely in cost, so a
        run's fraction of states done is a poor clock), else from the sweep's runs complete
        before this session (their stored wall times), else from the states done."""
        left = sum(self.weights[r] * (1 - self.frac[r]) for r in self.weights)
        timed = self.timed or self.prior
        if timed:
            per_weight = sum(s for _, s in timed) / sum(w for w, _ in timed)
            return f"ETA ~{_dt.timedelta(seconds=int(left * per_weight / self.parallel))}"
        elapsed = time.monotonic() - self.t0
        made = sum(self.weights[r] * (self.frac[r] - self.frac0[r]) for r in self.weights)
        if made <= 0 or elapsed < 5:
            return "ETA -"
        return f"ETA ~{_dt.timedelta(seconds=int(left / (made / elapsed)))}"

    def _status_lines(self, left):
        n_run = len(self.running)
        queued = len(left) - n_run
        head = (f"{self.sweep.name}: {self.n_done}/{len(self.runs)} done, {n_run} running, "
                f"{self.n_failed} failed, {queued} queued | {self._stamp()} elapsed, {self.eta()}")
        if self.dashboard:
            head += f" | dashboard {self.dashboard}"
        lines = [head]
        for rid, p in list(self.running.items())[: self.MAX_RUNNING_LINES]:
            lines.append(f"  {rid} {self.label(self.runs[rid])}  {_progress_text(p)}")
        if n_run > self.MAX_RUNNING_LINES:
            lines.append(f"  ... and {n_run - self.MAX_RUNNING_LINES} more running")
        return lines

    def tick(self, left, force=False):
        now = time.monotonic()
        if not force and now - self.last_draw < 1.0:
            return
        self.last_draw = now
        self._poll(left)
        if self.tty:
            self._erase()
            lines = self._status_lines(left)
            self.out.write("\n".join(lines) + "\n")
            self.out.flush()
            self.block = len(lines)
        elif force or now - self.last_line >= self.interval:
            self.last_line = now
            lines = self._status_lines(left)
            print(f"[{self._stamp()}] " + "; ".join(x.strip() for x in lines), file=self.out,
                  flush=True)

    def _erase(self):
        if self.tty and self.block:
            self.out.write("\x1b[1A\x1b[2K" * self.block)
            self.block = 0

    def final(self, s):
        parts = [f"{s.complete}/{s.n_runs} complete ({s.computed} computed, {s.skipped} already "
                 f"done, {s.shared} shared from other sweeps"]
        if s.resumed:
            parts[0] += f", {s.resumed} resumed from checkpoints"
        parts[0] += ")"
        if s.corrupt:
            parts.append(f"{counted(s.corrupt, 'corrupt file')} moved aside and recomputed")
        if s.failed:
            parts.append(f"{len(s.failed)} failed (runs/<run_id>.error.json)")
        if s.lost:
            parts.append(f"{s.lost} lost")
        if s.interrupted:
            parts.append(f"interrupted by {s.interrupted}")
        self.event(f"sweep {s.sweep}: " + "; ".join(parts))

    def close(self):
        self._erase()
        with contextlib.suppress(Exception):
            self.out.flush()


def _progress_text(p):
    n = p.get("n_states") or "?"
    text = f"state {p.get('state', 0)}/{n}"
    if p.get("branch"):
        text += f" {p['branch']}"
    if p.get("p_target") is not None:
        text += f" p_target={p['p_target']:.4g}"
    elif p.get("phi") is not None:
        text += f" phi={p['phi']:.4f}"
    return text


def _fmt(v):
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)
