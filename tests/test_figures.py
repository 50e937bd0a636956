"""jamsweep figures: every figure renders from a tiny catalog, and the data saved beside each
figure is the catalog's (no pixel comparisons)."""

import contextlib
import io
import json
import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import catalog
import engine
from workflow import figures
from workflow.analysis import emt, hysteresis
from workflow.analysis import figures_data as fd

ROOT = Path(__file__).resolve().parents[1]
SWEEP = "tiny"
N = 128


def _phi_spec(alpha, seed):
    return engine.RunSpec(
        N=N, alpha=alpha, seed=seed,
        phi=dict(phi_initial=0.30, phi_max=0.68, phi_min=0.50, dphi=0.02),
        relax=dict(mode="converged", time=50.0),
        measure=dict(vdos=dict(phi=[0.60, 0.66], branch="both"),
                     gr=dict(phi=[0.60], branch="compression", bins=600, r_max=1.2)))


def _pressure_spec(alpha):
    return engine.RunSpec(
        N=N, alpha=alpha, seed=1, protocol="pressure", phi=dict(phi_initial=0.30),
        pressure=dict(p_max=0.008, dp=0.002, A=10.0),
        # T_P long enough for the gas to jam by the second target (a gas is not prolonged)
        relax=dict(mode="converged", time=200.0, time_max=500.0))


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = figures.main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A results directory with 4 phi-protocol runs (alpha 0, 1e-3 x seeds 1, 2) and 2
    pressure-protocol runs, and the figures drawn from it."""
    root = tmp_path_factory.mktemp("figures")
    results = root / "results"
    runs_dir = results / SWEEP / "runs"
    runs_dir.mkdir(parents=True)
    specs = [_phi_spec(a, s) for a in (0.0, 0.001) for s in (1, 2)]
    specs += [_pressure_spec(a) for a in (0.0, 0.001)]
    datasets = {}
    for spec in specs:
        ds = engine.run(spec, sweep=SWEEP)
        ds.to_netcdf(runs_dir / f"{spec.run_id}.nc")
        datasets[spec.run_id] = (spec, ds)
    out = root / "figures"
    rc, stdout, stderr = _run(["--results", str(results), "--out", str(out)])
    return dict(results=results, out=out, rc=rc, stdout=stdout, stderr=stderr, runs=datasets)


def _phi_runs(tiny, alpha, protocol="phi"):
    return [ds for spec, ds in tiny["runs"].values()
            if spec.alpha == alpha and spec.protocol == protocol]


def _csv(tiny, name):
    return pd.read_csv(tiny["out"] / f"{name}.csv")


def test_every_figure_is_drawn_with_its_data(tiny):
    assert tiny["rc"] == 0, tiny["stdout"] + tiny["stderr"]
    n = len(figures.FIGURE_NAMES)
    assert f"{n} drawn, 0 skipped, 0 failed" in tiny["stdout"], tiny["stdout"] + tiny["stderr"]
    for name in figures.FIGURE_NAMES:
        for ext in ("png", "pdf", "csv"):
            path = tiny["out"] / f"{name}.{ext}"
            assert path.is_file() and path.stat().st_size > 0, path
        assert (tiny["out"] / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (tiny["out"] / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"
        assert len(_csv(tiny, name)) > 0, name
    assert not list(tiny["out"].glob(".tmp-*")), "temporary files left behind"


def test_p_and_G_of_phi_are_the_seed_averages(tiny):
    for name, var in (("fig1a_p_phi", "p"), ("fig1b_G_phi", "G")):
        t = _csv(tiny, name)
        for alpha in (0.0, 0.001):
            runs = _phi_runs(tiny, alpha)
            for branch in fd.BRANCHES:
                ref = hysteresis.seed_average(runs, var, branch)
                got = t[(t["alpha"] == alpha) & (t["branch"] == branch)].sort_values("phi")
                np.testing.assert_allclose(got["phi"], ref["phi"].values, rtol=0, atol=1e-12)
                np.testing.assert_allclose(got[f"{var}_mean"], ref[f"{var}_mean"].values,
                                           rtol=1e-12, atol=0)
                np.testing.assert_allclose(got[f"{var}_sem"], ref[f"{var}_sem"].values,
                                           rtol=1e-10, atol=1e-300, equal_nan=True)
                assert (got[f"{var}_n"].to_numpy() == ref["n"].values).all()


def test_zero_pressure_states_are_marked_and_left_out_of_fig1a(tiny):
    """Zero pressure as phi_p0 takes it: the seed mean of p, a granular gas's (no contacts)
    kinetic pressure counted as 0, below p_tol = 1e-7 (recomputed here from the runs)."""
    t = _csv(tiny, "fig1a_p_phi")
    for row in t.itertuples():
        static = []
        for ds in _phi_runs(tiny, row.alpha):
            k = np.flatnonzero((ds["branch"].values == row.branch)
                               & np.isclose(ds["phi"].values, row.phi))
            if k.size:
                static.append(float(ds["p"][k[0]]) if int(ds["n_contacts"][k[0]]) > 0 else 0.0)
        assert row.zero_pressure == (abs(np.mean(static)) < 1e-7), row
    assert not t.loc[t["zero_pressure"], "plotted"].any()


def test_phi_p0_is_hysteresis_phi_p0_of_the_runs(tiny):
    per_run = pd.read_csv(tiny["out"] / "phi_p0.csv")
    pent = pd.read_csv(tiny["out"] / "fig1a_p_phi.pentagons.csv")
    assert len(per_run) == 8
    for (spec, ds) in tiny["runs"].values():
        if spec.protocol != "phi":
            continue
        for branch in fd.BRANCHES:
            row = per_run[(per_run["run_id"] == spec.run_id) & (per_run["branch"] == branch)]
            want = hysteresis.phi_p0(ds, branch, p_tol=spec.p_tol)
            got = float(row["phi_p0"].iloc[0])
            assert (math.isnan(want) and math.isnan(got)) or got == pytest.approx(want, abs=1e-12)
    for alpha in (0.0, 0.001):
        for branch in fd.BRANCHES:
            vals = np.array([hysteresis.phi_p0(ds, branch) for ds in _phi_runs(tiny, alpha)])
            vals = vals[np.isfinite(vals)]
            row = pent[(pent["alpha"] == alpha) & (pent["branch"] == branch)]
            if vals.size:
                assert float(row["phi_p0_mean"].iloc[0]) == pytest.approx(vals.mean(), abs=1e-12)
                assert int(row["n"].iloc[0]) == vals.size
            assert (row["y"] == 0.0).all()   # drawn on p = 0


def test_emt_fit_and_collapse_numbers(tiny):
    meta = json.loads((tiny["out"] / "fig3c_collapse.json").read_text())
    comp = [ds.isel(state=np.flatnonzero(ds["branch"].values == "compression"))
            for ds in _phi_runs(tiny, 0.0)]
    G = np.concatenate([d["G"].values for d in comp])
    Pi0, E0, info = emt.fit_marginal(np.concatenate([d["Z"].values for d in comp]),
                                     np.concatenate([d["p"].values for d in comp]),
                                     np.where(G < 0, np.nan, G))  # (emt_fit's docstring)
    assert meta["Pi0"] == pytest.approx(Pi0, rel=1e-12)
    assert meta["E0"] == pytest.approx(E0, rel=1e-12)
    assert (meta["n_p"], meta["n_G"]) == (info["n_p"], info["n_G"])
    assert f"Pi0/E = {Pi0:.4g}" in tiny["stdout"]
    t = _csv(tiny, "fig3c_collapse")
    assert set(t["alpha"]) == {0.001}          # cohesive packings only
    shown = t[t["plotted"]]
    rms, n = emt.collapse_quality(shown["x_mean"], shown["y_mean"])
    assert meta["collapse_rms"] == pytest.approx(rms, rel=1e-12) and meta["collapse_n"] == n
    # ... and over every plotted point with x >= 0, the states under tension (x > 1) included
    stable = shown[shown["x_mean"] >= 0]
    assert meta["collapse_n_all"] == len(stable.dropna(subset=["y_mean"])) >= meta["collapse_n"]
    assert meta["collapse_rms_all"] == pytest.approx(
        np.sqrt(np.nanmean((stable["y_mean"] - np.sqrt(stable["x_mean"])) ** 2)), rel=1e-12)
    # x and y of each plotted point: per-run excess rigidity, then the mean over the seeds
    runs = _phi_runs(tiny, 0.001)
    for row in shown.itertuples():
        xs, ys = [], []
        for ds in runs:
            k = np.flatnonzero((ds["branch"].values == row.branch)
                               & np.isclose(ds["phi"].values, row.phi, atol=1e-12, rtol=0))
            x, y = emt.excess_rigidity(ds["G"].values[k], ds["Z"].values[k], ds["p"].values[k],
                                       Pi0, E0)
            xs.append(float(x[0]))
            ys.append(float(y[0]))
        assert row.x_mean == pytest.approx(np.mean(xs), rel=1e-10)
        assert row.y_mean == pytest.approx(np.mean(ys), rel=1e-10)


def test_stability_diagram_points_and_line(tiny):
    t = _csv(tiny, "fig3a_p_dZ")
    line = pd.read_csv(tiny["out"] / "fig3a_p_dZ.pc_line.csv")
    meta = json.loads((tiny["out"] / "fig3a_p_dZ.json").read_text())
    np.testing.assert_allclose(line["p_c"], meta["Pi0"] * line["dZ"] ** 2, rtol=1e-12)
    shown = t[t["plotted"]]
    assert len(shown) > 0
    assert (shown["dZ_n"] == shown["n_runs"]).all()
    for row in shown.itertuples():
        Z = [float(ds["Z"].values[(ds["branch"].values == row.branch)
                                  & np.isclose(ds["phi"].values, row.phi, atol=1e-12)][0])
             for ds in _phi_runs(tiny, row.alpha)]
        assert row.dZ_mean == pytest.approx(np.mean(Z) - 6.0, rel=1e-10, abs=1e-12)
    assert isinstance(meta["inset"], dict) and meta["inset"]["alpha"] == 0.001
    inset = pd.read_csv(tiny["out"] / "fig3a_p_dZ.inset.csv")
    assert (inset["phi"] == 0.6).all() and (inset["branch"] == "compression").all()


def test_force_law_schematic_data(tiny):
    t = _csv(tiny, "fig2_force_law")
    assert (t["alpha"] == figures.FORCE_LAW_ALPHA).all()
    np.testing.assert_array_equal(t["f"], engine.pair_force(t["r"].to_numpy(), 0.1))
    a = 0.1
    assert set(t["regime"]) == {"i", "ii", "iii", "none"}
    assert (t.loc[t["regime"] == "i", "f"] >= 0).all()
    assert (t.loc[t["regime"] == "ii", "r"] < 1 - a).all()
    assert (t.loc[t["regime"] == "iii", "s"] == -1).all()


def test_spectra_and_gr_data_are_the_run_blocks(tiny):
    v = _csv(tiny, "figS7_vdos_cohesive")
    runs = _phi_runs(tiny, 0.001)
    for phi, rows in v.groupby("phi"):
        blocks = [ds.isel(vdos_state=int(np.flatnonzero(
            (ds["vdos_branch"].values == "compression") & np.isclose(ds["vdos_phi"].values, phi))[0]))
            for ds in runs]
        np.testing.assert_allclose(rows["D_M_mean"], np.mean([b["D_M"].values for b in blocks], 0),
                                   rtol=1e-12)
        np.testing.assert_allclose(rows["D_Mun_mean"],
                                   np.mean([b["D_Mun"].values for b in blocks], 0), rtol=1e-12)
    g = _csv(tiny, "figS4_gr")
    assert set(g["alpha"]) == {0.001}
    np.testing.assert_allclose(g["gr_mean"], np.mean([ds["gr"].values[0] for ds in runs], 0),
                               rtol=1e-12)
    assert g["r_repulsive"].iloc[0] == pytest.approx(0.998)
    s = _csv(tiny, "figS8_area_S")
    for row in s.itertuples():
        at = [(ds["vdos_branch"].values == row.branch) & np.isclose(ds["vdos_phi"].values, row.phi)
              for ds in _phi_runs(tiny, row.alpha)]
        vals = [float(ds["S"].values[k][0]) for ds, k in zip(_phi_runs(tiny, row.alpha), at)
                if ds["n_modes_M"].values[k][0] > 0]  # (the seeds with a spectrum)
        assert row.n == len(vals)
        if vals:
            assert row.S_mean == pytest.approx(np.mean(vals), rel=1e-12, abs=1e-15)
        else:
            assert math.isnan(row.S_mean)


def test_seed_means_of_spectra_leave_out_states_without_one(tiny):
    """A seed whose vDOS state has no contact network is stored with D = 0, S = 0 and
    n_modes_M = 0: the seed means of the vDOS, of S and of p and Z at those states are over
    the seeds with a spectrum (averaging the zeros in would give int D d omega < 1 and bias S
    towards 0 near jamming, where some seeds are jammed and some not)."""
    a, b = _phi_runs(tiny, 0.001)
    k = 0
    assert int(a["n_modes_M"][k]) > 0 and int(b["n_modes_M"][k]) > 0
    empty = b.copy(deep=True)
    for name in ("D_M", "D_Mun", "S", "S_modes", "n_modes_M", "n_modes_Mun"):
        empty[name][k] = 0
    runs = [fd.Run(f"r{i}", SWEEP, "phi", 0.001, N, i, 1e-7, ds)
            for i, ds in enumerate((a, empty))]
    groups = {(0.001, N): runs}
    branch, phi = str(a["vdos_branch"].values[k]), round(float(a["vdos_phi"].values[k]), 10)
    s = fd.area_frame(groups)
    row = s[(s["branch"] == branch) & (s["phi"] == phi)].iloc[0]
    assert row["n"] == 1
    assert row["S_mean"] == float(a["S"][k]) and row["S_modes_mean"] == float(a["S_modes"][k])
    assert row["p_mean"] == float(a["p"][int(a["vdos_index"][k])])
    v = fd.vdos_frame(groups)
    v = v[(v["branch"] == branch) & (v["phi"] == phi)]
    np.testing.assert_array_equal(v["D_M_mean"], a["D_M"].values[k])
    assert (v["n"] == 1).all()
    # with both seeds empty: no mean at all (NaN), not a spectrum of zeros
    both = fd.vdos_frame({(0.001, N): [runs[1], fd.Run("r2", SWEEP, "phi", 0.001, N, 2, 1e-7,
                                                          empty)]})
    both = both[(both["branch"] == branch) & (both["phi"] == phi)]
    assert both["D_M_mean"].isna().all() and (both["n"] == 0).all()


def test_run_dataset_keeps_the_vdos_metadata(tiny):
    """How D is normalised, which log S takes and which rattlers were removed travel with the
    spectra's variables into the file."""
    from engine.spectra import ZERO_TOL
    spec = next(sp for sp, _ in tiny["runs"].values() if sp.protocol == "phi")
    with xr.open_dataset(tiny["results"] / SWEEP / "runs" / f"{spec.run_id}.nc") as ds:
        for name in ("D_M", "D_Mun", "S", "S_modes"):
            attrs = ds[name].attrs
            assert attrs["vdos_log_base"] == "e"
            assert attrs["vdos_normalisation"].startswith("int D d omega = 1")
            assert attrs["vdos_remove_rattlers"] == "True"
            assert attrs["vdos_zero_tol"] == ZERO_TOL


