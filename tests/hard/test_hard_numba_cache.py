"""Case 10: Numba compile caching -- a second process starts without recompiling.

Two fresh subprocesses share an empty NUMBA_CACHE_DIR. Each imports the engine, runs a tiny
simulation, relaxation and measurement, and reports every Numba dispatcher it used with its
cache hits and misses (``dispatcher.stats``), plus NUMBA_DEBUG_CACHE's log. The first (cold)
process must compile and save; the second (warm) must load every kernel from the cache and save
nothing. Cold and warm start times are printed (-s to see them), never asserted.
"""

import hashlib
import json
import os
import pathlib
import subprocess
import sys
import textwrap

import pytest

ENGINE = pathlib.Path(__file__).resolve().parents[2] / "engine"

SCRIPT = textwrap.dedent("""
    import importlib, json, pkgutil, time, warnings
    t0 = time.perf_counter()
    import numpy as np
    import engine
    from engine.simulation import Simulation
    t_import = time.perf_counter() - t0
    warnings.simplefilter("ignore")
    pk = engine.random_packing(64, 0.2, 0).rescaled(0.66)
    sim = Simulation(pk)
    sim.advance(50)
    sim.relax(5.0, mode="converged", force_tol=1e-9)
    sim.advance(20, gdot=1e-3)
    try:
        pk = engine.relax(pk, force_tol=1e-8, time_max=200.0)
    except engine.EngineError:
        pk = sim.packing().with_(velocities=None)
    engine.pressure(pk); engine.contacts(pk); engine.potential_energy(pk)
    engine.shear_modulus(pk, equilibrium_tol=None)
    t_total = time.perf_counter() - t0
    from numba.core.registry import CPUDispatcher
    used = {}
    for m in pkgutil.iter_modules(engine.__path__):
        mod = importlib.import_module("engine." + m.name)
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.signatures:
                used[m.name + "." + name] = obj
    from engine import integrate
    for key, k in integrate._cache.items():
        if k.signatures:
            used["integrate.kernel" + str(key)] = k
    stats = {n: [sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values())]
             for n, d in used.items()}
    print("RESULT " + json.dumps({"t_import": t_import, "t_total": t_total, "stats": stats}))
""")


def engine_hash():
    h = hashlib.sha256()
    for p in sorted(ENGINE.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def run_fresh(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir), NUMBA_DEBUG_CACHE="1")
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True,
                         timeout=600, cwd=str(ENGINE.parent))
    assert out.returncode == 0, out.stderr[-3000:]
    log = out.stdout + out.stderr
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("RESULT "))
    return json.loads(line[len("RESULT "):]), log


def test_second_process_loads_every_kernel_from_the_cache(tmp_path):
    for attempt in range(3):  # other engineers edit engine/ concurrently: retry on a change
        cache = tmp_path / f"numba-cache-{attempt}"
        before = engine_hash()
        cold, cold_log = run_fresh(cache)
        warm, warm_log = run_fresh(cache)
        if engine_hash() == before:
            break
    else:
        pytest.skip("engine sources changed during every attempt")
    print(f"\nNumba start-up, fresh process (import / import + tiny run):"
          f"\n  cold (empty cache): {cold['t_import']:.2f} s / {cold['t_total']:.2f} s"
          f"\n  warm (cached):      {warm['t_import']:.2f} s / {warm['t_total']:.2f} s")
    # the cold process compiled its kernels and wrote them to the cache
    assert sum(m for _, m in cold["stats"].values()) > 0
    assert "data saved to" in cold_log
    # the warm process used the same kernels (a subset: kernels only called from inside other
    # kernels are compiled as dependencies when cold, but not needed when loading) ...
    assert set(warm["stats"]) <= set(cold["stats"])
    assert {"neighbours._build", "observables._pair_geometry"} <= set(warm["stats"])
    # ... and compiled none of them
    missed = {n: s for n, s in warm["stats"].items() if s[1] > 0 or s[0] == 0}
    assert not missed, f"recompiled in the second process: {missed}"
    assert "data saved to" not in warm_log
    assert "data loaded from" in warm_log
    kernels = [n for n in warm["stats"] if n.startswith("integrate.kernel")]
    assert len(kernels) >= 2  # the specialised step kernels (closures) are cached too
