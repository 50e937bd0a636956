"""The ``jamsweep`` command line.

::

    jamsweep run SWEEP [--results DIR] [--workers N | --scheduler ADDRESS | --scheduler-file F]
                       [--retries K] [--tls-ca-file F --tls-cert F --tls-key F]
    jamsweep validate SWEEP [--results DIR] [--workers N]
    jamsweep status [--results DIR] [--sweep NAME]
    jamsweep figures ... | bench ... | cost ...      (workflow.figures / bench / cost: main(argv))
    jamsweep catalog rebuild [--results DIR]

Exit codes: 0 success; 1 some runs failed (``status``: some runs are failed or corrupt), or a
subcommand is unavailable; 2 invalid input (a sweep file or an option; nothing is written);
130 / 143 interrupted by SIGINT / SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import re
import statistics
import sys
from pathlib import Path

DELEGATED = {"figures": ("workflow.figures", "draw the paper's figures from stored results"),
             "bench": ("workflow.bench", "engine and workflow benchmarks"),
             "cost": ("workflow.cost", "accuracy-versus-cost study")}

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """Bad command-line input (exit code 2)."""


# --- option types -------------------------------------------------------------------------------

def _workers(text):
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if not 1 <= n <= 4096:
        raise argparse.ArgumentTypeError(f"must be an integer in [1, 4096], got {n}")
    return n


def _retries(text):
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if not 0 <= n <= 100:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 100], got {n}")
    return n


_ADDRESS = re.compile(r"^(?:(?:tcp|tls|ucx|ws|wss)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):"
                      r"(?P<port>\d{1,5})$")


def _address(text):
    m = _ADDRESS.match(text.strip())
    if not m or not 1 <= int(m["port"]) <= 65535:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a scheduler address; expected [tcp:// or tls://]HOST:PORT with "
            "PORT in [1, 65535], e.g. tcp://127.0.0.1:8786")
    return text.strip()


def _existing_file(text):
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f"{text!r}: no such file")
    return text


def _results_dir(path, must_exist=False):
    """Check ``--results`` without creating anything."""
    if not str(path).strip():
        raise UsageError("--results: must not be empty")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"--results {path}: exists and is not a directory")
    if must_exist and not p.is_dir():
        raise UsageError(f"--results {path}: no such directory")
    if not p.exists():
        parent = p.absolute().parent
        while not parent.exists():
            parent = parent.parent
        if not os.access(parent, os.W_OK):
            raise UsageError(f"--results {path}: cannot be created ({parent} is not writable)")
    elif not os.access(p, os.W_OK | os.X_OK):
        raise UsageError(f"--results {path}: not writable")
    return p


# --- parser -------------------------------------------------------------------------------------

def build_parser():
    ap = argparse.ArgumentParser(
        prog="jamsweep",
        description="Parallel parameter sweeps of cohesive jamming (DEM engine + Dask).",
        epilog="Exit codes: 0 ok, 1 runs failed, 2 invalid input, 130/143 interrupted.")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("run", help="run a sweep (skips finished runs, resumes from checkpoints)")
    p.add_argument("sweep", metavar="SWEEP", help="sweep file (TOML)")
    p.add_argument("--results", default="results", metavar="DIR",
                   help="results directory (default ./results)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=_workers, metavar="N",
                   help="worker processes of the embedded LocalCluster (default: cores)")
    g.add_argument("--scheduler", type=_address, metavar="ADDRESS",
                   help="connect to an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")
    g.add_argument("--scheduler-file", type=_existing_file, metavar="FILE",
                   help="connect to the scheduler described by FILE (dask scheduler "
                        "--scheduler-file)")
    p.add_argument("--retries", type=_retries, default=None, metavar="K",
                   help="Dask retries of a task that raised outside the engine (default 2)")
    p.add_argument("--tls-ca-file", type=_existing_file, metavar="FILE",
                   help="TLS: CA certificate(s) (PEM) for a tls:// scheduler")
    p.add_argument("--tls-cert", type=_existing_file, metavar="FILE",
                   help="TLS: client certificate (PEM)")
    p.add_argument("--tls-key", type=_existing_file, metavar="FILE",
                   help="TLS: client private key (PEM)")
    p.add_argument("--status-interval", type=float, default=30.0, metavar="S",
                   help="seconds between status lines when the output is not a terminal")

    p = sub.add_parser("validate", help="check a sweep file and print its plan; runs nothing")
    p.add_argument("sweep", metavar="SWEEP", help="sweep file (TOML)")
    p.add_argument("--results", default=None, metavar="DIR",
                   help="also say which runs are already complete in DIR, and the measured wall "
                   "time of complete runs like each (the same spec but the seed)")
    p.add_argument("--workers", type=_workers, default=None, metavar="N",
                   help="workers for the wall-time estimate (default: cores)")

    p = sub.add_parser("status", help="table of runs and their state")
    p.add_argument("--results", default="results", metavar="DIR",
                   help="results directory (default ./results)")
    p.add_argument("--sweep", default=None, metavar="NAME", help="only this sweep")

    for name, (_, help_text) in DELEGATED.items():
        p = sub.add_parser(name, help=help_text, add_help=False)
        p.add_argument("args", nargs=argparse.REMAINDER)

    p = sub.add_parser("catalog", help="the catalog index of stored runs")
    csub = p.add_subparsers(dest="catalog_command", metavar="ACTION")
    c = csub.add_parser("rebuild", help="rebuild the index from the run files")
    c.add_argument("--results", default="results", metavar="DIR",
                   help="results directory (default ./results)")
    return ap


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] in DELEGATED:
            return _delegate(argv[0], argv[1:])
        ap = build_parser()
        try:
            args = ap.parse_args(argv)
        except SystemExit as e:     # argparse: 2 on bad options, 0 for --help
            return int(e.code or 0)
        if args.command is None:
            ap.print_help(sys.stderr)
            return EXIT_USAGE
        try:
            return {"run": cmd_run, "validate": cmd_validate, "status": cmd_status,
                    "catalog": cmd_catalog}[args.command](args)
        except UsageError as e:
            print(f"jamsweep {args.command}: error: {e}", file=sys.stderr)
            return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:      # output piped into `head` and the like
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED


def _load(path):
    """The validated sweep (its warnings printed to stderr), or None after printing why not."""
    from .sweep import SweepError, load_sweep
    try:
        sweep = load_sweep(path)
    except SweepError as e:
        for line in e.messages:
            print(line, file=sys.stderr)
        return None
    for line in sweep.warnings():
        print(f"warning: {line}", file=sys.stderr)
    return sweep


# --- run ----------------------------------------------------------------------------------------

def dask_tls_configured():
    """Whether Dask's own configuration gives the client TLS credentials
    (``distributed.comm.tls.ca-file`` and ``distributed.comm.tls.client.cert``)."""
    import dask
    return bool(dask.config.get("distributed.comm.tls.ca-file", None)
                and dask.config.get("distributed.comm.tls.client.cert", None))


def cmd_run(args):
    results = _results_dir(args.results)
    if args.status_interval <= 0 or args.status_interval != args.status_interval:
        raise UsageError(f"--status-interval {args.status_interval}: must be > 0")
    tls = [args.tls_ca_file, args.tls_cert, args.tls_key]
    if any(tls) and not all(tls):
        raise UsageError("--tls-ca-file, --tls-cert and --tls-key go together: give all three")
    if any(tls) and not (args.scheduler or args.scheduler_file):
        raise UsageError("the --tls-* options are for --scheduler / --scheduler-file; the "
                         "embedded cluster listens on 127.0.0.1 only")
    sweep = _load(args.sweep)
    if sweep is None:
        return EXIT_USAGE
    from .runner import DEFAULT_RETRIES, ClusterError, run_sweep
    security = None
    if all(tls):
        from distributed.security import Security
        security = Security(tls_ca_file=args.tls_ca_file, tls_client_cert=args.tls_cert,
                            tls_client_key=args.tls_key, require_encryption=True)
    scheduler = args.scheduler
    if args.scheduler_file:
        scheduler = _address_from_file(args.scheduler_file)
    if (scheduler and scheduler.startswith("tls://") and security is None
            and not dask_tls_configured()):
        raise UsageError(f"scheduler {scheduler}: a tls:// scheduler needs --tls-ca-file, "
                         "--tls-cert and --tls-key (or Dask's distributed.comm.tls "
                         "configuration)")
    try:
        results.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--results {args.results}: cannot be created ({e.strerror or e})") from None
    try:
        summary = run_sweep(sweep, results, workers=args.workers, scheduler=scheduler,
                            security=security,
                            retries=DEFAULT_RETRIES if args.retries is None else args.retries,
                            interval=args.status_interval)
    except ClusterError as e:
        print(f"jamsweep run: {e}", file=sys.stderr)
        return EXIT_FAILED
    return summary.exit_code


def _address_from_file(path):
    import json
    try:
        address = json.loads(Path(path).read_text())["address"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise UsageError(f"--scheduler-file {path}: not a Dask scheduler file ({e})") from None
    return address


# --- validate -----------------------------------------------------------------------------------

def cmd_validate(args):
    # (a results directory that does not exist yet holds no complete run: the plan is all to do)
    results = _results_dir(args.results) if args.results else None
    sweep = _load(args.sweep)
    if sweep is None:
        return EXIT_USAGE
    from . import counted
    from .runner import default_workers
    from .sweep import (THROUGHPUT_ATOM_STEPS_PER_S, estimate_cost, measured_times, reads,
                        seedless_id)
    from .store import Store, check_run_file
    out = sys.stdout
    print(f"sweep {sweep.name} ({sweep.path}): {counted(len(sweep.runs), 'run')}"
          + (f" - {sweep.description}" if sweep.description else ""), file=out)
    varying = sweep.varying
    for k in varying:
        vals = []
        for r in sweep.runs:
            v = r.spec.flat()[k]
            if reads(r.spec, k) and v not in vals:
                vals.append(v)
        print(f"  varies: {k} = {_short(vals)}", file=out)
    if sweep.fixed:
        print("  set in the file: " + ", ".join(f"{k} = {_short(v)}" for k, v in sweep.fixed.items()),
              file=out)
    single = [k for k in sweep.axes if k not in varying]
    if single:
        def value(k):  # (from a run that reads the field)
            return next(r.spec.flat()[k] for r in sweep.runs if reads(r.spec, k))
        print("  single-valued axes: " + ", ".join(f"{k} = {_short(value(k))}" for k in single),
              file=out)
    costs = [estimate_cost(r.spec) for r in sweep.runs]
    done, like = set(), {}
    if results is not None:
        store = Store(results, sweep.name)
        done = {r.run_id for r in sweep.runs if store.nc_path(r.run_id).exists()
                and check_run_file(store.nc_path(r.run_id), r.run_id) is None}
        like = measured_times(results, write_index=False, prefer=sweep.name)  # (writes nothing)
    # {run id: (measured s, how many runs)}: its own wall time if complete, else the median of
    # the complete runs whose spec is its own but for the seed (``sweep.measured_times``)
    measured = {}
    for r in sweep.runs:
        times = like.get(seedless_id(r.spec), {})
        if r.run_id in times:
            measured[r.run_id] = (times[r.run_id], 0)
        elif times:
            measured[r.run_id] = (statistics.median(times.values()), len(times))
    cols = ["run_id"] + varying + ["states", "est. core time"]
    rows = []
    for r, c in zip(sweep.runs, costs):
        lo, hi = c.seconds()
        m = measured.get(r.run_id)
        rows.append([r.run_id] + [_short(r.spec.flat()[k]) if reads(r.spec, k) else "-"
                                  for k in varying]
                    + [str(c.states), _span(lo, hi)]
                    + ([_measured_text(m)] if measured else [])
                    + (["complete"] if r.run_id in done else []))
    if measured:
        cols.append("measured wall")
    if done:
        cols.append("in results")
    limit = 200
    _table(out, cols, rows[:limit])
    if len(rows) > limit:
        print(f"... and {counted(len(rows) - limit, 'more run')}", file=out)
    lo = sum(c.atom_steps_low for c in costs)
    hi = sum(c.atom_steps_high for c in costs)
    t_lo, t_hi = lo / THROUGHPUT_ATOM_STEPS_PER_S, hi / THROUGHPUT_ATOM_STEPS_PER_S
    w = args.workers or default_workers()
    w_eff = min(w, len(sweep.runs))
    longest_lo = max(c.seconds()[0] for c in costs)
    longest_hi = max(c.seconds()[1] for c in costs)
    print(f"estimated cost: {lo:.3g}-{hi:.3g} atom-steps (states x relaxation steps x N, a state "
          "from relax.time to relax.time_max; a model, not bounds: FIRE's longer steps and the "
          "free flight of dilute states cost less, the linear-response G's solves are not "
          "counted) = "
          f"{_span(t_lo, t_hi)} of one core at {THROUGHPUT_ATOM_STEPS_PER_S:.3g} atom-steps/s "
          f"(measured by jamsweep bench, docs/benchmarks.md); on {w_eff} worker"
          f"{'s' if w_eff != 1 else ''}: about "
          f"{_span(max(t_lo / w_eff, longest_lo), max(t_hi / w_eff, longest_hi))} wall time",
          file=out)
    todo = [(r, c) for r, c in zip(sweep.runs, costs) if r.run_id not in done]
    known = [measured[r.run_id][0] for r, _ in todo if r.run_id in measured]
    if known:
        one = len(known) == 1
        w_todo = min(w, len(known))
        rest = [c.seconds() for r, c in todo if r.run_id not in measured]
        print(f"measured in {results}: {counted(len(known), 'run')} not complete "
              f"{'has' if one else 'have'} complete runs like {'it' if one else 'them'} (the same "
              f"spec but the seed): about {_dur(sum(known))} of one core by their wall times (the "
              f"median where there are several), on {w_todo} worker{'s' if w_todo != 1 else ''} "
              f"about {_dur(max(sum(known) / w_todo, max(known)))} wall time"
              + (f"; {counted(len(rest), 'other run')} not complete "
                 f"{'has' if len(rest) == 1 else 'have'} none, and by the model above take "
                 f"{_span(sum(lo for lo, _ in rest), sum(hi for _, hi in rest))} of one core"
                 if rest else ""), file=out)
    if done:
        print(f"{len(done)} of {counted(len(sweep.runs), 'run')} already complete in {results}", file=out)
    print("valid; nothing was run", file=out)
    return EXIT_OK


def _measured_text(m):
    """validate's "measured wall" cell: (seconds, how many runs like it; 0: its own time)."""
    if m is None:
        return "-"
    s, n = m
    return _dur(s) + ("" if n == 0 else " (1 like it)" if n == 1 else f" (median of {n} like it)")


