"""Shared helpers of the benchmark scripts: machine and load records, configurations, LAMMPS.

Every figure a benchmark prints carries the 1/5/15-minute load averages read just before and
just after it was measured (``Load``), because the project's machine is shared with other
engineers' test runs: on a loaded machine the figures are lower bounds. Measurements are
repeated and the best of n is reported (``best_of``).

Configurations are cached as ``.npz`` (numpy, no pickle) under ``results/bench/`` so that the
engine and LAMMPS time exactly the same initial state, and so that repeated invocations do not
pay for the preparation again.
"""

import ctypes
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = Path(os.environ.get("JAMSWEEP_BENCH_OUT", ROOT / "results" / "bench"))


# --- machine, load, provenance ------------------------------------------------------------------

def loadavg():
    """(1, 5, 15)-minute load averages, as ``uptime`` prints them."""
    try:
        return tuple(round(x, 2) for x in os.getloadavg())
    except OSError:
        return (float("nan"),) * 3


class Load:
    """Load averages before and after a measurement: ``with Load() as ld: ...; ld.record``."""

    def __enter__(self):
        self.before = loadavg()
        return self

    def __exit__(self, *exc):
        self.after = loadavg()

    @property
    def record(self):
        return {"load_before": self.before, "load_after": self.after}


def machine():
    """``jamsweep bench``'s machine record (``workflow.bench.machine``: CPU, cores, Python,
    Numba, commit) with the host, memory, numpy, the load at the start and the local time."""
    from workflow.bench import machine as bench_machine
    info = {**bench_machine(), "host": platform.node()}
    try:
        with open("/proc/meminfo") as f:
            info["mem_GB"] = round(int(f.readline().split()[1]) / 2**20, 1)
    except OSError:
        pass
    info["numpy"] = np.__version__
    info["load_at_start"] = loadavg()
    info["date"] = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    return info


def provenance():
    """git commit of the tree, and hashes of engine/*.py and benchmarks/*.py with whether either
    differs from the commit (the engine is edited concurrently)."""
    def git(*args):
        try:
            return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True,
                                  text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""
    def sha(folder):
        h = hashlib.sha256()
        for p in sorted((ROOT / folder).glob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
        return h.hexdigest()[:12]
    return {"git_commit": git("rev-parse", "--short", "HEAD"),
            "engine_sha256": sha("engine"), "engine_dirty": bool(git("status", "--porcelain",
                                                                          "engine")),
            # the scripts too: a benchmark edited after the commit is then on record
            "benchmarks_sha256": sha("benchmarks"),
            "benchmarks_dirty": bool(git("status", "--porcelain", "benchmarks"))}


def best_of(fn, repeats):
    """Run ``fn()`` (returning seconds) ``repeats`` times; (best, all) with load recorded."""
    times = []
    with Load() as ld:
        for _ in range(repeats):
            times.append(fn())
    return min(times), {"all_s": [round(t, 4) for t in times], **ld.record}


def dump(obj, path=None):
    text = json.dumps(obj, indent=2, default=_json_default)
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(text + "\n")
    return text


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def single_thread_env():
    """Environment of a one-core child process (Numba, OpenMP and BLAS threads = 1)."""
    return dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1",
                OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")


# --- configurations -----------------------------------------------------------------------------

def bench_config_path(N=4000, phi=0.66, alpha=0.0, seed=1):
    """Where ``bench_configuration`` caches its packing (``_stable``: relaxed to rest and stable
    under its velocities, since 2026-12-20; ``_eq``: relaxed to rest, 2026-12-17 to 20; the
    files without either hold the earlier, time-capped relaxation)."""
    return OUT / "configs" / f"bench_N{N}_phi{phi}_a{alpha}_s{seed}_stable.npz"


def bench_configuration(N=4000, phi=0.66, alpha=0.0, seed=1):
    """The ``jamsweep bench`` configuration (``workflow.bench._configuration``), cached.

    A random packing at phi = 0.3 rescaled to ``phi``, relaxed to rest (max |F_i| < 1e-6) at
    eta = 1, dt = 0.05, then random velocities of rms 1e-4 per component so that the damping
    terms are exercised (relaxed again while they set off a rearrangement,
    ``workflow.bench.CONFIG_PROBE_STEPS``). Returned as an ``engine.Packing``.
    """
    import engine
    path = bench_config_path(N, phi, alpha, seed)
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            return engine.Packing(z["x"], float(z["L"]), float(z["alpha"]), 0.0, z["v"])
    from workflow.bench import _configuration
    pk = _configuration(N, phi, alpha, seed)
    save_packing(pk, path)
    return pk


def save_packing(pk, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, x=pk.positions, v=pk.velocities, L=pk.L, alpha=pk.alpha, strain=pk.strain)
    os.replace(tmp, path)


def load_packing(path):
    import engine
    with np.load(path, allow_pickle=False) as z:
        return engine.Packing(z["x"], float(z["L"]), float(z["alpha"]), float(z["strain"]),
                              z["v"])


# --- LAMMPS -------------------------------------------------------------------------------------

INSTALL_HINT = ("LAMMPS is not importable: pip install 'jamsweep[bench]' (or: pip install "
                "lammps mpich) into the environment that runs jamsweep")


def _preload_mpi():
    """The PyPI ``lammps`` wheel links libmpi.so.12 that the ``mpich`` wheel puts in
    ``<prefix>/lib``, which is not on the loader path of a virtual environment: load it first."""
    for lib in (Path(sys.prefix) / "lib" / "libmpi.so.12", Path(sys.prefix) / "lib" / "libmpi.so"):
        if lib.exists():
            try:
                ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
                return str(lib)
            except OSError:
                pass
    return None


def lammps_status():
    """(available: bool, detail: str) — whether ``from lammps import lammps`` works here."""
    try:
        _preload_mpi()
        from lammps import lammps
        lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        v = lmp.version()
        styles = set(lmp.available_styles("pair"))
        lmp.close()
        missing = {"granular", "table", "hybrid/overlay", "gran/hooke"} - styles
        if "granular" in missing:
            return False, f"LAMMPS {v} lacks pair_style granular (GRANULAR package)"
        return True, f"LAMMPS {v}" + (f" (missing {sorted(missing)})" if missing else "")
    except Exception as e:  # ImportError, OSError from the shared library, ...
        return False, f"{INSTALL_HINT} ({type(e).__name__}: {e})"


def open_lammps(screen=False):
    _preload_mpi()
    from lammps import lammps
    args = ["-log", "none", "-nocite"]
    if not screen:
        args += ["-screen", "none"]
    return lammps(cmdargs=args)


def lammps_executable():
    """The ``lmp`` console script of this environment and ``mpiexec`` (for 2-rank runs)."""
    b = Path(sys.prefix) / "bin"
    lmp, mpiexec = b / "lmp", b / "mpiexec"
    return (str(lmp) if lmp.exists() else None, str(mpiexec) if mpiexec.exists() else None)
