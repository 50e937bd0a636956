"""Tests of the catalog: index, search, loading and aligned datasets of stored runs.

The helpers at the top (``run_dataset``, ``write_run``, ``write_failure``) build small
synthetic runs with the stored-run schema of DESIGN.md, written atomically as the workflow
does; the concurrency test's writer subprocess imports them from this file.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the repository root, when jamsweep is not installed
    sys.path.insert(0, str(ROOT))

import catalog  # noqa: E402
from catalog import records as rec  # noqa: E402
from catalog.index import INDEX_NAME, INDEX_VERSION  # noqa: E402

UNITS = {
    "p": ("E", "pressure"), "sigma_xy": ("E", "shear stress"), "G": ("E", "shear modulus"),
    "Z": ("1", "coordination number of non-rattlers"), "n_rattlers": ("1", "rattlers"),
    "psi": ("1", "bond-orientational order"), "energy": ("k lc^2", "potential energy"),
    "kinetic_energy": ("k lc^2", "kinetic energy"), "max_force": ("k lc", "largest net force"),
    "relax_time": ("tau", "relaxation time"), "converged": ("1", "relaxation converged"),
    "wall_time": ("s", "wall time of the state"),
}


# --------------------------------------------------------------------------- helpers

def phi_grid(start, stop, step):
    """φ by accumulated steps, as a protocol computes it (so it carries round-off)."""
    values, phi = [], start
    while phi <= stop + step / 2:
        values.append(phi)
        phi += step
    return np.array(values)


def observable(name, x, branch, alpha, seed):
    """A deterministic synthetic value, so tests can recompute what was written."""
    hyst = 0.01 if branch == "decompression" else 0.0
    base = {"p": 0.1 * (x - 0.6) + alpha + hyst, "sigma_xy": 1e-6 * seed, "Z": 6.0 + 10 * (x - 0.64),
            "psi": 0.1 * x, "energy": x ** 2, "kinetic_energy": 1e-12, "max_force": 1e-9,
            "relax_time": 100.0 + seed, "wall_time": 0.01}
    return base[name] + 1e-4 * seed


def run_dataset(run_id, sweep="demo", protocol="phi", N=64, alpha=0.0, seed=1,
                up=None, down=None, vdos=False, **spec):
    """A synthetic run: a compression then a decompression branch with every per-state variable.

    ``up`` and ``down`` are the grid values (φ, or p_target for the pressure protocol) of the
    two branches, in protocol order.
    """
    up = phi_grid(0.55, 0.66, 0.01) if up is None else np.asarray(up, dtype=float)
    down = up[::-1][1:] if down is None else np.asarray(down, dtype=float)
    x = np.concatenate([up, down])
    branch = np.array(["compression"] * len(up) + ["decompression"] * len(down))
    n = len(x)
    data = {name: np.array([observable(name, xi, b, alpha, seed) for xi, b in zip(x, branch)])
            for name in ("p", "sigma_xy", "Z", "psi", "energy", "kinetic_energy", "max_force",
                         "relax_time", "wall_time")}
    data["G"] = np.where(np.arange(n) % 2 == 0, 0.01 * x + alpha, np.nan)  # measured every other
    data["n_rattlers"] = (np.arange(n) % 5).astype(np.int64)
    data["converged"] = np.arange(n) % 7 != 3
    variables = {k: ("state", v, {"units": UNITS[k][0], "long_name": UNITS[k][1]})
                 for k, v in data.items()}
    coords = {"branch": ("state", branch, {"long_name": "protocol branch"})}
    if protocol == "phi":
        coords["phi"] = ("state", x, {"units": "1", "long_name": "packing fraction"})
    else:
        coords["p_target"] = ("state", x, {"units": "E", "long_name": "target pressure"})
        coords["phi"] = ("state", 0.6 + x, {"units": "1", "long_name": "packing fraction"})
    ds = xr.Dataset(variables, coords=coords)
    if vdos:
        omega = np.linspace(0.0, 3.0, 7)
        ds["vdos"] = (("vdos_state", "omega"), np.outer([1.0 + seed], omega),
                      {"units": "tau", "long_name": "vibrational density of states"})
        ds = ds.assign_coords(omega=("omega", omega, {"units": "1/tau", "long_name": "frequency"}))
    fields = dict(protocol=protocol, N=N, alpha=alpha, seed=seed, phi_initial=0.01, phi_max=0.66,
                  phi_min=0.55, dphi=0.01, p_max=0.017, dp=1e-5, relax_mode="converged",
                  relax_time=100.0, dt=0.05, eta=1.0, G_method="linear_response")
    fields.update(spec)
    ds.attrs.update(fields)
    ds.attrs.update(run_id=run_id, sweep=sweep, spec_json=json.dumps(fields, sort_keys=True),
                    jamsweep_version="0.1.0", git_commit="abc1234",
                    created="2026-12-12T05:00:00+00:00", status="complete",
                    total_wall_time=1.5 * seed)
    return ds


def runs_dir(results, sweep):
    path = Path(results) / sweep / "runs"
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_run(results, ds) -> Path:
    """Write a run as the workflow does: a temporary file, then an atomic rename."""
    target = runs_dir(results, ds.attrs["sweep"]) / f"{ds.attrs['run_id']}.nc"
    tmp = target.with_name(f"{target.name}.tmp-{os.getpid()}-{threading.get_ident()}")
    ds.to_netcdf(tmp, engine="netcdf4")
    os.replace(tmp, target)
    return target


def write_failure(results, run_id, sweep="demo", error="EngineError: boom at φ=0.6", **spec):
    fields = dict(protocol="phi", N=64, alpha=0.0, seed=9)
    fields.update(spec)
    target = runs_dir(results, sweep) / f"{run_id}.error.json"
    target.write_text(json.dumps({"run_id": run_id, "sweep": sweep, "status": "failed",
                                  "error": error, "spec": fields}))
    return target


def grid4(results):
    """Four φ-protocol runs: alpha in {0, 1e-3} x seed in {1, 2}."""
    out = {}
    for alpha in (0.0, 1e-3):
        for seed in (1, 2):
            run_id = f"a{alpha}-s{seed}"
            ds = run_dataset(run_id, alpha=alpha, seed=seed)
            write_run(results, ds)
            out[(alpha, seed)] = ds
    return out


@pytest.fixture
def results(tmp_path):
    path = tmp_path / "results"
    path.mkdir()
    return path


# --------------------------------------------------------------------------- round trip

def test_round_trip_runs_to_catalog_to_dataset(results):
    written = grid4(results)
    cat = catalog.open_catalog(results)
    assert len(cat) == 4 and sorted(cat.run_ids) == sorted(ds.attrs["run_id"] for ds in written.values())
    df = cat.df
    assert (df.status == "complete").all()
    assert df.N.dtype == np.int64 and df.seed.dtype == np.int64 and df.alpha.dtype == np.float64
    assert set(df.protocol) == {"phi"} and (df.n_states == 23).all()
    assert {"dt", "eta", "relax_mode", "G_method", "path", "total_wall_time", "error"} <= set(df.columns)
    assert df.set_index("run_id").loc["a0.0-s2", "total_wall_time"] == 3.0

    ds = cat.to_dataset()
    assert ds.p.dims == ("alpha", "seed", "branch", "phi")
    assert list(ds.alpha.values) == [0.0, 1e-3] and list(ds.seed.values) == [1, 2]
    assert list(ds.branch.values) == ["compression", "decompression"]
    assert ds.p.attrs["units"] == "E" and ds.phi.attrs["long_name"] == "packing fraction"
    assert ds.attrs["N"] == 64 and ds.attrs["protocol"] == "phi"
    for (alpha, seed), run in written.items():
        assert ds.run_id.sel(alpha=alpha, seed=seed).item() == run.attrs["run_id"]
        for branch in ("compression", "decompression"):
            part = run.where(run.branch == branch, drop=True)
            for name in ("p", "G", "Z", "n_rattlers", "converged", "psi"):
                got = ds[name].sel(alpha=alpha, seed=seed, branch=branch)
                got = got.sel(phi=catalog.grid.round_grid(part.phi.values)).values
                np.testing.assert_array_equal(got, part[name].values.astype(float))
    # the decompression branch has no state at φ_max: NaN, not a value
    assert np.isnan(ds.p.sel(branch="decompression").isel(phi=-1)).all()

    loaded = cat.load("a0.001-s1")
    xr.testing.assert_equal(loaded[["p", "G", "Z"]], written[(1e-3, 1)][["p", "G", "Z"]])
    loaded.close()


def test_to_dataset_is_dask_backed(results):
    grid4(results)
    ds = catalog.open_catalog(results).to_dataset(vars=["p", "G"])
    import dask.array as da
    assert isinstance(ds.p.data, da.Array) and isinstance(ds.G.data, da.Array)
    assert set(ds.data_vars) == {"p", "G"}
    assert float(ds.p.sel(branch="compression").mean()) == pytest.approx(
        float(ds.p.sel(branch="compression").compute().mean()))


def test_a_runspec_field_named_like_a_state_variable_becomes_a_spec_dimension(results):
    """relax_time is both a RunSpec field (T_R) and a per-state variable (the time each state
    used): runs that differ in T_R are laid out along spec_relax_time, next to the variable."""
    for T, seed in [(100.0, 1), (1000.0, 1), (100.0, 2), (1000.0, 2)]:
        write_run(results, run_dataset(f"r{T}-{seed}", seed=seed, relax_time=T))
    ds = catalog.open_catalog(results).to_dataset()
    assert ds.p.dims == ("seed", "spec_relax_time", "branch", "phi")
    assert "relax_time" in ds.data_vars and ds.relax_time.dims == ds.p.dims
    assert ds.run_id.sel(seed=2, spec_relax_time=1000.0).item() == "r1000.0-2"


def test_derived_attributes_of_older_files_are_not_grid_axes(results):
    """Files written before 2026-12-21 kept g(r)'s regime boundaries (1 - 2 alpha, 1 - alpha)
    on the dataset, and every file has its planned number of states: neither is a RunSpec
    field, so neither may become a dimension next to the alpha it follows."""
    for alpha, seed in [(0.0, 1), (0.0, 2), (1e-3, 1), (1e-3, 2)]:
        ds = run_dataset(f"r{alpha}-{seed}", alpha=alpha, seed=seed)
        ds.attrs.update(r_repulsive=1 - 2 * alpha, r_stabilising=1 - alpha, r_cutoff=1.0,
                        n_planned_states=20 + seed)
        write_run(results, ds)
    ds = catalog.open_catalog(results).to_dataset(vars=["p"])
    assert ds.p.dims == ("alpha", "seed", "branch", "phi")
    assert np.isfinite(ds.p.sel(alpha=1e-3, seed=2, branch="compression")).all()


def test_missing_combination_is_nan_and_explicit_dims(results):
    for alpha, seed in [(0.0, 1), (0.0, 2), (1e-3, 1)]:
        write_run(results, run_dataset(f"r{alpha}-{seed}", alpha=alpha, seed=seed))
    ds = catalog.open_catalog(results).to_dataset(dims=["seed", "alpha"])
    assert ds.p.dims[:2] == ("seed", "alpha")
    assert np.isnan(ds.p.sel(alpha=1e-3, seed=2)).all()
    assert ds.run_id.sel(alpha=1e-3, seed=2).item() == ""
    assert np.isfinite(ds.p.sel(alpha=1e-3, seed=1, branch="compression")).all()


# --------------------------------------------------------------------------- search

def test_search_semantics(results):
    grid4(results)
    write_run(results, run_dataset("big", N=256, alpha=0.0, seed=3))
    write_failure(results, "bad", N=64, alpha=1e-3, seed=5)
    cat = catalog.open_catalog(results)
    assert len(cat) == 6
    assert len(cat.search(N=256)) == 1
    assert len(cat.search(alpha=1e-3)) == 3
    assert len(cat.search(alpha=1e-3, seed=1)) == 1
    assert len(cat.search(seed=[1, 3])) == 3
    assert len(cat.search(seed={2, 5})) == 3
    assert len(cat.search(seed=slice(2, 3))) == 3            # inclusive at both ends
    assert len(cat.search(seed=slice(None, 1))) == 2
    assert len(cat.search(seed=lambda s: s % 2 == 1)) == 4   # vectorised predicate
    assert len(cat.search(protocol=lambda p: p.startswith("ph"))) == 6   # element-wise
    assert cat.search(status="failed").run_ids == ["bad"]
    assert len(cat.search(alpha=0.5)) == 0
    narrowed = cat.search(alpha=0.0).search(seed=slice(2, None))
    assert isinstance(narrowed, catalog.Catalog) and sorted(narrowed.run_ids) == ["a0.0-s2", "big"]
    with pytest.raises(KeyError, match=r"'temperature'.*available columns:.*alpha"):
        cat.search(temperature=1.0)


def test_repr_is_a_short_summary(results):
    grid4(results)
    write_failure(results, "bad")
    text = repr(catalog.open_catalog(results))
    assert "5 runs (4 complete, 1 failed)" in text and "alpha" in text and "demo (5)" in text
    assert len(text.splitlines()) < 12
    assert "1 run (1 failed)" in repr(catalog.open_catalog(results).search(run_id="bad"))


# --------------------------------------------------------------------------- alignment

def test_alignment_of_runs_with_different_phi_grids(results):
    a = np.array([0.50 + 0.01 * k for k in range(11)])               # 0.50 .. 0.60
    b = phi_grid(0.55, 0.65, 0.01)                                     # accumulated steps
    # the two runs' 0.55 .. 0.60 differ by round-off: the case the rounding is for
    assert not np.array_equal(a[5:], b[:6]) and np.allclose(a[5:], b[:6])
    write_run(results, run_dataset("A", seed=1, up=a, down=a[::-1][1:]))
    write_run(results, run_dataset("B", seed=2, up=b, down=b[::-1][1:]))
    ds = catalog.open_catalog(results).to_dataset()
    assert ds.sizes["phi"] == 16                                       # 0.50 .. 0.65, once each
    np.testing.assert_allclose(ds.phi.values, np.linspace(0.50, 0.65, 16), atol=1e-12)
    comp = ds.p.sel(branch="compression")
    assert np.isnan(comp.sel(seed=1, phi=slice(0.605, None))).all()
    assert np.isnan(comp.sel(seed=2, phi=slice(None, 0.545))).all()
    np.testing.assert_allclose(comp.sel(seed=1, phi=slice(None, 0.605)).values,
                               [observable("p", x, "compression", 0.0, 1) for x in a])
    np.testing.assert_allclose(comp.sel(seed=2, phi=slice(0.545, None)).values,
                               [observable("p", x, "compression", 0.0, 2) for x in b])


def test_round_grid_is_significant_digits():
    assert catalog.grid.round_grid([0.1 + 0.2, 0.3, 1e-5 * 3, 0.0]).tolist() == [0.3, 0.3, 3e-5, 0.0]
    assert catalog.grid.round_grid([0.5500000000000002])[0] == 0.55
    # GRID_DIGITS = 10 significant digits, no fewer: the finest phi grids (dphi down to 1e-9,
    # tests/test_protocol.py) keep their states apart; the 11th digit is dropped
    phi = np.array([0.3000000013, 0.3000000027, 0.1234567891, 1.234567891e-5])
    assert catalog.grid.round_grid(phi).tolist() == phi.tolist()
    assert catalog.grid.round_grid(phi + 3e-11 * np.array([1, 1, 1, 1e-5])).tolist() == phi.tolist()


def test_pressure_protocol_and_mixed_protocols(results):
    pt = np.array([0.0, 1e-5, 2e-5, 3e-5])
    write_run(results, run_dataset("P1", protocol="pressure", alpha=0.0, up=pt))
    write_run(results, run_dataset("P2", protocol="pressure", alpha=1e-4, up=pt[:3]))
    write_run(results, run_dataset("F1", protocol="phi"))
    cat = catalog.open_catalog(results)
    with pytest.raises(ValueError, match=r"search\(protocol="):
        cat.to_dataset()
    ds = cat.search(protocol="pressure").to_dataset()
    assert ds.p.dims == ("alpha", "branch", "p_target") and "phi" in ds.data_vars
    np.testing.assert_allclose(ds.p_target.values, pt)
    np.testing.assert_allclose(ds.phi.sel(alpha=0.0, branch="compression").values, 0.6 + pt)
    assert np.isnan(ds.p.sel(alpha=1e-4, branch="compression", p_target=3e-5))


def test_runs_not_told_apart_by_dims_raise(results):
    write_run(results, run_dataset("x1", dt=0.05))
    write_run(results, run_dataset("x2", dt=0.02))
    cat = catalog.open_catalog(results)
    assert cat.to_dataset().p.dims[0] == "dt"                        # detected automatically
    with pytest.raises(ValueError, match=r"differ in \['dt'\]"):
        cat.to_dataset(dims=["alpha"])


def test_other_blocks_can_be_requested(results):
    write_run(results, run_dataset("v1", seed=1, vdos=True))
    write_run(results, run_dataset("v2", seed=2, vdos=True))
    ds = catalog.open_catalog(results).to_dataset(vars=["p", "vdos"])
    assert ds.vdos.dims == ("seed", "vdos_state", "omega")
    np.testing.assert_allclose(ds.vdos.sel(seed=2).values[0], 3.0 * np.linspace(0, 3, 7))
    with pytest.raises(KeyError, match="nope"):
        catalog.open_catalog(results).to_dataset(vars=["nope"])


# --------------------------------------------------------------------------- index

def test_index_is_reused_and_refreshed(results, monkeypatch):
    grid4(results)
    assert len(catalog.open_catalog(results)) == 4
    assert (results / INDEX_NAME).exists()
    reads = []
    original = rec.read_record
    monkeypatch.setattr(rec, "read_record", lambda *a, **k: reads.append(a[1]) or original(*a, **k))
    assert len(catalog.open_catalog(results)) == 4 and reads == []  # fresh: nothing re-read
    write_run(results, run_dataset("new", seed=7))                  # a new file
    changed = run_dataset("a0.0-s1", seed=1, alpha=0.0, relax_mode="fixed")
    write_run(results, changed)                                     # a replaced file
    (results / "demo" / "runs" / "a0.0-s2.nc").unlink()             # a removed file
    cat = catalog.open_catalog(results)
    assert sorted(reads) == ["demo/runs/a0.0-s1.nc", "demo/runs/new.nc"]
    assert len(cat) == 4 and "new" in cat.run_ids and "a0.0-s2" not in cat.run_ids
    assert cat.search(run_id="a0.0-s1").df.relax_mode.item() == "fixed"


def test_rebuild_after_deleting_the_index(results):
    grid4(results)
    write_failure(results, "bad")
    before = catalog.open_catalog(results).df
    (results / INDEX_NAME).unlink()
    after = catalog.open_catalog(results).df
    assert after.equals(before) and (results / INDEX_NAME).exists()
    assert catalog.rebuild_index(results).df.equals(before)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "wrong_version", "bad_record"])
def test_rebuild_after_corrupting_the_index(results, damage):
    grid4(results)
    before = catalog.open_catalog(results).df
    index = results / INDEX_NAME
    text = index.read_text()
    if damage == "garbage":
        index.write_bytes(b"\x00\xff not json")
    elif damage == "truncated":
        index.write_text(text[: len(text) // 2])
    elif damage == "wrong_version":
        assert f'"version": {INDEX_VERSION}' in text
        index.write_text(text.replace(f'"version": {INDEX_VERSION}', '"version": 999'))
    else:  # a record that lies about its file: it is re-read from the file
        data = json.loads(text)
        data["records"][0]["status"] = "nonsense"
        index.write_text(json.dumps(data))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        after = catalog.open_catalog(results).df
    assert after.equals(before)
    assert json.loads(index.read_text())["version"] == INDEX_VERSION  # repaired


def test_temporary_files_are_ignored(results):
    grid4(results)
    runs = results / "demo" / "runs"
    (runs / "half.nc.tmp-1234").write_bytes(b"CDF\x01 half written")
    (runs / "x.error.json.tmp-9").write_text("{")
    (runs / "notes.txt").write_text("hello")
    assert len(catalog.open_catalog(results)) == 4


def test_cli_rebuild_summary(results):
    grid4(results)
    write_failure(results, "bad")
    (results / "demo" / "runs" / "broken.nc").write_bytes(b"not a netcdf file")
    text = catalog.cli_rebuild(results)
    assert "6 runs (4 complete, 1 failed, 1 corrupt) in 1 sweep (demo: 6)" in text
    assert "broken.nc" in text and "\n" not in text


# --------------------------------------------------------------------------- damaged and failed runs

def test_a_corrupt_run_keeps_its_planned_parameters(results):
    """A damaged file tells nothing of its run, but the sweep's plan.json (written by jamsweep
    run) does: the corrupt run can still be found by its parameters."""
    grid4(results)
    runs = results / "demo" / "runs"
    (runs / "broken.nc").write_bytes(b"\x89HDF\r\n\x1a\n truncated")
    (results / "demo" / "plan.json").write_text(json.dumps({"runs": [
        {"run_id": "broken", "params": {}, "spec": {"protocol": "phi", "alpha": 0.001,
                                                     "seed": 7, "vdos_phi": [0.6]}}]}))
    cat = catalog.open_catalog(results)
    row = cat.search(seed=7).df
    assert row.run_id.tolist() == ["broken"] and row.status.item() == "corrupt"
    assert row.alpha.item() == 0.001 and "vdos_phi" not in row  # (lists are not columns)


def test_corrupt_runs_are_reported_never_loaded(results):
    grid4(results)
    runs = results / "demo" / "runs"
    good = (runs / "a0.0-s1.nc").read_bytes()
    (runs / "truncated.nc").write_bytes(good[: len(good) // 2])
    (runs / "garbage.nc").write_bytes(os.urandom(2000))
    (runs / "empty.nc").write_bytes(b"")
    nometa = run_dataset("nometa")
    del nometa.attrs["protocol"]
    write_run(results, nometa)
    novar = run_dataset("novar").drop_vars("G")
    write_run(results, novar)
    partial = run_dataset("partial")
    partial.attrs["status"] = "running"
    write_run(results, partial)
    renamed = run_dataset("other-id")
    write_run(results, renamed)
    os.replace(runs / "other-id.nc", runs / "renamed.nc")

    cat = catalog.open_catalog(results)
    corrupt = cat.search(status="corrupt").df.set_index("run_id")
    assert sorted(corrupt.index) == ["empty", "garbage", "nometa", "novar", "partial",
                                     "renamed", "truncated"]
    assert "protocol" in corrupt.loc["nometa", "error"] and "G" in corrupt.loc["novar", "error"]
    assert "running" in corrupt.loc["partial", "error"]
    assert "does not match" in corrupt.loc["renamed", "error"]
    assert all(isinstance(e, str) and e for e in corrupt.error)
    assert len(cat.search(status="complete")) == 4
    for run_id in corrupt.index:
        with pytest.raises(catalog.RunUnavailableError, match="corrupt"):
            cat.load(run_id)
    with pytest.warns(UserWarning, match=r"7 of 11 selected runs are not complete .*7 corrupt"):
        ds = cat.to_dataset()                                         # the good runs only
    assert set(ds.run_id.values.ravel()) == {"a0.0-s1", "a0.0-s2", "a0.001-s1", "a0.001-s2"}


def test_file_damaged_after_indexing_is_not_loaded(results):
    grid4(results)
    cat = catalog.open_catalog(results)
    path = results / "demo" / "runs" / "a0.0-s1.nc"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(catalog.RunUnavailableError, match="corrupt"):
        cat.load("a0.0-s1")


def test_failed_runs_are_listed_with_their_error(results):
    grid4(results)
    write_failure(results, "boom", error="EngineError: non-finite force at step 12, φ=0.61",
                  alpha=1e-3, seed=4)
    (results / "demo" / "runs" / "unreadable.error.json").write_text('{"run_id": ')
    cat = catalog.open_catalog(results)
    row = cat.search(status="failed").df.iloc[0]
    assert row.run_id == "boom" and row.seed == 4 and row.alpha == 1e-3
    assert "non-finite force" in row.error
    assert cat.search(run_id="unreadable").df.status.item() == "corrupt"
    with pytest.raises(catalog.RunUnavailableError, match="non-finite force"):
        cat.load("boom")
    with pytest.raises(KeyError, match="unknown run id 'nope'"):
        cat.load("nope")
    with pytest.warns(UserWarning, match=r"2 of 6 .*1 failed, 1 corrupt"):
        ds = cat.to_dataset()
    assert sorted(ds.run_id.values.ravel()) == sorted(cat.search(status="complete").run_ids)
    with pytest.raises(ValueError, match="no complete run"):
        cat.search(status="failed").to_dataset()
    # a failed copy, in another sweep, of a run complete here is not a run left out
    write_failure(results, "a0.0-s1", sweep="other", alpha=0.0, seed=1)
    with pytest.warns(UserWarning, match=r"2 of 6 .*1 failed, 1 corrupt"):
        catalog.open_catalog(results).to_dataset()


def test_finished_run_wins_over_stale_failure_record(results):
    write_run(results, run_dataset("r1"))
    write_failure(results, "r1")
    cat = catalog.open_catalog(results)
    assert len(cat) == 1 and cat.df.status.item() == "complete"


def test_same_run_in_two_sweeps(results):
    """A run shared between sweeps (the same run id, so the same RunSpec) is one run: it loads
    without naming a sweep and counts once in a dataset, unless sweep is asked for as a
    dimension."""
    write_run(results, run_dataset("same", sweep="demo"))
    write_run(results, run_dataset("same", sweep="paper"))
    write_run(results, run_dataset("other", sweep="paper", seed=2))
    cat = catalog.open_catalog(results)
    assert len(cat) == 3 and cat.run_ids == ["same", "other"]
    with cat.load("same") as a, cat.load("same", sweep="paper") as b:
        assert a.attrs["sweep"] == "demo" and b.attrs["sweep"] == "paper"
    ds = cat.to_dataset()
    assert ds.p.dims[0] == "seed" and ds.sizes["seed"] == 2
    assert sorted(ds.run_id.values.tolist()) == ["other", "same"]
    both = cat.to_dataset(dims=["sweep", "seed"])
    assert both.sizes["sweep"] == 2 and both.run_id.sel(sweep="demo", seed=2).item() == ""


# --------------------------------------------------------------------------- concurrency

WRITER = textwrap.dedent("""
    import sys, time
    sys.path[:0] = [{tests!r}, {root!r}]
    from test_catalog import run_dataset, write_run
    for k in range({n}):
        write_run({results!r}, run_dataset(f"w{{k:03d}}", seed=k))
        time.sleep(0.005)
