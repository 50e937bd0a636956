"""Sweep throughput through the workflow runner: one vs two workers (issue 10 item 4, issue 5).

    python benchmarks/sweep_throughput.py              # 8 equal runs, 1 and 2 workers, twice
    python benchmarks/sweep_throughput.py --quick      # smaller runs

Eight equal runs (seeds 1..8 of one small phi protocol: N = 256, alpha = 0.001, phi 0.30 ->
0.70 -> 0.55 in steps of 0.005, converged relaxation, linear-response G at every state) are run
by ``workflow.runner.run_sweep`` on the embedded LocalCluster (processes, one thread each) with
1 and with 2 workers, each time into a fresh results directory, ``--repeats`` times.

Figures:
- wall time of the sweep and throughput (runs per hour); speedup T(1 worker) / T(2 workers);
- ``engine_s``: the sum over runs of the engine's own time (``total_wall_time`` attribute of
  each stored dataset, measured inside the worker);
- Dask overhead per run = (k T(k workers) - engine_s) / runs: everything that is not the engine
  (cluster start and stop, task dispatch, worker start-up and Numba cache loading, netCDF
  writes, progress files, idle time at the tail), per run;
- the same eight runs in this process, one after the other, with ``engine.run`` (no Dask, no
  store): the serial baseline;
- the marginal overhead: the cost of one more (tiny) run in a running one-worker sweep, with the
  cluster and worker start-up separated out (``marginal_overhead``);
- the start and stop of an empty LocalCluster of k workers, and a fresh process's imports and
  the extra time of its first run (loading the Numba cache), for reference.
Two workers can reach 2x only on two otherwise idle cores: the load averages are recorded, and
on a shared machine the speedup is a lower bound.
"""

import argparse
import io
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

SWEEP = """
name = "{name}"
description = "benchmark: equal small runs"
[grid]
seed = {seeds}
[defaults]
N = {N}
alpha = 0.001
protocol = "phi"
[phi]
phi_initial = 0.30
phi_max = {phi_max}
phi_min = {phi_min}
dphi = {dphi}
[relax]
mode = "converged"
time = 100.0
time_max = 2000.0
force_tol = 1e-9
[measure]
G = {{ method = "linear_response", every = 1 }}
[engine]
dt = 0.05
eta = 1.0
[checkpoint]
every_states = 10
every_seconds = 60.0
"""


def make_sweep(name, N, dphi, runs=8, phi_max=0.70, phi_min=0.55):
    import tomllib
    from workflow.sweep import parse_sweep
    text = SWEEP.format(name=name, N=N, dphi=dphi, seeds=list(range(1, runs + 1)),
                        phi_max=phi_max, phi_min=phi_min)
    return parse_sweep(tomllib.loads(text), f"<{name}>", text)


def engine_seconds(results_dir, sweep):
    import xarray as xr
    total = 0.0
    for rid in sweep.run_ids:
        path = Path(results_dir) / sweep.name / "runs" / f"{rid}.nc"
        with xr.open_dataset(path) as ds:
            total += float(ds.attrs["total_wall_time"])
    return total


def sweep_once(workers, N, dphi, **kw):
    from workflow.runner import run_sweep
    with tempfile.TemporaryDirectory(prefix="jamsweep-throughput-") as td:
        sweep = make_sweep("throughput", N, dphi, **kw)
        with C.Load() as ld:
            t0 = time.perf_counter()
            summary = run_sweep(sweep, td, workers=workers, out=io.StringIO(), interval=3600)
            wall = time.perf_counter() - t0
        if summary.exit_code or summary.computed != len(sweep.runs):
            raise RuntimeError(f"sweep failed: {summary}")
        eng = engine_seconds(td, sweep)
    n = len(sweep.runs)
    return {"workers": workers, "runs": n, "wall_s": wall, "engine_s": eng,
            "runs_per_hour": 3600 * n / wall,
            "dask_overhead_per_run_s": (workers * wall - eng) / n, **ld.record}


def serial_baseline(N, dphi):
    import engine
    sweep = make_sweep("throughput", N, dphi)
    engine.run(sweep.specs[0])  # load the kernels
    with C.Load() as ld:
        t0 = time.perf_counter()
        for spec in sweep.specs:
            engine.run(spec)
        wall = time.perf_counter() - t0
    return {"runs": len(sweep.specs), "wall_s": wall, "per_run_s": wall / len(sweep.specs),
            **ld.record}


