"""The jamsweep command line: validate, status, option checks, delegated subcommands."""

import json
import os
import subprocess
import sys
import time
import types

import numpy as np
import pytest

from engine.spec import RunSpec
from workflow import cli
from workflow.store import Store
from workflow.sweep import THROUGHPUT_ATOM_STEPS_PER_S, estimate_cost, load_sweep

SWEEP = """\
name = "c"
description = "cli test"
[grid]
alpha = [0.0, 0.001]
N = [80]
seed = [1, 2, 3]
[phi]
phi_initial = 0.3
phi_max = 0.62
phi_min = 0.5
dphi = 0.02
[relax]
mode = "converged"
time = 10.0
time_max = 50.0
[measure]
G = { method = "none" }
"""


@pytest.fixture
def sweep_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(SWEEP)
    return p


def test_validate_prints_plan_runs_nothing(sweep_file, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["validate", str(sweep_file), "--workers", "2"]) == 0
    out = capsys.readouterr().out
    sw = load_sweep(sweep_file)
    assert f"sweep c ({sweep_file}): 6 runs - cli test" in out
    for rid in sw.run_ids:
        assert rid in out
    assert "varies: alpha = [0.0, 0.001]" in out and "varies: seed = [1, 2, 3]" in out
    assert "single-valued axes: N = 80" in out
    assert 'relax_mode = "converged"' in out
    # cost: 23 states x (10 .. 50)/0.05 steps x 80 atoms per run
    lo, hi = 6 * 23 * 200 * 80, 6 * 23 * 1000 * 80
    assert f"estimated cost: {lo:.3g}-{hi:.3g} atom-steps" in out
    assert f"{THROUGHPUT_ATOM_STEPS_PER_S:.3g} atom-steps/s" in out and "on 2 workers" in out
    assert "nothing was run" in out
    assert not (tmp_path / "results").exists()
    # against a results directory that a first run would create: nothing complete, nothing made
    assert cli.main(["validate", str(sweep_file), "--results", str(tmp_path / "new")]) == 0
    assert "nothing was run" in capsys.readouterr().out and not (tmp_path / "new").exists()


