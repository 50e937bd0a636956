"""Smoke test of the end-to-end benchmark script's whole path, window measurement to the written
estimate, on a tiny system: a crash after the windows (as once in the --G estimate) would lose a
real run's tens of minutes of measurement."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture
def bench_modules(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))
    import _common
    monkeypatch.setattr(_common, "OUT", tmp_path / "bench")  # never the repository's results/
    import protocol_end_to_end
    yield protocol_end_to_end
    sys.modules.pop("protocol_end_to_end", None)


def test_protocol_end_to_end_writes_its_estimate_with_G(bench_modules, tmp_path):
    out = tmp_path / "out.json"
    rc = bench_modules.main(["--N", "128", "--alpha", "0.001", "--states", "1", "--burn", "0",
                             "--G", "1", "--modes", "converged", "--kernel-rate", "1e6",
                             "--json", str(out)])
    assert rc in (0, None)
    d = json.loads(out.read_text())
    est = d["estimate"]["converged"]
    assert est["cpu_s"] > 0 and est["G_cpu_s"] > 0
    assert est["with_G_cpu_s"] == pytest.approx(est["cpu_s"] + est["G_cpu_s"])
    assert d["windows"]["converged"], "no window was measured"


def test_report_full_ranges_sums_each_range(bench_modules):
    """report.py's breakdown of a full run: per range the states, the wall time and the steps
    it sums are those of the states in that range only (a synthetic run with known values)."""
    import _common
    import report
    phi = [0.01, 0.10, 0.20, 0.50, 0.65, 0.66, 0.55]
    branch = ["compression"] * 5 + ["decompression"] * 2
    wall = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0]
    steps = [10, 20, 40, 80, 160, 320, 640]
    G = [0.0, None, None, 0.01, None, 0.02, None]
    run = {"phi": phi, "branch": branch, "state_wall": wall, "relax_steps": steps, "G": G}
    _common.OUT.mkdir(parents=True, exist_ok=True)
    (_common.OUT / "full.json").write_text(json.dumps({"full": {"m": run}}))
    rows = {tuple(c.strip() for c in line.split("|")[2:5]): line.split("|")
            for line in report.full_ranges("full.json").splitlines() if line.startswith("| m |")}
    gas = rows[("compression", "0.05–0.3", "2")]  # phi 0.10 and 0.20
    assert float(gas[5]) == pytest.approx((2.0 + 4.0) / 60, abs=0.005)
    assert int(gas[6]) == 60
    assert int(rows[("decompression", "0.6–0.69", "1")][6]) == 320
    total = rows[("all", "", "7")]
    assert int(total[6]) == sum(steps)
    assert float(total[5]) == pytest.approx(sum(wall) / 60, abs=0.005)


def test_bench_configuration_is_at_rest_before_its_velocities():
    """``jamsweep bench`` times MD on a packing at mechanical equilibrium: the net forces,
    summed over every pair by brute force (not the engine's list), are below the relaxation's
    tolerance; the velocities are the documented rms 1e-4 per component."""
    import engine
    from workflow import bench
    pk = bench._configuration(256, 0.66, 0.0)
    assert pk.phi == pytest.approx(0.66, rel=1e-12)
    x, L = pk.positions, pk.L
    dx = x[:, None, :] - x[None, :, :]
    dx -= L * np.rint(dx / L)
    r = np.sqrt((dx**2).sum(-1))
    np.fill_diagonal(r, 2.0)
    f = np.where(r < 1.0, engine.pair_force(np.minimum(r, 1.0), pk.alpha), 0.0)
    net = ((f / r)[:, :, None] * dx).sum(1)
    assert np.abs(net).max() > 0  # a compressed packing: the check has forces to sum
    assert np.sqrt((net**2).sum(1)).max() < bench.CONFIG_FORCE_TOL
    assert pk.velocities.std() == pytest.approx(1e-4, rel=0.1)


@pytest.mark.parametrize("alpha", [0.0, 0.001])
def test_bench_configuration_is_stable_under_its_velocities(alpha):
    """The bench's velocities do not set off a rearrangement: over the bench's steps their
    kinetic energy decays instead of growing (``workflow.bench.CONFIG_PROBE_STEPS``)."""
    from engine.simulation import Simulation
    from workflow import bench
    pk = bench._configuration(256, 0.66, alpha)
    sim = Simulation(pk, eta=1.0, dt=0.05)
    sim.advance(bench.CONFIG_PROBE_STEPS)
    assert np.sum(sim.v**2) < 0.1 * np.sum(pk.velocities**2)


def test_bench_configuration_relaxes_again_after_an_avalanche(monkeypatch):
    """When the velocities' probe ends with more kinetic energy than it started with (here
    faked: the probe's velocities multiplied by 10), the packing is relaxed again from there
    and probed again; the velocities handed out are the bench's."""
    from engine.simulation import Simulation
    from workflow import bench
    advance, probes = Simulation.advance, []

    def faked(self, nsteps, **kw):
        out = advance(self, nsteps, **kw)
        if not kw:  # the probe (``relax`` passes its tolerances)
            probes.append(nsteps)
            if len(probes) == 1:
                self.v *= 10.0
        return out
    monkeypatch.setattr(Simulation, "advance", faked)
    pk, r, attempts = bench.relaxed_configuration(256, 0.66, 0.0, 1, bench.CONFIG_TIME_MAX)
    assert attempts == 2 and probes == [bench.CONFIG_PROBE_STEPS] * 2 and r.converged
    v = bench.CONFIG_V_RMS * np.random.default_rng(1).standard_normal((256, 3))
    assert np.array_equal(pk.velocities, v)


def test_bench_configuration_not_at_rest_is_an_error(monkeypatch):
    """A configuration that FIRE did not bring to rest within its time is refused, not timed."""
    from workflow import bench
    monkeypatch.setattr(bench, "CONFIG_TIME_MAX", 501.0)
    with pytest.raises(RuntimeError, match="not at rest"):
        bench._configuration(256, 0.66, 0.0)


def test_report_full_same_tells_bitwise_equal_runs_apart(bench_modules):
    """report.py's bit-for-bit comparison of two full runs (the docs quote it): equal where p,
    Z and G (with G's unmeasured states as NaN) are identical, not equal where one G differs
    in its last bit."""
    import _common
    import report
    run = {"states": 3, "p": [0.0, 1e-3, 2e-3], "Z": [0.0, 6.1, 6.4], "G": [0.0, None, 0.05],
           "relax_steps": [10, 20, 30]}
    other = dict(run, G=[0.0, None, float(np.nextafter(0.05, 1.0))])
    _common.OUT.mkdir(parents=True, exist_ok=True)
    for name, r in (("a.json", run), ("b.json", dict(run)), ("c.json", other)):
        (_common.OUT / name).write_text(json.dumps({"full": {"m": r}}))
    assert report.full_same("a.json", "b.json").splitlines()[-1].endswith("| 60 / 60 | yes |")
    assert report.full_same("a.json", "c.json").splitlines()[-1].endswith("| no |")


def test_report_series_counts_the_runs_past_the_target(bench_modules):
    """report.py's series table (the docs quote its counts): runs in time order, a bench's best
    repeat compared with the target, the comparisons counted apart from the bench runs."""
    import _common
    import report
    _common.OUT.mkdir(parents=True, exist_ok=True)

    def bench(k, when, a0, a1):
        results = [{"alpha": a, "N": 4000, "phi": 0.66, "atom_steps_per_s": max(r),
                    "all_atom_steps_per_s": r} for a, r in ((0.0, a0), (0.001, a1))]
        (_common.OUT / f"bench_t_{k}.json").write_text(json.dumps(
            {"machine": {"date": when, "git_commit": "abc"}, "results": results}))

    bench(1, "2026-12-20 23:50 UTC", [29e6, 31e6], [30e6, 20e6])  # 30 M exactly passes
    bench(2, "2026-12-21 00:05 UTC", [25e6, 26e6], [29.9e6, 10e6])
    bench(3, "2026-12-20 23:40 UTC", [35e6], [33e6])
    timing = [{"timing": {"alpha": 0.0, "engine": {"atom_steps_per_s": 28e6},
                          "gran/hooke": {"atom_steps_per_s": 5e6}}},
              {"timing": {"alpha": 0.001, "engine": {"atom_steps_per_s": 31e6}}}]
    (_common.OUT / "lammps_compare_1core_t_1.json").write_text(json.dumps(
        {"machine": {"date": "2026-12-20 23:55:00 UTC", "git_commit": "abc"}, "kernel": timing}))
    text = report.series("t")
    rows = [line for line in text.splitlines() if line.startswith("| ") and "(UTC)" not in line]
    assert [r.split("|")[1].strip() for r in rows] == ["23:40", "23:50", "23:55", "00:05"]
    assert "5.00 M" in rows[2] and "**31.00 M**" in rows[2] and "**" not in rows[3]
    assert "- α = 0.001, `jamsweep bench`: 2 of 3 runs at least 30 M (29.90–33.00 M)." in text
    assert "- α = 0.0, `jamsweep bench`: 2 of 3 runs" in text
    assert "- α = 0.0, `lammps_compare.py`: 0 of 1 runs" in text


def test_report_vm_levels_splits_the_rounds_by_the_engines_level(bench_modules):
    """report.py's vm_levels table: the rounds split at the median of the engine's time, each
    job's median per half and their ratio, and the ratio of its medians in the rounds where
    the engine ran below 30 M and in the others (synthetic rounds with known times: the engine
    at three levels, one job that follows it and one that does not)."""
    import _common
    import report
    _common.OUT.mkdir(parents=True, exist_ok=True)
    (_common.OUT / "vm_levels_t.json").write_text(json.dumps({
        "machine": {"date": "2026-12-21 01:00 UTC", "git_commit": "abc"}, "rounds": 6,
        "cpu_s": {"md_N4000": [0.25, 0.40, 0.28, 0.25, 0.40, 0.28],
                  "gather": [0.08, 0.10, 0.09, 0.08, 0.10, 0.09], "fma": [0.05] * 6},
        "atom_steps": {"md_N4000": 8_000_000}}))
    text = report.vm_levels("vm_levels_t.json")
    assert "in 4 rounds `md_N4000` ran below 30 M atom-steps/s" in text
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in text.splitlines() if line.startswith("| `")}
    # halves at the median time 0.28: fast (0.25, 0.25, 0.28, 0.28), slow (0.40, 0.40);
    # below 30 M: the 0.28 and 0.40 rounds
    assert rows["`md_N4000`"][:4] == ["30.2 M atom-steps/s", "20.0 M atom-steps/s", "1.51",
                                      "1.36"]
    assert rows["`gather`"][:4] == ["85.0 ms", "100 ms", "1.18", "1.19"]
    assert rows["`gather`"][4] == "80.0–100 ms"
    assert (report._ms(1.77), report._ms(0.0088)) == ("1770", "8.80")  # (no exponent)
    assert rows["`fma`"][2:4] == ["1.00", "1.00"] and rows["`fma`"][5] == "n/a"