def test_pressure_collapse_data(tiny):
    t = _csv(tiny, "figS9_pressure_collapse")
    meta = json.loads((tiny["out"] / "figS9_pressure_collapse.json").read_text())
    assert set(t["alpha"]) == {0.0, 0.001}
    for alpha in (0.0, 0.001):
        (ds,) = _phi_runs(tiny, alpha, protocol="pressure")
        x, _ = emt.excess_rigidity(ds["G"].values, ds["Z"].values, ds["p"].values, meta["Pi0"],
                                   meta["E0"])
        got = t[t["alpha"] == alpha]
        for row in got.itertuples():
            k = np.flatnonzero((ds["branch"].values == row.branch)
                               & np.isclose(ds["p_target"].values, row.p_target, rtol=1e-10))
            assert k.size == 1
            assert (math.isnan(row.x_mean) and math.isnan(x[k[0]])) or \
                row.x_mean == pytest.approx(x[k[0]], rel=1e-12)


def test_reader_without_the_catalog_finds_the_same_runs(tiny):
    direct = fd.scan_run_files(tiny["results"])
    via = fd.load_runs(tiny["results"])
    assert sorted(r.run_id for r in direct) == sorted(r.run_id for r in via) \
        == sorted(tiny["runs"])


def test_missing_blocks_and_runs_skip_figures_with_a_reason(tiny, tmp_path):
    """Only one repulsive run, without vDOS and g(r): the cohesive, spectral and pressure
    figures are skipped, one line each, and the command still succeeds."""
    spec, ds = next(v for v in tiny["runs"].values()
                    if v[0].protocol == "phi" and v[0].alpha == 0.0)
    keep = [v for v in ds.data_vars if ds[v].dims == ("state",)]
    runs = tmp_path / "results" / "one" / "runs"
    runs.mkdir(parents=True)
    ds[keep].to_netcdf(runs / f"{spec.run_id}.nc")
    rc, out, err = _run(["--results", str(tmp_path / "results"), "--out", str(tmp_path / "f")])
    assert rc == 0, out + err
    skipped = {line.split()[1].rstrip(":") for line in out.splitlines()
               if line.startswith("skipped")}
    assert {"fig3c_collapse", "figS1_p_phi_zoom", "figS2_G_p", "figS4_gr", "figS5_psi_p",
            "figS6_vdos_repulsive", "figS7_vdos_cohesive", "figS8_area_S",
            "figS9_pressure_collapse"} <= skipped
    assert {"fig1a_p_phi", "fig1b_G_phi", "fig2_force_law"}.isdisjoint(skipped)
    assert (tmp_path / "f" / "fig1a_p_phi.png").is_file()
    assert "failed" not in err


