"""The Dask runner and the results store, with real processes on 127.0.0.1.

Sweeps here are tiny (N = 80-100, phi 0.30 -> 0.62/0.66 -> 0.50): the "slow" sweep's runs take a
few seconds each, long enough to be interrupted or have their worker killed mid-run.
"""

import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from workflow import runner
from workflow.store import Store, check_run_file
from workflow.sweep import load_sweep

BIN = os.path.dirname(sys.executable)
JAMSWEEP = os.path.join(BIN, "jamsweep")
DASK = os.path.join(BIN, "dask")

SLOW = """\
name = "{name}"
[grid]
alpha = [0.0, 0.001]
N = [100]
seed = {seeds}
[phi]
phi_initial = 0.3
phi_max = 0.66
phi_min = 0.5
dphi = 0.005
[relax]
mode = "fixed"
time = 250.0
[measure]
G = {{ method = "linear_response" }}
[checkpoint]
every_states = 5
"""

TINY = """\
name = "{name}"
[grid]
alpha = [0.0, 0.001]
N = [80]
seed = {seeds}
[phi]
phi_initial = 0.3
phi_max = 0.62
phi_min = 0.5
dphi = 0.02
[relax]
mode = "fixed"
time = 10.0
[measure]
G = {{ method = "linear_response" }}
[checkpoint]
every_states = 1
"""

#: Variables that are not physics (timings) and may differ between equal runs.
TIMING = {"wall_time"}


def write_sweep(directory, template, name, **kw):
    p = Path(directory) / f"{name}.toml"
    p.write_text(template.format(name=name, **kw))
    return p


def env():
    e = dict(os.environ)
    e.update(NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return e


def jamsweep(*args, timeout=300, check=True):
    r = subprocess.run([JAMSWEEP, *map(str, args)], capture_output=True, text=True,
                       timeout=timeout, env=env())
    if check and r.returncode != 0:
        raise AssertionError(f"jamsweep {args} -> {r.returncode}\n{r.stdout}\n{r.stderr}")
    return r


def wait_for(cond, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def physics(path):
    with xr.open_dataset(path, engine="netcdf4") as ds:
        ds = ds.load()
    return ds


def assert_same_runs(reference, results, sweep, n):
    """The n runs of ``sweep`` in ``results`` equal the same runs in ``reference`` (physics only)."""
    ra = Path(reference) / "slow" / "runs"
    rb = Path(results) / sweep / "runs"
    names = sorted(p.name for p in rb.glob("*.nc"))
    assert len(names) == n
    assert set(names) <= {p.name for p in ra.glob("*.nc")}
    for n in names:
        a, b = physics(ra / n), physics(rb / n)
        assert set(a.data_vars) == set(b.data_vars)
        for v in a.variables:
            if v in TIMING:
                continue
            np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=f"{n}: {v}")
        assert a.attrs["run_id"] == b.attrs["run_id"] == n[:-3]


def stamps(results, sweep):
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_ino)
            for p in (Path(results) / sweep / "runs").glob("*.nc")}


# --- fixtures -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """The slow sweep computed once, uninterrupted, on the embedded LocalCluster (2 workers)."""
    d = tmp_path_factory.mktemp("clean")
    sweep = write_sweep(d, SLOW, "slow", seeds="[1, 2]")
    results = d / "results"
    r = jamsweep("run", sweep, "--results", results, "--workers", 2)
    return sweep, results, r