def _span(lo, hi):
    return _dur(lo) if abs(hi - lo) <= 0.05 * max(lo, 1e-9) else f"{_dur(lo)}-{_dur(hi)}"


def _dur(s):
    if s < 60:
        return f"{s:.2g} s" if s < 10 else f"{s:.0f} s"
    if s < 3600:
        return f"{s / 60:.1f} min"
    if s < 86400 * 2:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} d"


def _run_fields(attrs):
    """A run file's flat RunSpec fields as plain Python values, for comparing with a
    plan.json's: from its ``spec_json``, or where that is missing or no longer a valid RunSpec
    (a file of an older version), its flat attributes read back as the catalog reads them
    (``engine.driver.spec_attrs`` undone: unset optional numbers, JSON lists)."""
    import json
    from catalog.records import OPTIONAL_NUMBERS, UNSET, to_scalar
    from engine import RunSpec
    try:
        return RunSpec.model_validate_json(attrs["spec_json"]).flat()
    except (KeyError, TypeError, ValueError):  # (pydantic's ValidationError is a ValueError)
        pass

    def plain(key, value):
        value = to_scalar(value)
        if key in OPTIONAL_NUMBERS and value == UNSET:
            return None
        if isinstance(value, str) and value.startswith("["):
            with contextlib.suppress(ValueError):
                return json.loads(value)
        return value
    return {k: plain(k, v) for k, v in attrs.items()}