def test_empty_results_dir_exits_1_and_a_missing_one_2_with_a_clear_message(tmp_path):
    (tmp_path / "empty").mkdir()
    rc, out, err = _run(["--results", str(tmp_path / "empty")])
    assert rc == 1
    assert "no complete run" in err and "no figure drawn" in err
    rc, out, err = _run(["--results", str(tmp_path / "nowhere")])
    assert rc == 2 and "does not exist" in err
    assert not (tmp_path / "empty" / "figures").exists()


def test_cli_delegates_to_figures(tmp_path):
    cli = pytest.importorskip("workflow.cli")
    with contextlib.redirect_stderr(io.StringIO()) as err:
        assert cli.main(["figures", "--results", str(tmp_path)]) == 1
    assert "no complete run" in err.getvalue()


def test_bad_options(tmp_path):
    rc, out, err = _run(["--results", str(tmp_path), "--only", "fig99"])
    assert rc == 2 and "unknown figure" in err


def test_a_sweep_or_size_not_in_the_results_is_bad_input(tiny, tmp_path):
    rc, out, err = _run(["--results", str(tiny["results"]), "--out", str(tmp_path),
                         "--sweep", "nosuch"])
    assert rc == 2 and "--sweep nosuch: no such sweep" in err and f"(sweeps: {SWEEP})" in err
    rc, out, err = _run(["--results", str(tiny["results"]), "--out", str(tmp_path), "--N", "999"])
    assert rc == 2 and f"no phi-protocol run has N = 999 (N of the phi-protocol runs: {N})" in err
    rc, out, err = _run(["--results", str(tiny["results"]), "--N", "0"])
    assert rc == 2 and "must be an integer >= 2" in err
    assert not any(tmp_path.iterdir())  # nothing drawn