def test_validate_warns_of_a_dphi_that_tears_the_cohesive_network(sweep_file, tmp_path, capsys):
    """dphi = 0.02 > 3 phi_min alpha = 1.5e-3 at alpha = 1e-3 (not at alpha = 0): valid, with a
    warning on stderr; at dphi = 1e-3 no warning."""
    assert cli.main(["validate", str(sweep_file)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"warning: {sweep_file}: dphi = 0.02 > 3 phi_min")
    assert "3 phi_min alpha = 0.0015 at alpha = 0.001:" in err[0]  # (one line: none at alpha = 0)
    fine = tmp_path / "fine.toml"
    fine.write_text(SWEEP.replace("dphi = 0.02", "dphi = 0.001"))
    assert cli.main(["validate", str(fine)]) == 0
    assert capsys.readouterr().err == ""


def _complete_run(spec, store):
    from workflow.runner import _engine
    _, run = _engine()
    ds = run(spec, sweep=store.sweep)
    store.write_dataset(ds, spec.run_id)
    return ds


def test_validate_measures_from_complete_runs_like_each(sweep_file, tmp_path, capsys):
    """--results: a complete run shows its own wall time; a run whose spec differs from complete
    ones only in the seed shows their median, also from another sweep's directory; a run that
    differs in anything else (alpha here) has none, and keeps the model's estimate."""
    from catalog.records import open_run
    sw = load_sweep(sweep_file)
    results = tmp_path / "results"
    by = {(s.alpha, s.seed): s for s in sw.specs}
    store = Store(results, sw.name)
    store.prepare(sw)
    _complete_run(by[0.0, 1], store)
    other = Store(results, "elsewhere")   # the same spec as seed 2's, stored by another sweep
    other.prepare(load_sweep(sweep_file))
    _complete_run(by[0.0, 2], other)
    # a copy of seed 1's run in a third sweep, with another wall time: this sweep's own counts
    import xarray as xr
    third = Store(results, "a-copy")   # (its records come first)
    third.runs.mkdir(parents=True)
    with xr.open_dataset(store.nc_path(by[0.0, 1].run_id), engine="netcdf4") as ds:
        ds.load().assign_attrs(total_wall_time=999.0).to_netcdf(third.nc_path(by[0.0, 1].run_id))
    t = {}
    for seed, st in ((1, store), (2, other)):
        with open_run(st.nc_path(by[0.0, seed].run_id)) as ds:
            t[seed] = float(ds.attrs["total_wall_time"])
    from catalog.index import index_path
    index_path(results).unlink(missing_ok=True)
    before = sorted(p.relative_to(results) for p in results.rglob("*"))
    assert cli.main(["validate", str(sweep_file), "--results", str(results), "--workers", "2"]) == 0
    assert sorted(p.relative_to(results) for p in results.rglob("*")) == before  # (writes nothing)
    out = capsys.readouterr().out
    rows = {line.split()[0]: line for line in out.splitlines()}
    assert "measured wall" in out
    assert f" {cli._dur(t[1])} " in rows[by[0.0, 1].run_id] + " "
    assert rows[by[0.0, 1].run_id].rstrip().endswith("complete")
    median = cli._dur((t[1] + t[2]) / 2)
    assert f"{median} (median of 2 like it)" in rows[by[0.0, 3].run_id]
    # seed 2 is not complete in this sweep, but its own spec is: its own time
    assert f" {cli._dur(t[2])} " in rows[by[0.0, 2].run_id] + " "
    for seed in (1, 2, 3):
        assert rows[by[0.001, seed].run_id].split()[-1] == "-"
    two = cli._dur(t[2] + (t[1] + t[2]) / 2)
    assert (f"2 runs not complete have complete runs like them (the same spec but the seed): "
            f"about {two} of one core by their wall times") in out
    lo, hi = (3 * x for x in estimate_cost(by[0.001, 1]).seconds())  # (the 3 at alpha = 1e-3)
    assert (f"; 3 other runs not complete have none, and by the model above take "
            f"{cli._span(lo, hi)} of one core") in out
    assert "1 of 6 runs already complete" in out


def test_status_table(sweep_file, tmp_path, capsys):
    """One run in each state: complete, failed, corrupt, running, pending (with checkpoint)."""
    sw = load_sweep(sweep_file)
    results = tmp_path / "results"
    store = Store(results, sw.name)
    store.prepare(sw)
    ids = sw.run_ids
    _complete_run(sw.specs[0], store)
    store.write_failure(ids[1], sw.specs[1].flat(), "EngineError: blew up (run=x, phi=0.5)")
    store.nc_path(ids[2]).write_bytes(b"\x89HDF\r\n\x1a\n truncated")
    store.write_progress(ids[3], {"run_id": ids[3], "state": 7, "n_states": 23,
                                  "branch": "compression", "phi": 0.44, "p_target": None,
                                  "host": "h", "pid": 123})
    np.savez(store.checkpoint_path(ids[4]), next=np.array(11))
    # a stale progress file (its process is gone) is not "running"
    store.write_progress(ids[5], {"run_id": ids[5], "state": 3, "n_states": 23})
    old = time.time() - 3600
    os.utime(store.progress_path(ids[5]), (old, old))

    assert cli.main(["status", "--results", str(results)]) == 1  # failed and corrupt runs
    out = capsys.readouterr().out
    rows = {line.split()[1]: line for line in out.splitlines()[1:] if line.startswith("c ")}
    assert "complete" in rows[ids[0]] and "23 states" in rows[ids[0]]
    assert "failed" in rows[ids[1]] and "EngineError: blew up" in rows[ids[1]]
    assert "corrupt" in rows[ids[2]] and "unreadable" in rows[ids[2]]
    assert "running" in rows[ids[3]] and "state 7/23 compression phi=0.4400" in rows[ids[3]]
    assert "pending" in rows[ids[4]] and "checkpoint at state 11" in rows[ids[4]]
    assert "pending" in rows[ids[5]]
    assert "alpha=0.0 seed=1" in rows[ids[0]]
    assert "6 runs: 1 complete, 1 running, 2 pending, 1 failed, 1 corrupt" in out
    store.error_path(ids[1]).unlink()
    assert cli.main(["status", "--results", str(results)]) == 1  # the corrupt run is left
    store.nc_path(ids[2]).unlink()
    assert cli.main(["status", "--results", str(results)]) == 0  # none failed or corrupt
    assert "6 runs: 1 complete, 1 running, 4 pending, 0 failed, 0 corrupt" in capsys.readouterr().out

    assert cli.main(["status", "--results", str(results), "--sweep", "nope"]) == 2
    assert "no such sweep" in capsys.readouterr().err


def test_status_lists_checkpoints_of_runs_no_longer_planned(sweep_file, tmp_path, capsys):
    """An unfinished run of an earlier version of the sweep file keeps its checkpoint, which
    nothing resumes or removes: status shows the run (not in plan.json) and the space."""
    sw = load_sweep(sweep_file)
    results = tmp_path / "results"
    store = Store(results, sw.name)
    store.prepare(sw)
    np.savez(store.checkpoint_path("0123456789abcdef"), next=np.array(5))
    assert cli.main(["status", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if "0123456789abcdef" in line)
    assert "pending" in row and "checkpoint at state 5" in row and "(not in plan.json)" in row
    assert "1 checkpoint (" in out and "MB) of runs not in their plan.json" in out


def test_a_run_whose_process_is_gone_is_not_running(sweep_file, tmp_path):
    """A fresh progress file written on this host by a process that has exited (a killed
    client's worker) does not make the run "running"; one whose writer lives does."""
    import socket
    sw = load_sweep(sweep_file)
    store = Store(tmp_path / "results", sw.name)
    store.prepare(sw)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    here = socket.gethostname()
    a, b, c = sw.run_ids[:3]
    store.write_progress(a, {"run_id": a, "state": 3, "n_states": 23, "host": here,
                             "pid": dead.pid})
    store.write_progress(b, {"run_id": b, "state": 3, "n_states": 23, "host": here,
                             "pid": os.getpid()})
    store.write_progress(c, {"run_id": c, "state": 3, "n_states": 23, "host": "elsewhere",
                             "pid": dead.pid})  # another host's pid says nothing here
    assert store.status(a)[0] == "pending"
    assert store.status(b)[0] == "running" and store.status(c)[0] == "running"


def test_status_empty_and_missing(tmp_path, capsys):
    assert cli.main(["status", "--results", str(tmp_path)]) == 0
    assert "no sweeps in" in capsys.readouterr().out
    assert cli.main(["status", "--results", str(tmp_path / "none")]) == 2
    assert "no such directory" in capsys.readouterr().err


@pytest.mark.parametrize("args,fragment", [
    (["run", "{s}", "--workers", "0"], "argument --workers: must be an integer in [1, 4096]"),
    (["run", "{s}", "--workers", "two"], "argument --workers: must be an integer >= 1"),
    (["run", "{s}", "--scheduler", "not an address"], "is not a scheduler address"),
    (["run", "{s}", "--scheduler", "tcp://127.0.0.1:99999"], "is not a scheduler address"),
    (["run", "{s}", "--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"],
     "not allowed with argument"),
    (["run", "{s}", "--retries", "-1"], "argument --retries"),
    (["run", "{s}", "--results", "{f}"], "exists and is not a directory"),
    (["run", "{s}", "--scheduler-file", "{t}/missing.json"], "no such file"),
    (["run", "{s}", "--tls-ca-file", "{f}"], "go together"),
    (["run", "{s}", "--scheduler", "tls://127.0.0.1:1"], "a tls:// scheduler needs --tls-ca-file"),
    (["run", "{s}", "--status-interval", "0"], "--status-interval 0.0: must be > 0"),
    (["run", "{s}", "--results", "{f}/sub"], "--results {f}/sub: cannot be created"),
    (["validate", "{s}", "--results", "{f}"], "exists and is not a directory"),
    (["nonsense"], "invalid choice"),
])
def test_bad_options_exit_2(sweep_file, tmp_path, capsys, args, fragment):
    afile = tmp_path / "a-file"
    afile.write_text("x")
    argv = [a.format(s=sweep_file, f=afile, t=tmp_path) for a in args]
    assert cli.main(argv) == 2
    assert fragment.format(f=afile) in capsys.readouterr().err
    assert not (tmp_path / "results").exists()


def test_no_command(capsys):
    assert cli.main([]) == 2
    assert "COMMAND" in capsys.readouterr().err


def test_delegated_missing_module(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "workflow.figures", None)   # import raises ImportError
    assert cli.main(["figures", "--results", "r"]) == 1
    err = capsys.readouterr().err
    assert "jamsweep figures: not available: workflow.figures cannot be imported" in err


def test_delegated_calls_main_with_argv(monkeypatch):
    seen = {}
    fake = types.ModuleType("workflow.cost")
    fake.main = lambda argv: seen.setdefault("argv", argv) and 3
    monkeypatch.setitem(sys.modules, "workflow.cost", fake)
    assert cli.main(["cost", "--quick", "x"]) == 3
    assert seen["argv"] == ["--quick", "x"]
    fake.main = lambda argv: None
    assert cli.main(["cost"]) == 0


def test_catalog_rebuild(sweep_file, tmp_path, capsys, monkeypatch):
    results = tmp_path / "results"
    assert cli.main(["catalog", "rebuild", "--results", str(results)]) == 2
    capsys.readouterr()
    sw = load_sweep(sweep_file)
    store = Store(results, sw.name)
    store.prepare(sw)
    seen = {}
    fake = types.ModuleType("catalog")
    fake.cli_rebuild = lambda d: seen.setdefault("dir", d) and "rebuilt 0 runs"
    monkeypatch.setitem(sys.modules, "catalog", fake)
    assert cli.main(["catalog", "rebuild", "--results", str(results)]) == 0
    assert seen["dir"] == str(results) and "rebuilt 0 runs" in capsys.readouterr().out
    monkeypatch.setitem(sys.modules, "catalog", None)
    assert cli.main(["catalog", "rebuild", "--results", str(results)]) == 1
    assert "catalog package is not available" in capsys.readouterr().err


def test_catalog_rebuild_real(tmp_path, capsys):
    """With the real catalog package (when it is importable), on one stored run."""
    pytest.importorskip("catalog")
    import catalog
    if not hasattr(catalog, "cli_rebuild"):
        pytest.skip("catalog.cli_rebuild not there yet")
    text = SWEEP.replace("seed = [1, 2, 3]", "seed = [1]").replace("alpha = [0.0, 0.001]",
                                                                  "alpha = [0.0]")
    p = tmp_path / "one.toml"
    p.write_text(text)
    sw = load_sweep(p)
    results = tmp_path / "results"
    store = Store(results, sw.name)
    store.prepare(sw)
    _complete_run(sw.specs[0], store)
    assert cli.main(["catalog", "rebuild", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    assert "1 complete" in out


def test_help_via_console_script():
    exe = os.path.join(os.path.dirname(sys.executable), "jamsweep")
    r = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0
    for word in ("run", "validate", "status", "figures", "bench", "cost", "catalog"):
        assert word in r.stdout


def test_run_cli_in_process_small(tmp_path, capsys):
    """`jamsweep run` end to end on one tiny run (embedded cluster, 1 worker)."""
    text = SWEEP.replace("seed = [1, 2, 3]", "seed = [1]").replace("alpha = [0.0, 0.001]",
                                                                  "alpha = [0.0]")
    p = tmp_path / "one.toml"
    p.write_text(text)
    results = tmp_path / "results"
    assert cli.main(["run", str(p), "--results", str(results), "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "1/1 complete (1 computed" in out
    rid = load_sweep(p).run_ids[0]
    assert Store(results, "c").is_complete(rid)
    plan = json.loads((results / "c" / "plan.json").read_text())
    assert RunSpec.from_flat(plan["runs"][0]["spec"]).run_id == rid


def test_unreachable_scheduler_exit_1(sweep_file, tmp_path, capsys, monkeypatch):
    from workflow import runner

    def refuse(*a, **k):
        raise OSError("Timed out trying to connect to tcp://127.0.0.1:1 after 30 s")

    monkeypatch.setattr(runner, "_connect", refuse)
    rc = cli.main(["run", str(sweep_file), "--results", str(tmp_path / "r"), "--scheduler",
                   "tcp://127.0.0.1:1"])
    assert rc == 1
    assert "cannot connect to the scheduler at tcp://127.0.0.1:1" in capsys.readouterr().err


def test_a_plan_that_drops_runs_or_changes_file_is_announced(sweep_file, tmp_path):
    """Two sweep files with one name share a results directory, and a run of either replaces
    the other's plan.json, leaving the other's runs out of figures and in_plan: the run says
    so, and says how many runs of the earlier plan the new one drops (new-user review)."""
    import io
    from workflow.runner import run_sweep
    results = tmp_path / "results"
    first = load_sweep(sweep_file)
    Store(results, first.name).prepare(first)
    other = tmp_path / "copy.toml"
    other.write_text(SWEEP.replace("alpha = [0.0, 0.001]", "alpha = [0.0]")
                     .replace("seed = [1, 2, 3]", "seed = [1]"))
    second = load_sweep(other)
    store = Store(results, second.name)
    _complete_run(second.specs[0], store)  # so the run below computes nothing
    out = io.StringIO()
    run_sweep(second, results, out=out)
    text = out.getvalue()
    assert f"was last run from {sweep_file.resolve()}, now from {other.resolve()}" in text
    assert "note: 5 runs of the earlier plan of sweep c are not in this one" in text
    out = io.StringIO()
    run_sweep(second, results, out=out)  # the same file again: nothing to announce
    assert "note:" not in out.getvalue()


def test_status_shows_what_a_run_left_out_of_the_plan_was(sweep_file, tmp_path, capsys):
    """A complete run that the plan no longer lists shows its own values (from its file) of
    the fields the plan varies, and of those its runs share where the run's differ, as TOML
    would write them (not np.float64(0.0)), so that one can tell which version of the sweep
    it came from (new-user reviews)."""
    results = tmp_path / "results"
    first = load_sweep(sweep_file)
    store = Store(results, first.name)
    store.prepare(first)
    _complete_run(first.specs[2], store)  # alpha = 0, seed = 3
    edited = tmp_path / "c.toml"
    edited.write_text(SWEEP.replace("alpha = [0.0, 0.001]", "alpha = [0.001]"))
    store.prepare(load_sweep(edited))
    assert cli.main(["status", "--results", str(results)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines()
               if first.run_ids[2] in line)
    # seed varies in the plan; alpha = 0.001 is shared by its runs, and this one's differs
    assert "complete" in row and row.endswith("(not in plan.json) seed=3 alpha=0.0")
    # a file of an older version, whose spec_json is no longer a valid RunSpec: its flat
    # attributes instead, and no traceback
    ds = _complete_run(first.specs[2], store)
    ds.attrs["spec_json"] = ds.attrs["spec_json"][:-1] + ', "retired_field": 1}'
    store.write_dataset(ds, first.specs[2].run_id)
    assert cli.main(["status", "--results", str(results)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines()
               if first.run_ids[2] in line)
    assert row.endswith("(not in plan.json) seed=3 alpha=0.0")


def test_bench_quick_prints_the_rates_it_measured(capsys):
    """`jamsweep bench --quick` end to end (N = 500, its subprocesses too): the JSON has one
    result per alpha, the headline is the best of the five repeats it lists, and one process
    per core for the aggregate."""
    from workflow import bench
    assert cli.main(["bench", "--quick", "--alpha", "0.0", "--alpha", "0.001"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["machine"]["cores"] == os.cpu_count()
    assert [r["alpha"] for r in out["results"]] == [0.0, 0.001]
    for r in out["results"]:
        assert (r["N"], r["phi"], r["steps"]) == (500, 0.66, bench.QUICK_STEPS)
        every = r["all_atom_steps_per_s"]
        assert len(every) == 5 and min(every) > 0
        assert abs(r["atom_steps_per_s"] - max(every)) <= 1  # (the list is rounded)
        assert r["processes"] == os.cpu_count() and r["all_cores_aggregate"] > 0