@pytest.fixture(scope="module")
def external_cluster(tmp_path_factory):
    """`dask scheduler` and two `dask worker --nthreads 1` as separate processes on 127.0.0.1."""
    d = tmp_path_factory.mktemp("cluster")
    sf = d / "scheduler.json"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--dashboard-address", "127.0.0.1:0", "--scheduler-file", sf],
                              env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        wait_for(lambda: sf.exists() and sf.stat().st_size > 0, 60, "the scheduler file")
        for _ in range(2):
            procs.append(subprocess.Popen(
                [DASK, "worker", "--scheduler-file", sf, "--nthreads", "1", "--host",
                 "127.0.0.1", "--dashboard-address", "127.0.0.1:0"], env=env(),
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client
        with Client(scheduler_file=str(sf), timeout="30s") as c:
            wait_for(lambda: len(c.scheduler_info(n_workers=-1)["workers"]) == 2, 60,
                     "two workers")
        address = json.loads(sf.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        yield sf, address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


# --- the embedded cluster -------------------------------------------------------------------------

def test_local_cluster_completes(clean):
    sweep, results, r = clean
    sw = load_sweep(sweep)
    root = results / "slow"
    assert "embedded LocalCluster tcp://127.0.0.1:" in r.stdout
    assert "dashboard http://127.0.0.1:" in r.stdout
    assert "4/4 complete (4 computed" in r.stdout
    for rid in sw.run_ids:
        p = root / "runs" / f"{rid}.nc"
        assert check_run_file(p, rid) is None
        ds = physics(p)
        assert ds.attrs["status"] == "complete" and ds.attrs["sweep"] == "slow"
        assert ds.sizes["state"] == 105 and np.all(np.isfinite(ds["p"].values))
    # the sweep's copy and plan
    assert (root / "sweep.toml").read_text() == sweep.read_text()
    plan = json.loads((root / "plan.json").read_text())
    assert [x["run_id"] for x in plan["runs"]] == sw.run_ids
    # nothing pickled: only text, netCDF and numpy files, and no leftovers
    names = [p.name for p in root.rglob("*") if p.is_file()]
    assert all(n.endswith((".toml", ".json", ".nc")) for n in names), names
    assert not list((root / "checkpoints").iterdir())


def test_rerun_recomputes_nothing(clean, tmp_path):
    sweep, results, _ = clean
    before = stamps(results, "slow")
    r = jamsweep("run", sweep, "--results", results, "--workers", 2)
    assert "4 runs already complete, skipped" in r.stdout
    assert "all 4 runs complete" in r.stdout
    assert "cluster:" not in r.stdout          # no cluster is even started
    assert stamps(results, "slow") == before


# --- an external cluster --------------------------------------------------------------------------

def test_external_cluster_completes(external_cluster, tmp_path):
    sf, address = external_cluster
    sweep = write_sweep(tmp_path, TINY, "tiny", seeds="[1, 2]")
    results = tmp_path / "results"
    r = jamsweep("run", sweep, "--results", results, "--scheduler", address)
    assert f"scheduler {address}, 2 workers" in r.stdout
    assert "4/4 complete (4 computed" in r.stdout
    for rid in load_sweep(sweep).run_ids:
        assert check_run_file(results / "tiny" / "runs" / f"{rid}.nc", rid) is None
    # the same through --scheduler-file: everything is already there
    r = jamsweep("run", sweep, "--results", results, "--scheduler-file", sf)
    assert "all 4 runs complete" in r.stdout


def test_worker_killed_mid_run(external_cluster, clean, tmp_path):
    """SIGKILL the worker process computing a run: the task is rescheduled, resumes from its
    checkpoint, and every run equals the uninterrupted sweep's."""
    _, address = external_cluster
    _, clean_results, _ = clean
    sweep = write_sweep(tmp_path, SLOW, "killed", seeds="[1]")
    results = tmp_path / "results"
    store = Store(results, "killed")
    proc = subprocess.Popen([JAMSWEEP, "run", str(sweep), "--results", str(results),
                             "--scheduler", address],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env())
    try:
        def victim():
            for rid in load_sweep(sweep).run_ids:
                p = store.read_progress(rid)
                if p and 10 <= p["state"] <= 50 and store.checkpoint_path(rid).exists():
                    return rid, p["pid"]
        rid, pid = wait_for(victim, 120, "a run in the middle of its states")
        os.kill(pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    assert f"restarted {rid}" in out and "resuming from checkpoint" in out, out
    assert "2/2 complete" in out, out
    assert_same_runs(clean_results, results, "killed", 2)


# --- interruption and resumption ------------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_and_resume(sig, clean, tmp_path):
    """One worker, two runs: interrupt while the second is half-way, run again."""
    _, clean_results, _ = clean
    sweep = write_sweep(tmp_path, SLOW, "slow", seeds="[1]")
    results = tmp_path / "results"
    store = Store(results, "slow")
    ids = load_sweep(sweep).run_ids
    proc = subprocess.Popen([JAMSWEEP, "run", str(sweep), "--results", str(results),
                             "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env())
    try:
        def moment():
            done = [r for r in ids if store.nc_path(r).exists()]
            mid = [r for r in ids if r not in done and store.checkpoint_path(r).exists()
                   and (store.read_progress(r) or {}).get("state", 99) <= 40]
            return (done, mid) if done and mid else None
        wait_for(moment, 120, "one finished run and one with a checkpoint")
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    name = signal.Signals(sig).name
    assert proc.returncode == 128 + sig, out
    assert f"interrupted by {name}" in out, out
    finished = stamps(results, "slow")
    assert len(finished) == 1, out
    resumable = [r for r in ids if store.checkpoint_path(r).exists()]
    assert len(resumable) == 1, "the interrupted run keeps its checkpoint"
    k = store.checkpoint_state(resumable[0])
    assert 5 <= k < 105
    assert not [r for r in ids if store.status(r)[0] == "running"]   # nothing left running

    r = jamsweep("run", sweep, "--results", results, "--workers", 1)
    assert "1 run already complete, skipped" in r.stdout
    assert f"complete {resumable[0]}" in r.stdout and f"resumed from state {k}" in r.stdout
    assert "1 resumed from checkpoints" in r.stdout
    after = stamps(results, "slow")
    assert {k: after[k] for k in finished} == finished     # nothing finished was recomputed
    assert_same_runs(clean_results, results, "slow", 2)    # the resumed run is identical


# --- damaged files --------------------------------------------------------------------------------

def test_corrupt_files_detected_and_recomputed(clean, tmp_path):
    sweep, clean_results, _ = clean
    results = tmp_path / "results"
    shutil.copytree(clean_results, results)
    ids = load_sweep(sweep).run_ids
    store = Store(results, "slow")
    truncated, no_attrs = ids[0], ids[1]
    p = store.nc_path(truncated)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    ds = physics(store.nc_path(no_attrs))
    del ds.attrs["run_id"], ds.attrs["status"]
    store.nc_path(no_attrs).unlink()
    ds.to_netcdf(store.nc_path(no_attrs), engine="netcdf4")
    untouched = {k: v for k, v in stamps(results, "slow").items()
                 if k not in (f"{truncated}.nc", f"{no_attrs}.nc")}

    st = jamsweep("status", "--results", results, check=False)
    assert st.returncode == 1  # corrupt runs need attention
    st = st.stdout
    assert st.count("corrupt") >= 2 and "missing attributes run_id, status" in st

    r = jamsweep("run", sweep, "--results", results, "--workers", 2)
    assert f"corrupt  {truncated}" in r.stdout and f"corrupt  {no_attrs}" in r.stdout
    assert "moved aside" in r.stdout and "2 corrupt files moved aside and recomputed" in r.stdout
    assert (store.runs / f"{truncated}.nc.corrupt").exists()
    assert (store.runs / f"{no_attrs}.nc.corrupt").exists()
    after = stamps(results, "slow")
    assert {k: after[k] for k in untouched} == untouched
    assert_same_runs(clean_results, results, "slow", 4)


def test_check_run_file(tmp_path):
    assert check_run_file(tmp_path / "none.nc") == "no such file"
    (tmp_path / "garbage.nc").write_bytes(b"not a netcdf file at all")
    assert check_run_file(tmp_path / "garbage.nc").startswith("unreadable")
    ds = xr.Dataset({"p": ("state", [1.0])}, attrs={"run_id": "a", "status": "complete"})
    ds.to_netcdf(tmp_path / "a.nc", engine="netcdf4")
    assert "missing variables" in check_run_file(tmp_path / "a.nc", "a")
    assert "does not match" in check_run_file(tmp_path / "a.nc", "b")


# --- failures and shared runs (in-process cluster of threads) ---------------------------------------

@pytest.fixture
def thread_client():
    from distributed import Client
    with Client(processes=False, n_workers=2, threads_per_worker=1, dashboard_address=None) as c:
        yield c


def test_failed_run_recorded_others_complete(tmp_path, monkeypatch, thread_client):
    from engine.errors import EngineError
    sweep = load_sweep(write_sweep(tmp_path, TINY, "tiny", seeds="[1, 2]"))
    results = tmp_path / "results"
    Checkpoint, real_run = runner._engine()

    def failing_run(spec, **kw):
        if spec.seed == 2:
            raise EngineError("injected blow-up", step=7, phi=0.5, run_id=spec.run_id)
        return real_run(spec, **kw)

    monkeypatch.setattr(runner, "_engine", lambda: (Checkpoint, failing_run))
    out = io.StringIO()
    s = runner.run_sweep(sweep, results, client=thread_client, out=out)
    text = out.getvalue()
    assert s.exit_code == 1 and len(s.failed) == 2 and s.computed == 2, text
    assert "FAILED" in text and "injected blow-up" in text
    store = Store(results, "tiny")
    for r in sweep.runs:
        if r.spec.seed == 2:
            rec = json.loads(store.error_path(r.run_id).read_text())
            assert rec["status"] == "failed" and rec["run_id"] == r.run_id
            assert rec["sweep"] == "tiny" and rec["spec"] == r.spec.flat()
            assert "EngineError: injected blow-up" in rec["error"] and "step=7" in rec["error"]
            assert not store.nc_path(r.run_id).exists()
            assert store.status(r.run_id)[0] == "failed"
        else:
            assert store.is_complete(r.run_id)
    # fixed: the rerun retries the failed runs only and removes their failure records
    monkeypatch.undo()
    before = stamps(results, "tiny")
    out = io.StringIO()
    s = runner.run_sweep(sweep, results, client=thread_client, out=out)
    assert s.exit_code == 0 and s.computed == 2 and s.skipped == 2, out.getvalue()
    assert "failed before, running again" in out.getvalue()
    assert not list(store.runs.glob("*.error.json"))
    after = stamps(results, "tiny")
    assert {k: after[k] for k in before} == before


def test_shared_runs_are_linked(tmp_path, thread_client):
    results = tmp_path / "results"
    a = load_sweep(write_sweep(tmp_path, TINY, "a", seeds="[1, 2]"))
    assert runner.run_sweep(a, results, client=thread_client, out=io.StringIO()).exit_code == 0
    b = load_sweep(write_sweep(tmp_path, TINY, "b", seeds="[2, 3]"))
    out = io.StringIO()
    s = runner.run_sweep(b, results, client=thread_client, out=out)
    assert s.exit_code == 0 and s.shared == 2 and s.computed == 2, out.getvalue()
    assert "linked from sweep a" in out.getvalue()
    shared = set(a.run_ids) & set(b.run_ids)
    assert len(shared) == 2
    for rid in shared:
        pa, pb = results / "a" / "runs" / f"{rid}.nc", results / "b" / "runs" / f"{rid}.nc"
        assert pa.stat().st_ino == pb.stat().st_ino     # one file, two names


def test_unreadable_checkpoint_starts_over(tmp_path, thread_client):
    sweep = load_sweep(write_sweep(tmp_path, TINY, "tiny", seeds="[1]"))
    results = tmp_path / "results"
    store = Store(results, "tiny")
    store.checkpoints.mkdir(parents=True)
    rid = sweep.run_ids[0]
    store.checkpoint_path(rid).write_bytes(b"PK\x03\x04 truncated")
    res = runner.execute_run(sweep.runs[0].spec.model_dump_json(), str(results), "tiny")
    assert res["status"] == "complete" and "unreadable checkpoint" in res["note"]
    assert store.is_complete(rid)
    assert (store.checkpoints / f"{rid}.npz.corrupt").exists()
    # a second call finds the result and computes nothing
    assert runner.execute_run(sweep.runs[0].spec.model_dump_json(), str(results),
                              "tiny")["computed"] is False


def test_checkpoint_of_another_engine_is_not_resumed(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, TINY, "tiny", seeds="[1]"))
    results = tmp_path / "results"
    store = Store(results, "tiny")
    store.checkpoints.mkdir(parents=True)
    rid = sweep.run_ids[0]
    np.savez(store.checkpoint_path(rid), next=np.array(3))
    store.write_engine_stamp(rid, {"sources": "an older engine", "version": "0", "git_commit": "x"})
    res = runner.execute_run(sweep.runs[0].spec.model_dump_json(), str(results), "tiny")
    assert res["status"] == "complete" and res["resumed_from"] is None
    assert "written by a different engine" in res["note"]
    assert (store.checkpoints / f"{rid}.npz.stale-engine").exists()
    assert not store.engine_stamp_path(rid).exists()
    assert physics(store.nc_path(rid)).sizes["state"] == 23


def test_display_reports_a_restart_it_saw_only_at_completion():
    """A run seen starting, then killed and resumed elsewhere between two polls (a fast run):
    its completion still reports the restart from the checkpoint, once; a restart the poll
    saw is not reported twice."""
    from types import SimpleNamespace as NS
    progress = {}
    store = NS(read_progress=lambda rid: progress.get(rid))
    out = io.StringIO()
    d = runner.Display(out, NS(varying=["alpha"]))
    d.store = store
    d.runs = {"fast": NS(params={"alpha": 0.0}), "slow": NS(params={"alpha": 0.001})}

    def prog(pid, resumed=None):
        return {"_mtime": time.time(), "state": 10, "n_states": 105, "host": "h", "pid": pid,
                "started": pid, "resumed_from": resumed}

    progress = {"fast": prog(1), "slow": prog(2)}
    d._poll(["fast", "slow"])
    progress["slow"] = prog(3, resumed=30)  # the poll sees this restart
    d._poll(["fast", "slow"])
    d.done("fast", {"resumed_from": 30, "n_states": 105, "seconds": 0.8})
    d.done("slow", {"resumed_from": 30, "n_states": 105, "seconds": 0.8})
    text = out.getvalue()
    fast = [line for line in text.splitlines() if "restarted fast" in line]
    assert len(fast) == 1 and "resuming from checkpoint at state 30/105" in fast[0]
    assert text.index("restarted fast") < text.index("complete fast")
    assert text.count("restarted slow") == 1


def test_display_does_not_count_a_dead_writer_as_running():
    """A progress file whose writer ran on this host and is no longer a process (its worker
    was killed) is not shown as running, though its heartbeat is still fresh; the run's next
    start is reported as a restart."""
    import socket
    from types import SimpleNamespace as NS
    try:  # a pid no process can have (one of an exited process could be reused)
        dead_pid = int(Path("/proc/sys/kernel/pid_max").read_text()) + 1
    except OSError:
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait()
        dead_pid = dead.pid
    live = {"_mtime": time.time(), "state": 10, "n_states": 105, "host": socket.gethostname(),
            "pid": os.getpid(), "started": 1, "resumed_from": None}
    progress = {"alive": live, "killed": dict(live, pid=dead_pid)}
    d = runner.Display(io.StringIO(), NS(varying=["alpha"]))
    d.store = NS(read_progress=lambda rid: progress.get(rid))
    d.runs = {"alive": NS(params={"alpha": 0.0}), "killed": NS(params={"alpha": 0.001})}
    d._poll(["alive", "killed"])
    assert set(d.running) == {"alive"}
    # its next start, elsewhere, is a restart
    progress["killed"] = dict(live, started=2, resumed_from=30)
    d._poll(["alive", "killed"])
    assert set(d.running) == {"alive", "killed"}
    assert "restarted killed" in d.out.getvalue()


def test_a_cluster_without_workers_is_reported(monkeypatch):
    """While the scheduler has no workers (batch jobs ended, the last worker killed) the queue
    waits: one line says so, and another when workers are back."""
    from types import SimpleNamespace as NS
    monkeypatch.setattr(runner, "NO_WORKERS_NOTE_S", 0.0)
    monkeypatch.setattr(time, "sleep", lambda s: None)
    polls = {"n": 0}

    class Future:
        @property
        def status(self):
            polls["n"] += 1
            return "finished" if polls["n"] > 40 else "pending"

        def result(self):
            return {"status": "complete", "n_states": 1, "seconds": 0.1}

    class Client:
        def scheduler_info(self):
            return {"workers": {} if polls["n"] < 20 else {"w": None}}

    clock = {"t": 0.0}
    monkeypatch.setattr(time, "monotonic", lambda: clock.__setitem__("t", clock["t"] + 1.0)
                        or clock["t"])
    out = io.StringIO()
    d = runner.Display(out, NS(varying=["alpha"], name="s", runs=[]))
    d.store = NS(read_progress=lambda rid: None)
    d.runs = {"r": NS(params={"alpha": 0.0})}
    d.weights, d.frac, d.frac0 = {"r": 1.0}, {"r": 0.0}, {"r": 0.0}
    summary = runner.Summary("s", 1)
    runner._wait({"r": Future()}, None, d, summary, {"r": None}, Client())
    text = out.getvalue()
    assert text.count("the scheduler has no workers") == 1
    assert "1 worker connected again" in text
    assert text.index("no workers") < text.index("connected again")


def test_a_server_that_never_answers_is_a_clear_error(monkeypatch):
    """--scheduler at a port where something accepts connections but never speaks Dask's
    protocol (the dashboard's, say) hung for ever: Client's timeout does not cover the
    handshake. It is now a TimeoutError after twice CONNECT_TIMEOUT_S."""
    import socket
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 1.0)
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        t0 = time.monotonic()
        with pytest.raises(TimeoutError, match="not a Dask scheduler"):
            runner._connect(f"tcp://127.0.0.1:{server.getsockname()[1]}", None, 1, 1)
        assert time.monotonic() - t0 < 10


def test_dashboard_is_reported_only_where_it_serves(external_cluster, tmp_path):
    """The run's status line names the dashboard only if its page answers: a scheduler started
    with --no-dashboard still has a dashboard_link (from the configuration) and still answers
    on that port, but not with the dashboard."""
    from distributed import Client

    from workflow.runner import _dashboard
    sf, _ = external_cluster
    with Client(scheduler_file=str(sf), timeout="30s") as c:
        assert _dashboard(c).startswith("http://127.0.0.1:")
    sf2 = tmp_path / "bare.json"
    proc = subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                             "--no-dashboard", "--scheduler-file", sf2], env=env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: sf2.exists() and sf2.stat().st_size > 0, 60, "the scheduler file")
        with Client(scheduler_file=str(sf2), timeout="30s") as c:
            assert c.dashboard_link  # (made up from the configuration)
            assert _dashboard(c) is None
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_eta_starts_from_the_sweeps_runs_complete_before(tmp_path):
    """A sweep resumed with some runs complete: their stored wall times, per unit of estimated
    cost, set the ETA's speed until a run finishes in this session; then that run's does."""
    from types import SimpleNamespace as NS
    from workflow.sweep import estimate_cost
    sweep = load_sweep(write_sweep(tmp_path, TINY, "tiny", seeds="[1, 2, 3]"))
    store = Store(tmp_path / "results", sweep.name)
    store.prepare(sweep)
    done, *todo = sweep.runs
    _, run = runner._engine()
    store.write_dataset(run(done.spec, sweep=sweep.name), done.run_id)
    with xr.open_dataset(store.nc_path(done.run_id), engine="netcdf4") as ds:
        t = float(ds.attrs["total_wall_time"])
    w = max(estimate_cost(done.spec).atom_steps_low, 1.0)
    prior = runner._prior_times(sweep, store, todo)
    assert prior == [(w, t)]
    d = runner.Display(io.StringIO(), NS(varying=["seed"], name=sweep.name, runs=sweep.runs))
    d.start(todo, store, prior=prior)
    left = sum(max(estimate_cost(r.spec).atom_steps_low, 1.0) for r in todo)
    assert d.eta() == f"ETA ~{runner._dt.timedelta(seconds=int(left * t / w))}"
    # a run finished here takes over: the work left at its own speed
    d.done(todo[0].run_id, {"seconds": 1000.0, "n_states": 3})
    left = sum(d.weights[r.run_id] for r in todo[1:])
    eta = int(left * 1000.0 / d.weights[todo[0].run_id])
    assert d.eta() == f"ETA ~{runner._dt.timedelta(seconds=eta)}"
    # without any: the states done (here none yet) decide
    d2 = runner.Display(io.StringIO(), NS(varying=["seed"], name=sweep.name, runs=sweep.runs))
    d2.start(todo, store)
    assert d2.eta() == "ETA -"


def test_dask_logs_are_quiet_only_while_an_interrupted_sweep_shuts_down():
    """``_shutdown``: Dask's loggers (distributed.client has a level and a handler of its own)
    and tornado's drop errors while an interrupted sweep closes its client, and only then."""
    import logging
    from types import SimpleNamespace
    from workflow import runner
    pytest.importorskip("distributed")  # (its loggers set up as the runner meets them)
    got = []

    class Keep(logging.Handler):
        def emit(self, record):
            got.append(record.name)

    class Client:
        def close(self, timeout):
            for name in ("distributed.client", "distributed.batched", "tornado.application"):
                logging.getLogger(name).error("CommClosedError")

    keep = Keep()
    names = ("distributed.client", "distributed.batched", "tornado.application")
    for name in names:
        logging.getLogger(name).addHandler(keep)
    try:
        for interrupted in ("SIGINT", None):
            got.clear()
            runner._shutdown(Client(), None, {}, None, {}, None,
                             SimpleNamespace(interrupted=interrupted))
            assert set(got) == (set() if interrupted else set(names)), (interrupted, got)
    finally:
        for name in names:
            logging.getLogger(name).removeHandler(keep)