def test_runs_that_differ_in_more_than_the_seed_are_not_averaged_unless_asked(tiny, tmp_path):
    """A second sweep's run at the same alpha and N but another dphi: averaging it with the
    first sweep's seeds would mix protocols in one error bar, so that is an error unless
    --pool is given."""
    results = tmp_path / "results"
    shutil.copytree(tiny["results"] / SWEEP, results / SWEEP)
    spec, ds = next(v for v in tiny["runs"].values()
                    if v[0].protocol == "phi" and v[0].alpha == 0.0)
    other = results / "other" / "runs"
    other.mkdir(parents=True)
    ds.assign_attrs(dphi=0.01, sweep="other", run_id="x").to_netcdf(other / "x.nc")
    rc, out, err = _run(["--results", str(results), "--out", str(tmp_path / "f"),
                         "--only", "fig1a"])
    assert rc == 2, out + err
    assert f"alpha = 0, N = {N}: the 3 runs (2 sweeps: other, {SWEEP}) differ in dphi" in err
    assert "--pool" in err and not (tmp_path / "f").exists()
    rc, out, err = _run(["--results", str(results), "--out", str(tmp_path / "f"),
                         "--only", "fig1a", "--pool"])
    assert rc == 0 and "averaged together (--pool)" in out
    rc, out, err = _run(["--results", str(results), "--out", str(tmp_path / "g"),
                         "--only", "fig1a", "--sweep", SWEEP])
    assert rc == 0 and "differ in" not in out + err
    # a run its sweep's plan no longer lists (the sweep file was edited) is not averaged in
    (results / "other" / "plan.json").write_text(json.dumps({"runs": [{"run_id": "y"}]}))
    rc, out, err = _run(["--results", str(results), "--out", str(tmp_path / "h"),
                         "--only", "fig1a"])
    assert rc == 0, out + err
    assert "1 run of sweep other not in its plan.json" in out and "differ in" not in out + err
    assert f"alpha = 0, N = {N}: 2 runs" in out
    # a run in two sweeps (the same run id: the same RunSpec) is one run, not two seeds
    (results / "other" / "plan.json").unlink()
    shutil.copy(results / SWEEP / "runs" / f"{spec.run_id}.nc", other / f"{spec.run_id}.nc")
    (other / "x.nc").unlink()
    rc, out, err = _run(["--results", str(results), "--out", str(tmp_path / "j"),
                         "--only", "fig1a"])
    assert rc == 0 and f"run {spec.run_id} is in sweeps other and {SWEEP}: counted once" in out
    assert f"alpha = 0, N = {N}: 2 runs" in out
    ds.assign_attrs(dphi=0.01, sweep="other", run_id="x").to_netcdf(other / "x.nc")
    # a plan.json jamsweep run did not write says nothing about the runs: all are kept
    for text in ("[]", "{}", '{"runs": null}', '{"runs": ["y"]}'):
        (results / "other" / "plan.json").write_text(text)
        rc, out, err = _run(["--results", str(results), "--out", str(tmp_path / "i"),
                             "--only", "fig1a", "--pool"])
        assert rc == 0 and "plan.json of sweep other lists no run ids" in out, (text, out + err)
        assert f"alpha = 0, N = {N}: 3 runs" in out