def _short(v, limit=60):
    from .sweep import _show
    text = _show(v)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _table(out, cols, rows):
    widths = [len(c) for c in cols]
    for r in rows:
        for i, x in enumerate(r):
            if i < len(widths):
                widths[i] = max(widths[i], len(x))
            else:
                widths.append(len(x))
    print("  ".join(c.ljust(w) for c, w in zip(cols, widths)).rstrip(), file=out)
    for r in rows:
        print("  ".join(x.ljust(w) for x, w in zip(r, widths)).rstrip(), file=out)


# --- status -------------------------------------------------------------------------------------

def cmd_status(args):
    from . import counted
    from .store import (COMPLETE, CORRUPT, FAILED, PENDING, RUNNING, Store, run_ids_in,
                        sweeps_in)
    results = _results_dir(args.results, must_exist=True)
    names = sweeps_in(results)
    if args.sweep is not None:
        if args.sweep not in names:
            raise UsageError(f"--sweep {args.sweep}: no such sweep in {results} "
                             f"(sweeps: {', '.join(names) or 'none'})")
        names = [args.sweep]
    if not names:
        print(f"no sweeps in {results}")
        return EXIT_OK
    rows, counts, stale_checkpoints = [], {}, []
    for name in names:
        store = Store(results, name)
        plan = store.read_plan() or {}
        params = {r["run_id"]: r.get("params", {}) for r in plan.get("runs", [])}
        varying = plan.get("varying", [])
        planned = set(params)
        specs = [r.get("spec", {}) for r in plan.get("runs", [])]
        shared = {k: v for k, v in (specs[0] if specs else {}).items()
                  if all(k in sp and sp[k] == v for sp in specs)}  # the same in every run
        for rid in run_ids_in(store):
            status, detail = store.status(rid)
            counts[status] = counts.get(status, 0) + 1
            label = " ".join(f"{k}={_short(v, 20)}" for k, v in params.get(rid, {}).items()
                             if k in varying)
            if rid not in planned:  # its own values of the plan's varying fields, if complete,
                # and of the fields the plan's runs share where this run's differ
                own = _run_fields(detail.get("attrs", {}) if isinstance(detail, dict) else {})
                shown = [k for k in varying if k in own] + [
                    k for k, v in shared.items()
                    if k not in varying and k in own and own[k] != v]
                label = " ".join(["(not in plan.json)"] + [f"{k}={_short(own[k], 20)}"
                                                           for k in shown])
                if store.checkpoint_path(rid).exists() and status != COMPLETE:
                    stale_checkpoints.append(store.checkpoint_path(rid))
            rows.append([name, rid, status, _status_detail(status, detail), label])
    _table(sys.stdout, ["sweep", "run_id", "status", "progress", "parameters"], rows)
    order = (COMPLETE, RUNNING, PENDING, FAILED, CORRUPT)
    print(f"{counted(len(rows), 'run')}: " + ", ".join(f"{counts.get(s, 0)} {s}" for s in order))
    if stale_checkpoints:
        size = sum(p.stat().st_size for p in stale_checkpoints) / 1e6
        print(f"{counted(len(stale_checkpoints), 'checkpoint')} ({size:.3g} MB) of runs not in "
              "their plan.json (an earlier version of the sweep file): `jamsweep run` of that "
              "version resumes them; otherwise they can be deleted "
              f"({stale_checkpoints[0].parent}/<run_id>.*)")
    # like ``run``: a script can test ``jamsweep status`` for runs that need attention
    return EXIT_FAILED if counts.get(FAILED) or counts.get(CORRUPT) else EXIT_OK


