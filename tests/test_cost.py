"""The accuracy-versus-cost study (workflow/cost.py, issue 8) on a tiny configuration.

N = 64-128 and two or three settings per knob: the machinery, not the numbers of
docs/accuracy.md (those come from the full study, `jamsweep cost --out docs`).
"""

import json
import math

import numpy as np
import pytest

from workflow import cost

TINY = {
    "common": {"N": 64, "cases": [{"alpha": 0.0, "state": "far"},
                                  {"alpha": 0.001, "state": "near"}]},
    "dt": {"values": [0.1, 0.05, 0.025], "reference": 0.025, "states": 3, "relax_time": 30.0},
    "relax": {"fixed_times": [10.0, 100.0], "force_tols": [1e-6, 1e-10],
              "converged_time_max": 500.0},
    "dphi": {"values": [2e-2, 1e-2], "reference": 1e-2, "alpha": [0.0], "seeds": [1]},
    "G": {"omega": [3e-2, 1e-2], "cycles_list": [1, 2], "cycles_omega": 3e-2,
          "gamma0_osc": [1e-4], "gamma0_omega": 3e-2, "gamma0_qs": [1e-4],
          "qs_force_tol": 1e-11},
    "G_timing": {"N": [64, 128], "osc_steps": 500, "near": [], "osc_measure_seed": []},
    "N": {"values": [64, 128], "seeds": [1, 2], "dphi": 2e-2},
    "vdos": {"N": [64, 128], "bins": [10, 60]},
}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    results = tmp_path_factory.mktemp("cost-results")
    df = cost.accuracy_table(True, overrides=TINY, results=results, workers=1)
    return df, results


def _curve(df, knob, variant, case=None):
    d = df[(df.knob == knob) & (df.variant == variant)]
    if case is not None:
        d = d[d.case == case]
    return d.sort_values("rank")


def test_table_has_every_knob(study):
    df, _ = study
    assert set(df.knob) == set(cost.KNOBS)
    for knob in cost.KNOBS:
        d = df[df.knob == knob]
        assert np.isfinite(d.cpu_s.astype(float)).all() and (d.cpu_s > 0).all(), knob
        assert np.isfinite(d.error.astype(float)).any(), f"{knob}: no finite error"
    # every row names its metric and says what the shipped sweeps use (possibly nothing)
    assert (df.error_metric != "").all()
    assert "demo" in df[(df.knob == "dt") & (df.value == 0.05)].shipped.iloc[0]
    assert {"G_timing", "config", "shipped", "wall_s"} <= set(df.attrs)
    methods = {r["method"] for r in df.attrs["G_timing"]}
    assert methods == {"linear_response", "quasistatic", "oscillatory"}


def test_errors_shrink_toward_the_reference(study):
    df, _ = study
    for case in ("alpha=0, far", "alpha=0.001, near"):
        dt = _curve(df, "dt", "dt", case)
        assert dt.reference.iloc[-1] and dt.err_p.iloc[-1] == 0.0
        e = dt.error.iloc[:-1].to_numpy(float)           # dt = 0.1, 0.05
        assert np.all(np.isfinite(e)) and e[0] > e[1] > 0, (case, e)
        state = case.split(", ")[1]
        for variant in (f"fixed ({state})", f"converged ({state})",
                        f"converged, FIRE at once ({state})"):
            e = _curve(df, "relax", variant, case).error.to_numpy(float)
            assert e[0] > e[-1], (variant, e)
        tight = _curve(df, "relax", f"converged ({state})", case).iloc[-1]
        assert tight.error < 1e-6 and tight.converged == 1.0
    for case in ("alpha=0.001, far", "alpha=0.001, near"):
        om = _curve(df, "G_method", "oscillatory Omega", case).error.to_numpy(float)
        assert om[0] > om[-1], om                        # Omega 3e-2 -> 1e-2
        qs = _curve(df, "G_method", "quasistatic gamma0", case).error.iloc[0]
        assert qs < 1e-3
        lr = _curve(df, "G_method", "linear response", case).iloc[0]
        assert lr.reference and lr.error < 1e-8
    # the binning error of S need not shrink with more bins (few modes per bin): only defined
    bins = _curve(df, "vdos", "bins of S").error.to_numpy(float)
    assert bins.size == 2 and np.all(np.isfinite(bins))