# --- sweep files ---------------------------------------------------------------------------------

def _specs(path):
    try:
        from workflow.sweep import load_sweep
    except ImportError:   # the sweep module is not there: expand the grid here
        return _expand(path)
    return [r.spec for r in load_sweep(path).runs]


def _expand(path):
    import itertools
    data = tomllib.loads(Path(path).read_text())
    grid = data["grid"]
    blocks = {k: v for k, v in data.items() if k in ("phi", "pressure", "relax", "measure",
                                                      "engine")}
    out = []
    for combo in itertools.product(*grid.values()):
        flat = dict(zip(grid, combo))
        nested = {k: dict(v) for k, v in blocks.items()}
        nested.update(flat)
        out.append(engine.RunSpec(**nested))
    return out


@pytest.mark.parametrize("name", ["paper", "paper-pressure", "quick-paper", "quick-paper-pressure"])
def test_sweep_files_are_valid(name):
    specs = _specs(ROOT / "sweeps" / f"{name}.toml")
    assert specs
    assert all(isinstance(s, engine.RunSpec) for s in specs)
    assert len({s.run_id for s in specs}) == len(specs)
    protocol = "pressure" if name.endswith("pressure") else "phi"
    assert {s.protocol for s in specs} == {protocol}
    alphas = {s.alpha for s in specs}
    assert alphas == ({0.0, 1e-4, 1e-3} if protocol == "pressure" else {0.0, 1e-3})
    assert len({s.seed for s in specs}) >= 2
    if name == "paper":
        assert {s.N for s in specs} == {4000, 1000}
        s = specs[0]
        # the seed's T_R of damped dynamics, finished to rest (sweeps/paper.toml, Decisions)
        assert (s.phi.dphi, s.relax.time, s.phi.phi_max) == (1e-4, 100.0, 0.68)
        assert (s.relax.mode, s.relax.force_tol, s.relax.fire_first) == ("converged", 1e-9, False)
    if name == "paper-pressure":
        s = specs[0]
        assert (s.pressure.dp, s.pressure.p_max, s.pressure.A, s.relax.time) == (1e-5, 0.017, 10.0,
                                                                                 400.0)
    if name.startswith("quick"):
        assert {s.N for s in specs} <= set(range(400, 601))


# --- tidy-data builders on synthetic runs ---------------------------------------------------------

def _synthetic(seed, G, Z, p=None):
    phi = np.array([0.60, 0.62, 0.64, 0.64, 0.62])
    branch = ["compression"] * 3 + ["decompression"] * 2
    p = np.array([1e-3, 2e-3, 3e-3, 2.5e-3, 1.5e-3]) * (1 + 0.1 * seed) if p is None else p
    ds = xr.Dataset({"p": ("state", p), "G": ("state", np.asarray(G, float)),
                     "Z": ("state", np.asarray(Z, float)), "psi": ("state", np.zeros(5))},
                    coords={"phi": ("state", phi), "branch": ("state", branch)},
                    attrs=dict(protocol="phi", alpha=0.0, N=100, seed=seed, p_tol=1e-7))
    return fd._run_from_dataset(ds, f"run{seed}", "syn")