""")


def test_reader_never_sees_a_half_written_run(results):
    n = 25
    script = WRITER.format(tests=str(Path(__file__).parent), root=str(ROOT), n=n,
                           results=str(results))
    writer = subprocess.Popen([sys.executable, "-c", script])
    seen, problems = [], []

    def read(record):
        last = 0
        while writer.poll() is None or last < n:
            try:
                cat = catalog.open_catalog(results)
            except Exception as exc:  # any crash fails the test
                problems.append(repr(exc))
                return
            df = cat.df
            if not (df.status == "complete").all():
                problems.append(df[df.status != "complete"][["run_id", "error"]].to_dict("records"))
            if len(df) < last:
                problems.append(f"went back from {last} to {len(df)} runs")
            last = len(df)
            record.append(last)
            if writer.poll() is not None and last == n:
                return

    thread_seen = []
    thread = threading.Thread(target=read, args=(thread_seen,))
    thread.start()
    read(seen)
    thread.join(timeout=60)
    assert writer.wait(timeout=60) == 0
    assert not problems, problems[:3]
    assert len(seen) > 3 and seen[-1] == n and thread_seen[-1] == n
    json.loads((results / INDEX_NAME).read_text())                   # a whole index remains
    assert len(catalog.open_catalog(results).to_dataset().seed) == n


# --------------------------------------------------------------------------- intake-esm

def test_export_intake_esm(results, tmp_path):
    intake = pytest.importorskip("intake")
    pytest.importorskip("intake_esm")
    grid4(results)
    write_failure(results, "bad")
    path = catalog.export_intake_esm(results, tmp_path / "jamsweep_esm")
    assert path.suffix == ".json" and path.with_suffix(".csv").exists()
    esm = intake.open_esm_datastore(str(path))
    assert len(esm.df) == 4 and set(esm.df.run_id) == set(catalog.open_catalog(results)
                                                           .search(status="complete").run_ids)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dsets = esm.search(run_id="a0.001-s2").to_dataset_dict(progressbar=False)
    (ds,) = dsets.values()
    np.testing.assert_allclose(ds.p.values.ravel(), run_dataset("a0.001-s2", alpha=1e-3, seed=2).p.values)
    import ast
    esm = intake.open_esm_datastore(str(path), read_kwargs={
        "converters": {"variable_id": ast.literal_eval}})
    assert "G" in list(esm.df.variable_id.iloc[0])     # parsed into lists of variable names


def test_an_unset_optional_field_is_missing_in_a_numeric_column(results):
    """A run file stores relax.time_max = None as the attribute "none" (netCDF has no null):
    beside runs that set it, the catalog's column stays numeric with the unset run missing, so
    that a query on it works."""
    from engine.driver import spec_attrs
    from engine.spec import RunSpec
    for run_id, time_max in (("cap", 5000.0), ("default", None)):
        spec = RunSpec(N=64, relax={"mode": "converged", "time_max": time_max})
        attrs = {k: v for k, v in spec_attrs(spec).items() if k == "relax_time_max"}
        write_run(results, run_dataset(run_id, **attrs))
    runs = catalog.open_catalog(results).df
    assert runs["relax_time_max"].dtype == np.float64
    by_id = runs.set_index("run_id")["relax_time_max"]
    assert by_id["cap"] == 5000.0 and np.isnan(by_id["default"])
    assert list(runs.query("relax_time_max > 100").run_id) == ["cap"]
    assert list(runs[runs.G_method == "linear_response"].run_id) == ["cap", "default"]
    # None matches the missing value, alone or in a list beside numbers
    cat = catalog.open_catalog(results)
    assert cat.search(relax_time_max=None).run_ids == ["default"]
    assert sorted(cat.search(relax_time_max=[5000.0, None]).run_ids) == ["cap", "default"]
    assert cat.search(relax_time_max=[5000.0]).run_ids == ["cap"]
    # an index written before version 2 kept the attribute's "none": it is rebuilt, not served
    index = results / INDEX_NAME
    data = json.loads(index.read_text())
    for r in data["records"]:
        r["relax_time_max"] = r.get("relax_time_max", "none")
    index.write_text(json.dumps(dict(data, version=1)))
    assert catalog.open_catalog(results).df["relax_time_max"].dtype == np.float64
    # every run unset: still a numeric column, all missing; G_method's legitimate "none" stays
    (results / "demo" / "runs" / "cap.nc").unlink()
    write_run(results, run_dataset("no-G", G_method="none", relax_time_max="none"))
    runs = catalog.open_catalog(results).df
    assert runs["relax_time_max"].isna().all() and runs.query("relax_time_max > 100").empty
    assert set(runs.G_method) == {"linear_response", "none"}


def test_the_catalog_knows_every_optional_runspec_field():
    """records.OPTIONAL_NUMBERS is the set of RunSpec fields that may be None (all numbers)."""
    import typing
    from catalog.records import OPTIONAL_NUMBERS
    from engine.spec import RunSpec, flat_paths
    optional = set()
    for name, path in flat_paths().items():
        model = RunSpec
        for p in path[:-1]:
            model = model.model_fields[p].annotation
        ann = model.model_fields[path[-1]].annotation
        if type(None) in typing.get_args(ann):
            optional.add(name)
            assert set(typing.get_args(ann)) - {type(None)} <= {int, float}, name
    assert optional == OPTIONAL_NUMBERS


def test_a_string_for_a_number_is_an_error_not_an_empty_selection(results):
    """alpha='0.01' against the numeric alpha column matched nothing, silently."""
    grid4(results)
    cat = catalog.open_catalog(results)
    for criterion in ("0.001", ["0.001"], slice("0", None)):
        with pytest.raises(TypeError, match="alpha holds numbers"):
            cat.search(alpha=criterion)
    assert len(cat.search(alpha=0.001)) == 2 and len(cat.search(status="complete")) == 4


def test_runs_left_from_an_earlier_sweep_file_are_marked(results):
    """A run file that its sweep's plan.json no longer lists (the sweep file was edited and run
    again) is in_plan = False, so that a notebook can leave it out as the figures do; without a
    plan.json, or one that lists no runs, every run counts."""
    grid4(results)
    cat = catalog.open_catalog(results)
    assert cat.df["in_plan"].all()
    (results / "demo" / "plan.json").write_text(json.dumps(
        {"sweep": "demo", "runs": [{"run_id": "a0.0-s1"}, {"run_id": "a0.001-s2"}]}))
    cat = catalog.open_catalog(results)
    assert sorted(cat.search(in_plan=True).run_ids) == ["a0.0-s1", "a0.001-s2"]
    assert len(cat.search(in_plan=False)) == 2
    assert "in_plan" not in cat.to_dataset(vars=["p"]).dims
    (results / "demo" / "plan.json").write_text(json.dumps({"sweep": "demo"}))
    assert catalog.open_catalog(results).df["in_plan"].all()