def _status_detail(status, detail):
    from .runner import _progress_text
    if status == "complete":
        return f"{detail.get('n_states', '?')} states"
    if status == "running":
        text = _progress_text(detail)
        return f"{text} (host {detail.get('host')}, pid {detail.get('pid')})"
    if status == "pending":
        if isinstance(detail, dict) and detail.get("checkpoint_state") is not None:
            return f"checkpoint at state {detail['checkpoint_state']}"
        return "-"
    first = str(detail).strip().splitlines()[0] if str(detail).strip() else ""
    return first if len(first) <= 100 else first[:97] + "..."


# --- catalog and delegated commands ---------------------------------------------------------------

def cmd_catalog(args):
    if args.catalog_command != "rebuild":
        print("jamsweep catalog: give an action: rebuild", file=sys.stderr)
        return EXIT_USAGE
    results = _results_dir(args.results, must_exist=True)
    try:
        import catalog
        rebuild = catalog.cli_rebuild
    except (ImportError, AttributeError) as e:
        print(f"jamsweep catalog rebuild: the catalog package is not available ({e})",
              file=sys.stderr)
        return EXIT_FAILED
    text = rebuild(str(results))
    if text:
        print(text)
    return EXIT_OK


def _delegate(name, argv):
    module, _ = DELEGATED[name]
    try:
        mod = importlib.import_module(module)
        fn = mod.main
    except ImportError as e:
        print(f"jamsweep {name}: not available: {module} cannot be imported ({e})",
              file=sys.stderr)
        return EXIT_FAILED
    except AttributeError:
        print(f"jamsweep {name}: not available: {module} has no main(argv)", file=sys.stderr)
        return EXIT_FAILED
    rc = fn(argv)
    return rc if isinstance(rc, int) else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