def test_seed_means_never_fill_unmeasured_states():
    runs = [_synthetic(1, [0.1, np.nan, 0.3, 0.2, np.nan], [6.5, 6.6, 6.7, 6.6, 6.5]),
            _synthetic(2, [0.2, np.nan, 0.5, 0.4, np.nan], [6.4, 0.0, 6.9, 6.8, 6.3])]
    t = fd.hysteresis_frame({(0.0, 100): runs}, ["p", "G", "dZ"])
    c = t[t["branch"] == "compression"].set_index("phi")
    assert math.isnan(c.loc[0.62, "G_mean"]) and c.loc[0.62, "G_n"] == 0
    assert c.loc[0.60, "G_mean"] == pytest.approx(0.15) and c.loc[0.64, "G_mean"] == pytest.approx(0.4)
    # Z = 0 (no contact network) is left out of Z - Z_iso, not averaged in as -6
    assert c.loc[0.62, "dZ_mean"] == pytest.approx(0.6) and c.loc[0.62, "dZ_n"] == 1
    # where nothing is missing, the mean is hysteresis.seed_average's
    ref = hysteresis.seed_average([r.ds for r in runs], "p", "compression")
    np.testing.assert_allclose(c["p_mean"].to_numpy(), ref["p_mean"].values, rtol=1e-14)
    np.testing.assert_allclose(c["p_sem"].to_numpy(), ref["p_sem"].values, rtol=1e-10)


def test_emt_fit_recovers_synthetic_coefficients():
    dZ = np.linspace(0.05, 1.5, 30)
    Pi0, E0 = 0.0067, 0.0435
    ds = xr.Dataset({"p": ("state", Pi0 * dZ**2), "G": ("state", E0 * dZ),
                     "Z": ("state", 6.0 + dZ)},
                    coords={"phi": ("state", np.linspace(0.64, 0.68, 30)),
                            "branch": ("state", ["compression"] * 30)},
                    attrs=dict(protocol="phi", alpha=0.0, N=100, seed=1, p_tol=1e-7))
    fit = fd.emt_fit([fd._run_from_dataset(ds, "r", "s")])
    assert fit["Pi0"] == pytest.approx(Pi0, rel=1e-12) and fit["E0"] == pytest.approx(E0, rel=1e-12)
    assert fit["n_p"] == int(np.sum(dZ < 1.0)) and fit["n_G_negative"] == 0
    # two states unstable to shear (G < 0, as small packings near a rearrangement have) are
    # left out of E0, which least squares would let them pull down by a third
    G = E0 * dZ
    G[[3, 9]] = -4 * E0 * dZ[[3, 9]]
    fit = fd.emt_fit([fd._run_from_dataset(ds.assign(G=("state", G)), "r", "s")])
    assert fit["E0"] == pytest.approx(E0, rel=1e-12) and fit["n_G_negative"] == 2
    assert fit["n_G"] == int(np.sum(dZ < 1.0)) - 2
    _, E0_all, _ = emt.fit_marginal(6.0 + dZ, Pi0 * dZ**2, G)
    assert E0_all < 0.8 * E0


def test_run_attributes_are_the_runspec_fields_and_the_catalog_grid_their_varying_ones(tiny):
    """A run's dataset attributes are its RunSpec fields and the run's metadata (DESIGN.md); a
    measurement block's own attributes (g(r)'s regime boundaries, which follow alpha) sit on
    its variable. So the catalog of these runs, unfiltered, has alpha and seed for its grid
    and nothing derived from them."""
    metadata = {"run_id", "spec_json", "jamsweep_version", "git_commit", "engine_sources",
                "status", "created",
                "sweep", "total_wall_time", "n_planned_states", "ended_by"}
    for spec, ds in tiny["runs"].values():
        assert set(ds.attrs) - set(spec.flat()) <= metadata
        if "gr" in ds:
            assert ds["gr"].attrs["r_repulsive"] == pytest.approx(1 - 2 * spec.alpha)
    cat = catalog.open_catalog(tiny["results"]).search(protocol="phi")
    p = cat.to_dataset(vars=["p"])["p"]
    assert p.dims == ("alpha", "seed", "branch", "phi")
    # every cell holds a run: the two seeds' runs at each alpha, no combination made up
    assert int(p.notnull().any(["branch", "phi"]).sum()) == 4


# x and y of the points each figure draws, as columns of the data saved beside it (its axes)
DRAWN_COLUMNS = {
    "fig1a_p_phi": ("phi", "p_static_mean"),
    "fig1c_G_sqrtp": ("sqrt_p", "G_mean"),
    "fig3a_p_dZ": ("dZ_mean", "p_mean"),
    "fig3b_G_dZ": ("dZ_mean", "G_mean"),
    "figS1_p_phi_zoom": ("phi", "p_static_mean"),
    "figS2_G_p": ("p_static_mean", "G_mean"),
    "figS5_psi_p": ("p_static_mean", "psi_mean"),
}