FRESH = """
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {here!r})
import sweep_throughput as S
import engine
t_import = time.perf_counter() - t0
spec = S.make_sweep("throughput", {N}, {dphi}).specs[0]
t1 = time.perf_counter(); engine.run(spec); first = time.perf_counter() - t1
t2 = time.perf_counter(); engine.run(spec); second = time.perf_counter() - t2
print(json.dumps({{"import_s": t_import, "first_run_s": first, "second_run_s": second}}))
"""


def fresh_process(N, dphi):
    """A new worker's fixed cost: imports and loading the Numba cache on its first run."""
    import json
    import subprocess
    code = FRESH.format(here=str(Path(__file__).resolve().parent), N=N, dphi=dphi)
    p = subprocess.run([sys.executable, "-c", code], env=C.single_thread_env(),
                       capture_output=True, text=True)
    r = json.loads(p.stdout.strip().splitlines()[-1])
    r["first_run_extra_s"] = r["first_run_s"] - r["second_run_s"]
    return r


def marginal_overhead(small=4, large=24):
    """The cost of one more task in a running sweep, without the one-time start-up.

    Sweeps of ``small`` and of ``large`` tiny runs (N = 64, phi 0.30 -> 0.32 -> 0.31 in steps of
    0.01: a few ms of engine time each) on one worker: (T_large - T_small - engine time of the
    extra runs) / (large - small) is the per-run overhead of dispatch, result and progress files,
    netCDF write and lock handling; the cluster and worker start-up cancel in the difference.
    """
    a = sweep_once(1, 64, 0.01, runs=small, phi_max=0.32, phi_min=0.31)
    b = sweep_once(1, 64, 0.01, runs=large, phi_max=0.32, phi_min=0.31)
    per_run = (b["wall_s"] - a["wall_s"] - (b["engine_s"] - a["engine_s"])) / (large - small)
    return {"small": a, "large": b, "per_run_s": per_run,
            "fixed_s": a["wall_s"] - a["engine_s"] - small * per_run}


def empty_cluster(workers):
    from distributed import Client, LocalCluster
    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0")
    client = Client(cluster)
    t_up = time.perf_counter() - t0
    client.close()
    cluster.close()
    return {"workers": workers, "start_s": t_up, "start_stop_s": time.perf_counter() - t0}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 128, dphi = 0.01")
    ap.add_argument("--N", type=int, default=256)
    ap.add_argument("--dphi", type=float, default=0.005)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json")
    ns = ap.parse_args(argv)
    N, dphi = (128, 0.01) if ns.quick else (ns.N, ns.dphi)
    out = {"machine": C.machine(), "provenance": C.provenance(), "command": " ".join(sys.argv),
           "N": N, "dphi": dphi}
    out["empty_cluster"] = [empty_cluster(k) for k in (1, 2)]
    out["serial_in_process"] = serial_baseline(N, dphi)
    out["fresh_process"] = fresh_process(N, dphi)
    out["marginal_overhead"] = m = marginal_overhead()
    print(f"marginal Dask overhead {m['per_run_s']:.3f} s/run, fixed {m['fixed_s']:.1f} s",
          file=sys.stderr, flush=True)
    runs = []
    for _ in range(ns.repeats):
        for k in (1, 2):
            r = sweep_once(k, N, dphi)
            runs.append(r)
            print(f"{k} worker(s): {r['wall_s']:.1f} s, engine {r['engine_s']:.1f} s, overhead "
                  f"{r['dask_overhead_per_run_s']:.2f} s/run, load {r['load_after']}",
                  file=sys.stderr, flush=True)
    out["sweeps"] = runs
    best = {k: min((r for r in runs if r["workers"] == k), key=lambda r: r["wall_s"])
            for k in (1, 2)}
    out["best"] = best
    out["speedup_2_over_1"] = best[1]["wall_s"] / best[2]["wall_s"]
    out["load_at_end"] = C.loadavg()
    print(C.dump(out, ns.json or C.OUT / "sweep_throughput.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