def test_report_and_pareto_plot_are_written(study, tmp_path):
    df, _ = study
    md = cost.write_report(df, tmp_path, "jamsweep cost (test)")
    for name in ("accuracy.md", "accuracy.csv", "accuracy_pareto.png", "accuracy_pareto.pdf"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "accuracy_pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = md.read_text()
    for part in ("## Summary", "accuracy_pareto.png", "## Time per state of each G method",
                 "Wall time of this study", "linear_response", "quasistatic", "oscillatory"):
        assert part in text, part
    for knob in cost.KNOBS:
        assert f"| {knob} |" in text, knob
    assert not list(tmp_path.glob(".tmp-*"))


def test_a_rerun_reuses_the_task_cache(study):
    df, results = study
    again = cost.accuracy_table(True, overrides=TINY, results=results, workers=1)
    assert again.attrs["tasks_computed"] == 0 and again.attrs["tasks_reused"] > 0
    assert np.array_equal(again.error.to_numpy(float), df.error.to_numpy(float), equal_nan=True)


def test_full_estimate_counts_full_tasks_found_in_the_cache(study):
    df, results = study
    cfg = df.attrs["config"]
    tasks, _ = cost.plan_tasks(cfg)
    cache = results / cfg["name"]
    rec = {t.key: cost.load_record(cache, t.key) for ts in tasks.values() for t in ts}
    assert None not in rec.values()
    total, measured = cost.estimate_full(cfg, tasks, rec, TINY, cache)
    full, _ = cost.plan_tasks(cost.load_config(None, False, TINY))
    new = [t for ts in full.values() for t in ts if t.key not in rec]
    assert new and 0 < measured < total       # shared tasks measured, full-only ones estimated
    path = cache / "tasks" / f"{new[0].key}.json"
    path.write_text(json.dumps({"record": {"cpu": 1e6}}))
    try:
        total2, measured2 = cost.estimate_full(cfg, tasks, rec, TINY, cache)
    finally:
        path.unlink()
    assert measured2 == pytest.approx(measured + 1e6)
    assert total2 - measured2 < total - measured   # that task is no longer estimated
    assert "of which" in cost._full_estimate_text(total, measured)
    assert "measured (every task" in cost._full_estimate_text(total2, total2)


def test_shipped_configuration_is_ordered_loosest_first():
    for quick in (True, False):
        c = cost.load_config(cost.DEFAULT_CONFIG, quick)
        assert c["dt"]["values"][-1] == c["dt"]["reference"]
        assert c["dphi"]["values"][-1] == c["dphi"]["reference"]
        for knob, key, sign in (("dt", "values", -1), ("relax", "fixed_times", 1),
                                ("relax", "force_tols", -1), ("dphi", "values", -1),
                                ("G", "omega", -1), ("G", "cycles_list", 1),
                                ("N", "values", 1), ("vdos", "bins", 1)):
            v = np.asarray(c[knob][key], float)
            assert np.all(sign * np.diff(v) > 0), (quick, knob, key)
        assert c["relax"]["reference"] < min(c["relax"]["force_tols"])
    q, f = cost.load_config(None, True), cost.load_config(None, False)
    assert min(q["dphi"]["values"]) > min(f["dphi"]["values"]) == 1e-4
    assert min(f["G"]["omega"]) == 1e-4 and max(f["N"]["values"]) == 4000


def test_G_at_pressure_interpolates_the_first_crossing():
    r = {"comp_phi": [0.60, 0.62, 0.64, 0.66], "comp_p": [0.0, 1e-3, 3e-3, 5e-3],
         "comp_G": [0.0, 0.01, 0.03, math.nan]}
    assert cost.G_at_pressure(r, 2e-3) == pytest.approx(0.02)
    assert math.isnan(cost.G_at_pressure(r, 1e-2))


def test_main_rejects_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[common]\nN = 64\n")
    assert cost.main(["--config", str(bad), "--out", str(tmp_path)]) == 2
    assert "misses" in capsys.readouterr().err
    assert cost.main(["--workers", "0"]) == 2
    assert not (tmp_path / "accuracy.md").exists()


def test_finding_names_the_strain_amplitude_when_it_limits_the_dynamic_G():
    import pandas as pd

    def rows(variant, values, errors):
        return [dict(knob="G_method", variant=variant, case="alpha=0, near", value=v, rank=k,
                     error=e, reference=False) for k, (v, e) in enumerate(zip(values, errors))]
    osc = rows("oscillatory Omega", [1e-2, 1e-3, 1e-4], [0.08, 0.03, 0.027])
    qs = rows("quasistatic gamma0", [1e-3, 1e-4, 1e-5], [0.6, 0.04, 3e-7])
    df = pd.DataFrame(osc + qs)
    df.attrs.update(config={"G": {"gamma0": 1e-4}}, G_timing=[])
    found = [f for f in cost._physics_findings(df) if "strain amplitude" in f]
    assert len(found) == 1 and "0.027" in found[0] and "gamma0 = 1e-05" in found[0]
    # where the small amplitude does not help either, the finding is not made
    df2 = pd.DataFrame(osc + rows("quasistatic gamma0", [1e-3, 1e-4, 1e-5], [0.6, 0.04, 0.02]))
    df2.attrs.update(df.attrs)
    assert not [f for f in cost._physics_findings(df2) if "strain amplitude" in f]


def test_the_report_says_which_engine_computed_the_reused_tasks(study, tmp_path):
    df, results = study
    current = df.attrs["engine_sources"]
    assert df.attrs["engine_versions"] == {current: sum(df.attrs["engine_versions"].values())}
    assert "Every task was computed by this engine" in cost._engine_versions_text(
        df.attrs["engine_versions"], current)
    # a task left in the cache by another engine version is reused, and the report says so
    path = next((results / df.attrs["config"]["name"] / "tasks").glob("dt-*.json"))
    original = path.read_text()
    d = json.loads(original)
    d["record"]["engine_sources"] = "0123456789ab"
    path.write_text(json.dumps(d))
    try:
        again = cost.accuracy_table(True, overrides=TINY, results=results, workers=1)
    finally:
        path.write_text(original)
    assert again.attrs["engine_versions"]["0123456789ab"] == 1
    text = cost.write_report(again, tmp_path, "jamsweep cost (test)").read_text()
    assert "computed by this engine" in text and "0123456789ab: 1" in text and "--fresh" in text


def test_the_report_goes_under_results_unless_told_otherwise(study, tmp_path, monkeypatch):
    """``jamsweep cost`` writes its report outside the source tree by default, so that running
    it from a checkout never overwrites the repository's docs/accuracy.md; ``--out docs``
    does, and the report's command line says so (the study itself is the module's tiny one)."""
    df, _ = study
    monkeypatch.setattr(cost, "accuracy_table", lambda *a, **k: df)
    monkeypatch.chdir(tmp_path)
    assert cost.main(["--quick"]) == 0
    assert (tmp_path / "results" / "accuracy" / "accuracy.md").exists()
    assert not (tmp_path / "docs").exists()
    assert cost.main(["--quick", "--out", "docs"]) == 0
    report = (tmp_path / "docs" / "accuracy.md").read_text()
    assert "Written by `jamsweep cost --quick --out docs`" in report


def test_a_converged_mode_is_measured_against_its_own_tightest_state(study):
    """err_own: the largest relative error of p, G and Z against the same mode's tightest
    force_tol, recomputed here from the raw task records in the cache."""
    df, results = study
    cfg = df.attrs["config"]
    tasks, _ = cost.plan_tasks(cfg)
    cache = results / cfg["name"]
    raw = {}
    for t in tasks["relax"]:
        kw = t.kwargs
        if kw["mode"].startswith("converged"):
            raw[(kw["ps"]["alpha"], kw["ps"]["state"], kw["mode"], kw["force_tol"])] = \
                cost.load_record(cache, t.key)
    tight = min(cfg["relax"]["force_tols"])
    checked = 0
    for (a, s, mode, tol), r in raw.items():
        own = raw[(a, s, mode, tight)]
        want = max(abs(r[q] - own[q]) / abs(own[q]) for q in ("p", "G", "Z") if own[q] != 0)
        variant = {"converged": "converged", "converged_fire": "converged, FIRE at once"}[mode]
        row = df[(df.knob == "relax") & (df.variant == f"{variant} ({s})")
                 & (df.case == cost._case_label({"alpha": a, "state": s})) & (df.value == tol)]
        assert len(row) == 1
        assert row.err_own.iloc[0] == pytest.approx(want, rel=1e-12, abs=0.0)
        checked += 1
    assert checked == len(raw) > 0
    assert df[(df.knob == "relax") & df.variant.str.startswith("fixed")].err_own.isna().all()


def test_a_converged_mode_in_another_minimum_is_named_so_not_called_inaccurate():
    import pandas as pd

    def rows(errors, own, n_negative=0):
        return [cost._row(knob="relax", variant="converged (far)", case="alpha=0.001, far",
                          setting=f"converged force_tol = {v:g}", value=v, rank=k, error=e,
                          err_p=e / 2, err_G=e, err_Z=0.0, err_own=o, cpu_s=0.1, converged=1.0,
                          n_negative=n_negative, lambda_min=7.5e-3)
                for k, (v, e, o) in enumerate(zip([1e-6, 1e-9, 1e-12], errors, own))]
    other = pd.DataFrame(rows([0.61, 0.86, 0.86], [0.13, 4e-6, 0.0]))
    found = cost._other_minima(other)
    assert len(found) == 1 and "another minimum" in found[0]
    assert "1e-06: 0.13" in found[0] and "1e-09: 4e-06" in found[0]
    assert "no negative eigenvalue, its lowest positive one 0.0075" in found[0]
    saddle = cost._other_minima(pd.DataFrame(rows([0.61, 0.86, 0.86], [0.13, 4e-6, 0.0], 2)))
    assert "another force-free state" in saddle[0] and "2 negative eigenvalue" in saddle[0]
    same = pd.DataFrame(rows([1e-3, 1e-7, 1e-10], [1e-3, 1e-7, 0.0]))
    assert cost._other_minima(same) == []
    # still converging: the gap to the reference is what is left of its own convergence
    slow = pd.DataFrame(rows([1e-2, 1e-4, 2e-5], [1e-2, 1e-4, 0.0]))
    assert cost._elsewhere(slow) == set() and cost._other_minima(slow) == []
    # and the summary does not report "none reaches error <= 1e-3" for the former
    for df, says, not_says in ((other, "another minimum", "none reaches"),
                               (same, "cheapest with error", "another minimum")):
        df.attrs.update(config=cost.load_config(None, False), shipped={})
        relax = [r for r in cost.summary_rows(df) if r[0] == "relax"][0]
        assert says in relax[2] and not_says not in relax[2], relax[2]
    # nor is a fixed T_R called "as accurate" as a mode that ended in another minimum
    fixed = [cost._row(knob="relax", variant="fixed (far)", case="alpha=0.001, far",
                       setting=f"fixed T_R = {T:g}", value=T, rank=k, error=e, cpu_s=T / 1e3)
             for k, (T, e) in enumerate(zip([10.0, 1000.0], [0.3, 1e-8]))]
    eq = cost._equivalent_fixed(pd.concat([other, pd.DataFrame(fixed)]))
    assert len(eq) == 1 and "'converged' ends in another minimum, not compared" in eq[0]
    assert "at least as accurate" not in eq[0]
    eq = cost._equivalent_fixed(pd.concat([same, pd.DataFrame(fixed)]))
    assert len(eq) == 1 and "at least as accurate" in eq[0] and "another minimum" not in eq[0]


def test_a_fixed_relaxation_through_a_rearrangement_is_named():
    import pandas as pd

    def fixed(case, forces):
        return [cost._row(knob="relax", variant="fixed (far)", case=case, value=T, rank=k,
                          setting=f"fixed T_R = {T:g}", error=0.1, err_p=0.1, err_G=0.1,
                          err_Z=0.0, max_force=f, cpu_s=T / 1e3)
                for k, (T, f) in enumerate(zip([10.0, 100.0, 300.0, 1000.0], forces))]
    df = pd.DataFrame(fixed("alpha=0, far", [1e-4, 1e-5, 1e-6, 1e-9])
                      + fixed("alpha=0.001, far", [3e-4, 8e-4, 9.7e-4, 5e-10]))
    df.attrs.update(G_timing=[])
    text = [f for f in cost._physics_findings(df) if f.startswith("**relax / fixed (far)")]
    assert len(text) == 1 and text[0].count("rises from") == 1
    assert "at alpha=0.001, far max |F_i| rises from 0.0003 at T_R = 10 to 0.00097 at T_R = 300" \
        in text[0]
    calm = pd.DataFrame(fixed("alpha=0, far", [1e-4, 1e-5, 1e-6, 1e-9])
                        + fixed("alpha=0.001, far", [1e-4, 1e-7, 3e-14, 4e-14]))  # round-off
    calm.attrs.update(G_timing=[])
    assert not any("rises" in f for f in cost._physics_findings(calm))


def test_the_phi_step_runs_relax_as_the_shipped_phi_sweeps_do():
    """The dphi and N knobs measure the shipped relaxation: every phi-protocol run of the
    full study has the [relax] of sweeps/quick-paper.toml and sweeps/paper.toml."""
    import engine
    from workflow.sweep import load_sweep
    cfg = cost.load_config(None, False)
    tasks, _ = cost.plan_tasks(cfg)
    specs = [engine.RunSpec.from_flat(t.kwargs["spec_flat"])
             for knob in ("dphi", "N") for t in tasks[knob]]
    assert specs
    for name in ("quick-paper", "paper"):
        shipped = {s.relax for s in load_sweep(cost.DEFAULT_CONFIG.parent / f"{name}.toml").specs
                   if s.protocol == "phi"}
        assert len(shipped) == 1, name
        assert {s.relax for s in specs} == shipped, name


def test_fresh_prepares_the_packings_again(tmp_path):
    """--fresh recomputes a prepared packing, not only its task record: a packing file left in
    the cache (here a bogus one) is replaced by the packing that preparation gives."""
    import engine
    cfg = cost.load_config(None, True, TINY)
    ps = cost.packing_spec(64, 0.0, 1, "far", cfg["common"])
    path = cost._packing_path(tmp_path, ps)
    path.parent.mkdir(parents=True)
    gas = engine.random_packing(64, 0.05, 2, 0.0)
    np.savez(path, positions=gas.positions, L=gas.L, alpha=0.0)
    task = cost._prepare_task(ps)
    rec, n, _ = cost.execute([task], tmp_path, tmp_path, workers=1, fresh=False)
    assert n == 1 and cost.load_packing(tmp_path, ps).L == gas.L   # reused as it was
    rec, n, _ = cost.execute([task], tmp_path, tmp_path, workers=1, fresh=True)
    pk = cost.load_packing(tmp_path, ps)
    assert n == 1 and pk.phi == pytest.approx(cfg["common"]["phi_far"])
    assert engine.contacts(pk).rigid and rec[task.key]["cpu"] > 0