@pytest.mark.parametrize("name", sorted(DRAWN_COLUMNS))
def test_each_figure_draws_its_saved_columns_on_its_axes(tiny, tmp_path, monkeypatch, name):
    """The points on a figure's main axes are its saved rows marked plotted, x and y the
    columns DRAWN_COLUMNS names for its axes, each group in its own alpha and branch."""
    drawn = []
    original = figures.points

    def record(ax, x, y, **kw):
        drawn.append((ax, np.asarray(x, float), np.asarray(y, float), kw["alpha"], kw["branch"]))
        return original(ax, x, y, **kw)

    monkeypatch.setattr(figures, "points", record)
    rc, stdout, stderr = _run(["--results", str(tiny["results"]), "--out", str(tmp_path),
                               "--only", name])
    assert rc == 0 and "1 drawn" in stdout, stdout + stderr
    main = [c for c in drawn if c[0] is c[0].figure.axes[0]]
    xcol, ycol = DRAWN_COLUMNS[name]
    t = _csv(tiny, name)
    t = t[t["plotted"] & (t["panel"] == "main" if "panel" in t else True)]  # (not the inset)
    assert len(t) > 0 and len(main) > 0
    for alpha in sorted(set(t["alpha"])):
        for branch in fd.BRANCHES:
            want = t[(t["alpha"] == alpha) & (t["branch"] == branch)]
            got = [c for c in main if c[3] == alpha and c[4] == branch]
            x = np.concatenate([c[1] for c in got]) if got else np.array([])
            y = np.concatenate([c[2] for c in got]) if got else np.array([])
            order, ref = np.lexsort((y, x)), np.lexsort((want[ycol], want[xcol]))
            np.testing.assert_allclose(x[order], want[xcol].to_numpy()[ref], rtol=1e-12)
            np.testing.assert_allclose(y[order], want[ycol].to_numpy()[ref], rtol=1e-12)


def test_figures_of_runs_that_obey_the_emt_recover_its_coefficients(tmp_path):
    """Runs built from the EMT itself, with known Pi0 and E0: marginal repulsive runs
    (p = Pi0 dZ^2, G = E0 dZ) and cohesive runs with G = G_emt(Z, p) below p_c. From the
    files, Figs. 1c, 3b and 3c give back E0 / sqrt(Pi0) as the slope of G against sqrt(p),
    G0(Z) = E0 (Z - 6) as the line of Fig. 3b and a collapse onto y = sqrt(1 + x) - 1 whose
    per-state RMS is round-off."""
    Pi0, E0 = 0.0067, 0.0435
    runs = tmp_path / "syn" / "runs"
    runs.mkdir(parents=True)
    up = np.round(np.arange(0.50, 0.68 + 1e-9, 0.002), 10)
    phi = np.concatenate([up, up[::-1][1:]])
    branch = np.array(["compression"] * up.size + ["decompression"] * (up.size - 1))
    comp = branch == "compression"

    def save(name, alpha, seed, p, Z, G):
        ds = xr.Dataset({"p": ("state", p), "Z": ("state", Z), "G": ("state", G),
                         "psi": ("state", np.zeros_like(p)),
                         "n_contacts": ("state", np.where(Z > 0, 100, 0))},
                        coords={"phi": ("state", phi), "branch": ("state", branch)},
                        attrs=dict(protocol="phi", alpha=alpha, N=500, seed=seed, p_tol=1e-7,
                                   status="complete"))
        ds.to_netcdf(runs / f"{name}.nc")

    for seed in (1, 2):
        p = 0.2 * np.clip(phi - np.where(comp, 0.64, 0.645) - 5e-4 * seed, 0.0, None)
        dZ = np.sqrt(p / Pi0)
        save(f"rep{seed}", 0.0, seed, p, np.where(p > 0, 6.0 + dZ, 0.0), E0 * dZ)
        p = np.where(comp, 0.05 * np.clip(phi - 0.60, 0.0, None), 0.05 * (phi - 0.62))
        p = p * (1 + 0.01 * seed)
        Z = np.where(comp & (p <= 0), 0.0, 6.2 + 8 * np.clip(phi - 0.55, 0.0, None) + 0.01 * seed)
        G = np.where(Z > 6, np.ma.filled(emt.G_emt(Z, p, Pi0, E0), np.nan), 0.0)
        save(f"coh{seed}", 0.001, seed, p, Z, G)
    out = tmp_path / "fig"
    ctx = figures.Context(fd.scan_run_files(str(tmp_path)), str(out))
    for draw in (figures.fig1c, figures.fig3b, figures.fig3c):
        draw(ctx)
    collapse = json.loads((out / "fig3c_collapse.json").read_text())
    assert collapse["Pi0"] == pytest.approx(Pi0, rel=1e-12)
    assert collapse["E0"] == pytest.approx(E0, rel=1e-12)
    assert collapse["collapse_n_states"] > 50 and collapse["collapse_rms_states"] < 1e-12
    # seed means of two repulsive runs with shifted phi_J are no longer on G = c sqrt(p)
    # exactly: the slope is E0 / sqrt(Pi0) to the spread the shift makes
    slope = json.loads((out / "fig1c_G_sqrtp.json").read_text())["slope"]
    assert slope == pytest.approx(E0 / np.sqrt(Pi0), rel=1e-3)
    line = pd.read_csv(out / "fig3b_G_dZ.G0_line.csv")
    np.testing.assert_allclose(line["G0"], E0 * line["dZ"], rtol=1e-12, atol=1e-15)