def test_vm_levels_runs_and_reports(bench_modules, tmp_path):
    """benchmarks/vm_levels.py end to end on a tiny system, each job's work halved: every job
    timed every round, and report.py's table has a row per job."""
    import report
    import vm_levels
    out = tmp_path / "bench" / "vm_levels_small.json"
    assert vm_levels.main(["--rounds", "3", "--N", "128", "--scale", "0.5", "--json",
                           str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["scale"] == 0.5
    assert d["atom_steps"]["md_N128"] == 128 * round(0.5 * (vm_levels.ATOM_STEPS // 128))
    assert d["reference"] == "md_N128" and set(d["cpu_s"]) == {
        "md_N128", "gather", "fma", "chain_far", "chain_near"}
    assert all(len(v) == 3 and min(v) > 0 for v in d["cpu_s"].values())
    text = report.vm_levels("vm_levels_small.json")
    assert sum(line.startswith("| `") for line in text.splitlines()) == 5


def test_vm_levels_chains_do_the_same_work_in_two_orders(bench_modules):
    """chain_far and chain_near compute the same sums (one chain after another, or four
    interleaved), and both equal a plain Python loop of the links."""
    import vm_levels
    rng = np.random.default_rng(5)
    x, idx = rng.random(64), rng.integers(0, 64, 64)
    far, near = np.zeros(64), np.zeros(64)
    vm_levels.chain_far(x, idx, far, 2)
    vm_levels.chain_near(x, idx, near, 2)
    want = np.zeros(64)
    for _ in range(2):
        for j in idx:
            y = x[j]
            for _k in range(vm_levels.CHAIN_DEPTH):
                y = 1.0 / np.sqrt(y * 0.5 + 1.0) + 0.5
            want[j] += y
    np.testing.assert_allclose(far, want, rtol=1e-14)
    np.testing.assert_array_equal(near, far)


def test_relax_modes_summary_marks_the_shifts_a_paired_t_test_rejects(bench_modules):
    """relax_modes.summarise's paired shift and its 95 % interval against scipy's paired t-test
    (an independent route): a shift is outside the interval exactly where ttest_rel's p < 0.05;
    and report.py renders the 2026-12-15 fire_first.json layout (other variant names, four
    quantities) from its raw runs too."""
    from scipy.stats import ttest_rel
    import _common
    import relax_modes
    import report
    rng = np.random.default_rng(3)
    base = rng.normal(0.6, 0.01, 5)
    runs = [{"converged": {"phi_p0_compression": b, "loop_G": 1.0 + k, "cpu_s": 10.0},
             "fixed100": {"phi_p0_compression": b + 0.004 + rng.normal(0, 0.001),
                          "loop_G": 1.0 + k + rng.normal(0, 0.5), "cpu_s": 5.0}}
            for k, b in enumerate(base)]
    s = relax_modes.summarise(runs)
    assert set(s) == {"phi_p0_compression", "loop_G", "cpu_s"}  # (only the shared quantities)
    for q in ("phi_p0_compression", "loop_G"):
        a = np.array([r["converged"][q] for r in runs])
        b = np.array([r["fixed100"][q] for r in runs])
        row = s[q]["fixed100"]
        assert row["shift"] == pytest.approx((b - a).mean())
        assert row["mean"] == pytest.approx(b.mean()) and row["sd"] == pytest.approx(b.std(ddof=1))
        assert (abs(row["shift"]) > row["shift_ci95"]) == (ttest_rel(b, a).pvalue < 0.05)
    assert abs(s["phi_p0_compression"]["fixed100"]["shift"]) > \
        s["phi_p0_compression"]["fixed100"]["shift_ci95"]  # (the planted shift is found)
    # a seed without a value (a run that never jammed has phi_p0 NaN) is left out, and counted
    runs[1]["fixed100"]["phi_p0_compression"] = float("nan")
    row = relax_modes.summarise(runs)["phi_p0_compression"]
    keep = [0, 2, 3, 4]
    a = np.array([runs[k]["converged"]["phi_p0_compression"] for k in keep])
    b = np.array([runs[k]["fixed100"]["phi_p0_compression"] for k in keep])
    assert row["fixed100"]["n"] == 4 and row["converged"]["n"] == 5
    assert row["fixed100"]["mean"] == pytest.approx(b.mean())
    assert row["fixed100"]["shift"] == pytest.approx((b - a).mean())
    assert (abs(row["fixed100"]["shift"]) > row["fixed100"]["shift_ci95"]) == \
        (ttest_rel(b, a).pvalue < 0.05)
    old = [{"damped_first": r["converged"], "fire_first": r["fixed100"]} for r in runs]
    _common.OUT.mkdir(parents=True, exist_ok=True)
    (_common.OUT / "old.json").write_text(json.dumps(
        {"N": 256, "alpha": {"0.001": {"runs": old}}, "provenance": {}, "machine": {}}))
    lines = report.relax_modes("old.json").splitlines()
    row = next(x for x in lines if "| phi_p0_compression |" in x)
    assert "`damped_first`" in lines[2] and "**+0.00" in row
    # the seeds behind the means: seed 2's planted NaN, seed 1's values as stored
    seeds = report.relax_modes_seeds("old.json", ("phi_p0_compression",)).splitlines()
    assert seeds[-4].endswith("| nan |") and seeds[-4].startswith("| 0.001 | 2 |")
    assert seeds[-5] == (f"| 0.001 | 1 | {old[0]['damped_first']['phi_p0_compression']:.4g} | "
                         f"{old[0]['fire_first']['phi_p0_compression']:.4g} |")


def test_tr_switch_steps_the_states_as_engine_run_does(bench_modules, monkeypatch):
    """tr_switch.compress against engine.run in the fixed mode (small N, short T_R): with
    phi_s above the end it is the fixed T_SHORT run, with phi_s at the start the fixed T_LONG
    run, bit for bit in phi_p=0 and in p and Z at PHI_AT; a switch in between gives neither."""
    import engine
    import tr_switch
    from workflow.analysis.hysteresis import phi_p0
    monkeypatch.setattr(tr_switch, "T_SHORT", 2.0)
    N, seed = 64, 2

    def reference(T):
        ds = engine.run(engine.RunSpec.model_validate({
            "N": N, "seed": seed, "relax": {"mode": "fixed", "time": T},
            "phi": {"phi_initial": 0.30, "phi_max": 0.68, "phi_min": 0.67, "dphi": 1e-3}}))
        comp = ds.where(ds.branch == "compression", drop=True)
        k = int(np.argmin(np.abs(comp.phi.values - tr_switch.PHI_AT)))
        return (phi_p0(ds, "compression"), float(comp.p.values[k]), float(comp.Z.values[k]))

    got = {s: tr_switch.compress(N, 0.0, seed, s, 20.0) for s in (0.30, 0.62, 0.67)}
    keys = ("phi_p0_compression", "p_0.66", "Z_0.66")
    for s, T in ((0.67, 2.0), (0.30, 20.0)):
        want = reference(T)
        assert np.isfinite(want[0]) and tuple(got[s][q] for q in keys) == want
    assert got[0.62]["p_0.66"] not in (got[0.30]["p_0.66"], got[0.67]["p_0.66"])


def test_target_alternates_the_codes_and_reports_each_rounds_own_ratio(bench_modules,
                                                                     monkeypatch):
    """target.py: the engine at alpha = 1e-3 and LAMMPS at alpha = 0, the first code of a round
    alternating; report.target_table takes the median of the rounds' own ratios (synthetic
    rounds whose ratio of medians, 6.4, would pass the target where the median ratio, 5.0,
    does not), each clock's own times, and counts the rounds past 30 M and a ratio of 6."""
    import _common
    import target
    monkeypatch.setattr(_common, "bench_configuration", lambda n, phi, alpha: ("pk", alpha))
    calls, walls = [], {"engine": [0.25, 0.4, 0.2], "gran/hooke": [1.6, 2.0, 1.0]}

    def timer(code):
        def time_code(pk, steps, variant=None, breakdown=True):
            if steps == 10:  # the engine's compile call
                return None, {}
            assert pk == ("pk", 0.001 if code == "engine" else 0.0) and steps == 2000
            assert code == "engine" or not breakdown  # (no untimed LAMMPS breakdown run)
            calls.append(code)
            w = walls[code][len([c for c in calls if c == code]) - 1]
            return (w, 2 * w), {"steps": steps, "skipped": 0}
        return time_code

    rounds, atom_steps = target.measure(3, 2000, 4000, timer("engine"), timer("gran/hooke"))
    for info, words in (({"steps": 2000, "skipped": 5}, "skipped 5"),  # skipped steps
                        ({"steps": 1999, "skipped": 0}, "1999 of 2000")):  # stopped short
        with pytest.raises(RuntimeError, match=words):
            target.measure(1, 2000, 4000, lambda pk, n, info=info: (
                (1.0, 1.0), info if n == 2000 else {}), timer("gran/hooke"))
    assert calls == ["engine", "gran/hooke", "gran/hooke", "engine", "engine", "gran/hooke"]
    assert atom_steps == 8_000_000 and [r["first"] for r in rounds] == [
        "engine", "gran/hooke", "engine"]
    d = {"machine": {"date": "2026-12-21 22:00 UTC"}, "provenance": {"git_commit": "abc"},
         "N": 4000, "phi": 0.66, "alpha": 0.001, "reference": "gran/hooke",
         "atom_steps": atom_steps, "target": 30e6, "target_ratio": 6.0, "rounds": rounds}
    text = target.report.target_table(["t.json"], [d])
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in text.splitlines() if line.startswith(("| wall", "| cpu"))}
    assert rows["wall"][0] == "**32.00 M** (20.00 M–40.00 M)"
    assert rows["wall"][1] == "5.00 M (4.00 M–8.00 M)"
    assert rows["wall"][2] == "5.00 (5.00–6.40)"  # not bold: the median ratio is below 6
    assert rows["wall"][3] == "0.92"  # by hand: rates (32, 20, 40) M against (5, 4, 8) M
    assert rows["wall"][4:] == ["2 of 3", "1 of 3"]
    assert rows["cpu"][0] == "16.00 M (10.00 M–20.00 M)" and rows["cpu"][4] == "0 of 3"
    # the one round below 30 M (20 M against LAMMPS's 4 M) set apart from the other two
    assert ("below 30 M (wall): 1 of 3. LAMMPS in them: 4.00 M (4.00 M–4.00 M), against "
            "6.50 M (5.00 M–8.00 M) in the others; their ratios 5.00 (5.00–5.00).") in text
    # pooled files: the rounds of both; files of different cases are refused
    pooled = target.report.target_table(["t.json", "u.json"], [d, d])
    assert "6 rounds" in pooled and "4 of 6" in pooled
    with pytest.raises(ValueError, match="alpha"):
        target.report.target_table(["t.json", "u.json"], [d, {**d, "alpha": 0.0}])


def test_target_engine_repeats_give_the_engine_a_window_as_long_as_lammps(bench_modules,
                                                                           monkeypatch):
    """target.py --engine-repeats K: each round times the engine's steps K times over and sums
    them, and report.target_table divides K times the atom-steps by that sum; files of
    different K are not pooled."""
    import _common
    import target
    monkeypatch.setattr(_common, "bench_configuration", lambda n, phi, alpha: ("pk", alpha))
    timed = []

    def time_engine(pk, steps):
        if steps == 10:  # the compile call
            return None, {}
        timed.append(steps)
        return (0.1, 0.2), {"steps": steps, "skipped": 0}

    rounds, atom_steps = target.measure(
        2, 2000, 4000, time_engine, lambda pk, steps, variant, breakdown: ((1.5, 1.5), {}),
        engine_repeats=7)
    assert timed == [2000] * 14 and atom_steps == 8_000_000
    assert all(r["engine"]["wall"] == pytest.approx(0.7) and r["engine"]["cpu"] ==
               pytest.approx(1.4) for r in rounds)
    d = {"machine": {"date": "2026-12-22 02:00 UTC"}, "provenance": {"git_commit": "abc"},
         "N": 4000, "phi": 0.66, "alpha": 0.001, "reference": "gran/hooke",
         "atom_steps": atom_steps, "engine_repeats": 7, "target": 30e6, "target_ratio": 6.0,
         "rounds": rounds}
    text = target.report.target_table(["t.json"], [d])
    wall = next(line for line in text.splitlines() if line.startswith("| wall"))
    # 7 x 8e6 atom-steps in 0.7 s: 80 M; LAMMPS 8e6 in 1.5 s: 5.33 M; the ratio 15
    assert "**80.00 M** (80.00 M–80.00 M)" in wall and "**15.00**" in wall and "n/a" in wall
    assert "7 times over" in text
    with pytest.raises(ValueError, match="engine_repeats"):
        target.report.target_table(["t.json", "u.json"], [d, {**d, "engine_repeats": 1}])