def test_fig1c_line_is_the_fit_on_the_shear_stable_repulsive_points(tiny):
    """The G ∝ p^(1/2) line: least squares through the origin on the repulsive seed means with
    p >= p_tol and G >= 0 (the points with G < 0 left out, as from the EMT fit), recomputed
    here from the figure's CSV."""
    t = _csv(tiny, "fig1c_G_sqrtp")
    meta = json.loads((tiny["out"] / "fig1c_G_sqrtp.json").read_text())
    rep = t[(t["alpha"] == 0) & t["plotted"] & ~t["zero_pressure"]]
    assert meta["n_G_negative"] == int((rep["G_mean"] < 0).sum())
    rep = rep[rep["G_mean"] >= 0]
    x, y = rep["sqrt_p"].to_numpy(), rep["G_mean"].to_numpy()
    assert meta["n"] == len(rep) >= 2
    assert meta["slope"] == pytest.approx(np.dot(x, y) / np.dot(x, x), rel=1e-12)


def test_fig1c_draws_a_granular_gas_at_zero_pressure(tiny):
    """States where no run has a contact network (n_contacts = 0 in every seed, read from the
    runs themselves) are drawn at p^(1/2) = 0 in Fig. 1c, however much kinetic pressure the
    gas keeps, as Fig. 1a and phi_p0 count them (review 2026-12-22: they were drawn at the
    raw p's square root); and in Fig. S2 at p = 0."""
    gas = {}
    for spec, ds in tiny["runs"].values():
        if spec.protocol != "phi":
            continue
        for b, ph, n in zip(ds["branch"].values, ds["phi"].values, ds["n_contacts"].values):
            key = (spec.alpha, str(b), round(float(ph), 10))
            gas[key] = gas.get(key, True) and n == 0
    t = _csv(tiny, "fig1c_G_sqrtp")
    t = t[t["plotted"]]
    is_gas = np.array([gas[(a, str(b), round(ph, 10))]
                       for a, b, ph in zip(t["alpha"], t["branch"], t["phi"])])
    assert is_gas.sum() >= 5 and (t.loc[is_gas, "p_mean"] > 0).sum() >= 5  # a moving gas
    assert (t.loc[is_gas, "sqrt_p"] == 0).all()
    assert (t.loc[~is_gas, "sqrt_p"] > 0).any()
    s2 = _csv(tiny, "figS2_G_p")
    s2 = s2[s2["plotted"]]
    is_gas = np.array([gas[(a, str(b), round(ph, 10))]
                       for a, b, ph in zip(s2["alpha"], s2["branch"], s2["phi"])])
    assert is_gas.any() and (s2.loc[is_gas, "p_static_mean"] == 0).all()


def test_sizes_left_out_of_the_figures_get_a_note(tmp_path):
    """The figures draw one N per alpha (the largest, or --N): the runs of the other sizes
    are named in a note with their count, not dropped silently (new-user review)."""
    from types import SimpleNamespace
    ds = xr.Dataset()

    def run(alpha, N, protocol="phi"):
        return SimpleNamespace(protocol=protocol, alpha=alpha, N=N, ds=ds, sweep="s")
    runs = [run(0.0, 256), run(0.0, 128), run(0.0, 128), run(0.005, 128), run(0.0, 64, "pressure"),
            run(0.0, 512, "pressure")]
    notes = figures.Context(runs, tmp_path).notes
    assert notes == ["phi protocol alpha = 0, N = 128: 2 runs not drawn: the figures draw one N "
                     "per alpha, the largest unless --N is given (--N picks it)",
                     "pressure protocol alpha = 0, N = 64: 1 run not drawn: the figures draw "
                     "one N per alpha, the largest (--N applies to the phi protocol only)"]
    notes = figures.Context(runs, tmp_path, N=128).notes
    assert [n.split(":")[0] for n in notes] == ["phi protocol alpha = 0, N = 256",
                                                "pressure protocol alpha = 0, N = 64"]


def test_phi_p0_summary_is_the_mean_and_standard_error_of_the_finite_values():
    """Against scipy.stats.sem (ddof = 1) of the runs' finite phi_p0, per (alpha, N, branch)."""
    from scipy import stats
    vals = [0.601, 0.623, 0.612, np.nan, 0.640]
    per_run = pd.DataFrame(dict(run_id=[f"r{i}" for i in range(5)], sweep="s", alpha=0.001,
                                N=128, seed=range(5), branch="decompression", p_tol=1e-7,
                                phi_p0=vals))
    s = fd.phi_p0_summary(per_run).iloc[0]
    finite = [v for v in vals if np.isfinite(v)]
    assert s["n"] == 4
    assert s["phi_p0_mean"] == pytest.approx(np.mean(finite), rel=1e-14)
    assert s["phi_p0_sem"] == pytest.approx(stats.sem(finite), rel=1e-12)
