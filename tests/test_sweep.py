"""Sweep files: validation messages, grid expansion, run ids (fast, in-process)."""

import json
import os
import subprocess
import sys
import textwrap
import tomllib

import pytest

from engine.spec import RunSpec, flat_paths
from workflow import cli
from workflow.sweep import (FLAT, SweepError, estimate_cost, load_sweep, parse_sweep)

GOOD = """\
name = "t"
[grid]
alpha = [0.0, 0.001]
N = [100]
seed = [1, 2]
[phi]
phi_initial = 0.3
phi_max = 0.62
phi_min = 0.5
dphi = 0.02
[relax]
mode = "fixed"
time = 10.0
[measure]
G = { method = "linear_response", every = 1 }
"""


def write(tmp_path, text, name="x.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def edit(old, new, text=GOOD):
    assert old in text, old
    return text.replace(old, new, 1)


# (id, sweep text, expected fragment of the one error line)
INVALID = [
    ("alpha-range", edit("alpha = [0.0, 0.001]", "alpha = [0.0, 0.001, 0.7]"),
     "grid.alpha[2] = 0.7: alpha must be in [0, 0.5)"),
    ("unknown-top-level", "foo = 1\n" + GOOD, "foo: unknown top-level key"),
    ("spec-field-at-top-level", "alpha = 0.1\n" + GOOD,
     "alpha: unknown top-level key; RunSpec fields go in [grid] or [defaults]"),
    ("unknown-block-key", edit("phi_max = 0.62", "phi_maxx = 0.62"),
     "phi.phi_maxx: unknown key in [phi] (did you mean 'phi_max'?)"),
    ("unknown-grid-axis", edit("seed = [1, 2]", "sede = [1, 2]"),
     "grid.sede: unknown RunSpec field (did you mean 'seed'?)"),
    ("int-as-float", edit("N = [100]", "N = [100.5]"), "grid.N[0] = 100.5: N must be an integer"),
    ("bool-as-int", edit("seed = [1, 2]", "seed = [true]"),
     "grid.seed[0] = true: seed must be an integer in [0, 9223372036854775807], not a boolean"),
    ("string-as-number", edit("time = 10.0", 'time = "10"'),
     'relax.time = "10": relax_time must be a number in (0, 1e7]'),
    ("negative-size", edit("N = [100]", "N = [-5]"),
     "grid.N[0] = -5: N must be in [2, 10000000]"),
    ("dense-start", edit("phi_initial = 0.3", "phi_initial = 0.5"),
     "phi.phi_initial = 0.5: phi_initial must be in [0.0001, 0.3] (particles are placed at "
     "random without overlaps, possible up to 0.3; compress from there)"),
    ("zero-dphi", edit("dphi = 0.02", "dphi = 0.0"), "phi.dphi = 0.0: dphi must be in (0, 0.1]"),
    ("nan", edit("time = 10.0", "time = nan"),
     "relax.time = nan: relax_time must be a finite number in (0, 1e7] (not nan or inf)"),
    ("inf", edit("dphi = 0.02", "dphi = inf"), "phi.dphi = inf: dphi must be a finite number"),
    ("literal", edit('method = "linear_response"', 'method = "fast"'),
     "measure.G.method = \"fast\": G_method must be one of 'linear_response'"),
    ("empty-axis", edit("seed = [1, 2]", "seed = []"), "grid.seed = []: empty axis"),
    ("empty-grid", GOOD.replace("alpha = [0.0, 0.001]\nN = [100]\nseed = [1, 2]\n", ""),
     "grid: empty"),
    ("no-grid", GOOD.replace("[grid]\nalpha = [0.0, 0.001]\nN = [100]\nseed = [1, 2]\n", ""),
     "grid: missing"),
    ("axis-not-list", edit("alpha = [0.0, 0.001]", "alpha = 0.001"),
     "grid.alpha = 0.001: a grid axis must be a list"),
    ("duplicate-value", edit("seed = [1, 2]", "seed = [1, 1]"),
     "grid.seed[1] = 1: repeats grid.seed[0]"),
    ("axis-also-in-block", edit("seed = [1, 2]", "seed = [1, 2]\ndphi = [0.01, 0.02]"),
     "phi.dphi = 0.02: also a grid axis (grid.dphi); set it in one place"),
    ("default-also-axis", GOOD + "[defaults]\nseed = 3\n",
     "defaults.seed: also a grid axis (grid.seed)"),
    ("default-also-block", GOOD + "[defaults]\ndphi = 0.01\n",
     "phi.dphi = 0.02: also set as defaults.dphi"),
    ("inconsistent-phi", edit("phi_max = 0.62", "phi_max = 0.2"),
     "phi.phi_max = 0.2: must be > phi.phi_initial = 0.3"),
    ("inconsistent-relax", edit("time = 10.0", "time = 10.0\ntime_max = 5.0"),
     "relax.time_max = 5.0: must be >= relax.time = 10.0"),
    ("box-too-small", edit("N = [100]", "N = [20]"), "grid.N[0] = 20: too small for a box"),
    ("impossible-p-range", GOOD.replace("alpha = [0.0, 0.001]", 'alpha = [0.001]\nprotocol = '
                                        '["phi", "pressure"]')
     + "[pressure]\np_max = 0.01\np_min = 0.02\n",
     "pressure.p_min = 0.02: must be < pressure.p_max = 0.01"),
    ("negative-p-repulsive", GOOD.replace("alpha = [0.0, 0.001]", 'alpha = [0.0]\nprotocol = '
                                          '["phi", "pressure"]')
     + "[pressure]\np_min = -0.001\n", "pressure.p_min = -0.001: negative pressure targets"),
    ("pressure-block-unused", GOOD + "[pressure]\np_max = 0.01\n",
     "pressure.p_max = 0.01: a pressure-protocol field, but no run uses the pressure protocol"),
    ("bad-branch", GOOD.replace("[measure]\n", '[measure]\nvdos = { phi = [0.6], branch = "up" }\n'),
     "measure.vdos.branch = \"up\": vdos_branch must be one of 'compression', 'decompression'"),
    ("vdos-phi-range", GOOD.replace("[measure]\n", "[measure]\nvdos = { phi = [0.6, 1.2] }\n"),
     "measure.vdos.phi[1] = 1.2: the compression branch visits phi in [0.3, 0.62] only"),
    ("block-not-table", "phi = 3\n" + GOOD.replace(
        "[phi]\nphi_initial = 0.3\nphi_max = 0.62\nphi_min = 0.5\ndphi = 0.02\n", ""),
     "phi = 3: must be a table"),
    ("no-name", GOOD.replace('name = "t"\n', ""), "name: missing"),
    ("bad-name", GOOD.replace('name = "t"', 'name = "../up"'), 'name = "../up": must be'),
    ("no-N", GOOD.replace("N = [100]\n", ""), "N: not set"),
    ("toml-syntax", GOOD.replace("seed = [1, 2]", "seed = [1, 2"), "not valid TOML"),
    ("pressure-axis-unused", edit("seed = [1, 2]", "seed = [1, 2]\np_max = [0.01, 0.02]"),
     "grid.p_max: a pressure-protocol axis, but no run uses the pressure protocol"),
    ("pressure-axis-bad-value", edit("seed = [1, 2]", 'seed = [1, 2]\nprotocol = ["phi", '
                                     '"pressure"]\np_max = [0.01, nan]'),
     "grid.p_max[1] = nan: p_max must be a finite number"),
    ("checkpoint", GOOD + "[checkpoint]\nevery_states = 0\n",
     "checkpoint.every_states = 0: every_states must be in [1, 1000000]"),
    ("checkpoint-key", GOOD + "[checkpoint]\nevery = 3\n", "checkpoint.every: unknown key"),
]


@pytest.mark.parametrize("case,text,fragment", INVALID, ids=[c[0] for c in INVALID])
def test_invalid_sweep_file(tmp_path, capsys, case, text, fragment):
    path = write(tmp_path, text)
    results = tmp_path / "results"
    for command in (["validate", str(path)], ["run", str(path), "--results", str(results)]):
        rc = cli.main(command)
        err = capsys.readouterr().err
        assert rc == 2, (case, err)
        lines = [x for x in err.splitlines() if x.strip()]
        assert len(lines) == 1, lines              # one clear message
        assert lines[0].startswith(f"{path}: "), lines[0]   # names the file
        assert fragment in lines[0], lines[0]
    assert not results.exists()                     # nothing written on rejection


def test_invalid_results_untouched(tmp_path, capsys):
    """A results directory that exists is left exactly as it was."""
    results = tmp_path / "results"
    (results / "other").mkdir(parents=True)
    (results / "other" / "keep.txt").write_text("x")
    before = sorted(str(p.relative_to(results)) for p in results.rglob("*"))
    path = write(tmp_path, edit("N = [100]", "N = [1]"))
    assert cli.main(["run", str(path), "--results", str(results)]) == 2
    assert "grid.N[0] = 1: N must be in [2, 10000000]" in capsys.readouterr().err
    assert sorted(str(p.relative_to(results)) for p in results.rglob("*")) == before


def test_console_script_exit_code(tmp_path):
    path = write(tmp_path, INVALID[0][1])
    exe = os.path.join(os.path.dirname(sys.executable), "jamsweep")
    r = subprocess.run([exe, "validate", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "grid.alpha[2] = 0.7: alpha must be in [0, 0.5)" in r.stderr
    assert r.stdout == ""


def test_several_errors_one_line_each(tmp_path):
    path = write(tmp_path, edit("N = [100]", "N = [100.5]", edit("phi_max = 0.62",
                                                                 "phi_maxx = 0.62")))
    with pytest.raises(SweepError) as e:
        load_sweep(path)
    assert len(e.value.messages) == 1   # structure first: the RunSpec is not checked yet
    assert "phi.phi_maxx" in e.value.messages[0]


def test_missing_file(tmp_path, capsys):
    assert cli.main(["validate", str(tmp_path / "nope.toml")]) == 2
    assert "no such sweep file" in capsys.readouterr().err


# --- expansion ----------------------------------------------------------------------------------

def test_grid_product_and_params(tmp_path):
    sw = load_sweep(write(tmp_path, GOOD))
    assert sw.name == "t"
    assert len(sw.runs) == 4
    assert [r.params for r in sw.runs] == [
        {"alpha": 0.0, "N": 100, "seed": 1}, {"alpha": 0.0, "N": 100, "seed": 2},
        {"alpha": 0.001, "N": 100, "seed": 1}, {"alpha": 0.001, "N": 100, "seed": 2}]
    assert sw.varying == ["alpha", "seed"]
    assert len(set(sw.run_ids)) == 4
    for r in sw.runs:
        f = r.spec.flat()
        assert f["dphi"] == 0.02 and f["relax_mode"] == "fixed" and f["relax_time"] == 10.0
        assert f["phi_max"] == 0.62 and f["G_method"] == "linear_response"
    plan = json.loads(json.dumps(sw.plan()))
    assert plan["n_runs"] == 4 and plan["runs"][0]["run_id"] == sw.run_ids[0]
    assert RunSpec.from_flat(plan["runs"][3]["spec"]).run_id == sw.run_ids[3]


def test_any_field_can_be_an_axis(tmp_path):
    text = GOOD.replace("dphi = 0.02\n", "").replace("seed = [1, 2]",
                                                     "seed = [1]\ndphi = [0.01, 0.02]\n"
                                                     "relax_mode = [\"fixed\", \"converged\"]\n"
                                                     "dt = [0.02, 0.05]").replace(
        'mode = "fixed"\n', "")
    sw = load_sweep(write(tmp_path, text))
    assert len(sw.runs) == 2 * 2 * 2 * 2
    assert set(sw.varying) == {"alpha", "dphi", "relax_mode", "dt"}


def test_mixed_protocols_share_phi_runs(tmp_path):
    text = GOOD.replace("seed = [1, 2]", 'seed = [1]\nprotocol = ["phi", "pressure"]\n'
                                         "p_max = [0.001, 0.002]\ndp = [0.0005]")
    sw = load_sweep(write(tmp_path, text))
    # per alpha: 1 phi run (the pressure axes do not apply to it) + 2 pressure runs
    assert len(sw.runs) == 2 * (1 + 2)
    phi_runs = [r for r in sw.runs if r.spec.protocol == "phi"]
    assert all("p_max" not in r.params for r in phi_runs)
    assert {r.spec.pressure.p_max for r in sw.runs if r.spec.protocol == "pressure"} == {0.001,
                                                                                          0.002}


def test_a_block_a_protocol_does_not_read_leaves_its_runs_alone(tmp_path, capsys):
    """Editing [pressure] does not touch the phi runs of a mixed sweep (their run ids stay, so
    their results are kept and shared), nor editing [phi] beyond phi_initial the pressure
    runs; each run keeps the RunSpec defaults there. A bad value in such a block is still an
    error."""
    base = GOOD.replace("seed = [1, 2]", 'seed = [1]\nprotocol = ["phi", "pressure"]') \
        + "[pressure]\np_max = 0.002\ndp = DP\n"

    def ids(text, name):
        sw = load_sweep(write(tmp_path, text, name))
        return {p: {r.run_id for r in sw.runs if r.spec.protocol == p}
                for p in ("phi", "pressure")}, sw

    a, sw = ids(base.replace("DP", "0.001"), "a.toml")
    b, _ = ids(base.replace("DP", "0.0005"), "b.toml")
    c, _ = ids(base.replace("DP", "0.001").replace("dphi = 0.02", "dphi = 0.01"), "c.toml")
    assert a["phi"] == b["phi"] and a["pressure"] != b["pressure"]
    assert a["pressure"] == c["pressure"] and a["phi"] != c["phi"]
    default = RunSpec(N=100)
    for r in sw.runs:
        if r.spec.protocol == "phi":
            assert r.spec.pressure == default.pressure
        else:
            assert r.spec.pressure.dp == 0.001 and r.spec.phi.phi_initial == 0.3
            assert r.spec.phi.dphi == default.phi.dphi and r.spec.phi.phi_max == default.phi.phi_max
    with pytest.raises(SweepError, match="dp = -1"):
        load_sweep(write(tmp_path, base.replace("DP", "-1"), "d.toml"))
    # a run is checked with the values it reads: phi_max of the grid for the phi runs, where
    # the pressure runs keep the default (0.68, below phi_min + dphi here) and read neither
    wide = GOOD.replace("seed = [1, 2]", 'seed = [1]\nprotocol = ["phi", "pressure"]\n'
                        "phi_max = [0.70, 0.72]").replace("phi_max = 0.62\n", "").replace(
        "phi_min = 0.5\ndphi = 0.02", "phi_min = 0.64\ndphi = 0.05")
    sw = load_sweep(write(tmp_path, wide, "f.toml"))
    assert len(sw.runs) == 2 * (2 + 1) and "phi_max" in sw.varying
    # an axis of one value that only the pressure runs read is shown with that value
    one = load_sweep(write(tmp_path, base.replace("DP", "0.001").replace(
        'protocol = ["phi", "pressure"]', 'protocol = ["phi", "pressure"]\nA = [20.0]'), "g.toml"))
    assert "A" not in one.varying
    assert cli.main(["validate", str(tmp_path / "g.toml")]) == 0
    assert "A = 20.0" in capsys.readouterr().out
    assert {r.spec.phi.phi_max for r in sw.runs if r.spec.protocol == "phi"} == {0.70, 0.72}
    with pytest.raises(SweepError, match="grid.dphi: a phi-protocol axis, but no run uses"):
        load_sweep(write(tmp_path, GOOD.replace("dphi = 0.02\n", "").replace(
            "seed = [1, 2]", 'seed = [1]\nprotocol = ["pressure"]\ndphi = [0.01, 0.02]'), "e.toml"))


def test_toml_tables_equivalent(tmp_path):
    a = load_sweep(write(tmp_path, GOOD, "a.toml"))
    b = load_sweep(write(tmp_path, GOOD.replace(
        'G = { method = "linear_response", every = 1 }',
        '[measure.G]\nmethod = "linear_response"\nevery = 1'), "b.toml"))
    assert a.run_ids == b.run_ids


# --- run ids ------------------------------------------------------------------------------------

def test_run_ids_stable_across_spellings_and_processes(tmp_path):
    base = load_sweep(write(tmp_path, GOOD, "a.toml")).run_ids
    # 0 and 0.0, key order, a value moved from its block to [defaults]: the same runs
    text = GOOD.replace("alpha = [0.0, 0.001]", "alpha = [0, 0.001]").replace(
        "phi_initial = 0.3\nphi_max = 0.62", "phi_max = 0.62\nphi_initial = 0.3").replace(
        "dphi = 0.02\n", "") + "[defaults]\ndphi = 0.02\n"
    assert load_sweep(write(tmp_path, text, "b.toml")).run_ids == base
    code = ("import sys; from workflow.sweep import load_sweep; "
            "print(' '.join(load_sweep(sys.argv[1]).run_ids))")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "a.toml")],
                       capture_output=True, text=True, timeout=120, check=True)
    assert r.stdout.split() == base
    assert all(len(i) == 16 and int(i, 16) >= 0 for i in base)


def _changed(name, value, spec):
    """A valid different value for one flat field (or None if none is found)."""
    path = flat_paths()[name]
    candidates = []
    if isinstance(value, bool):
        candidates = [not value]
    elif isinstance(value, int):
        candidates = [value + 1, value - 1, value * 2]
    elif isinstance(value, float):
        candidates = [value * 1.001, value * 0.999, value + 1e-4, value - 1e-4]
    elif isinstance(value, str):
        model = RunSpec
        for p in path[:-1]:
            model = model.model_fields[p].annotation
        ann = model.model_fields[path[-1]].annotation
        candidates = [c for c in getattr(ann, "__args__", ()) if c != value]
    elif isinstance(value, list):
        candidates = [value + [0.6], [0.6]]
    elif value is None:
        candidates = [1, 2, 5e-3, 1e-3, 1e-12, 1e3, 20.0, 0.01]
    for c in candidates:
        try:
            s = RunSpec.from_flat({**spec.flat(), name: c})
        except Exception:
            continue
        if s.flat()[name] != value:
            return s
    return None


def test_run_id_sensitive_to_every_field():
    spec = RunSpec.from_flat(dict(N=200, alpha=0.001, seed=3, phi_initial=0.3, phi_max=0.66,
                                  phi_min=0.5, dphi=0.01, relax_mode="converged",
                                  relax_time=50.0, relax_time_max=500.0, p_min=0.0005))
    missed = []
    for name, value in spec.flat().items():
        other = _changed(name, value, spec)
        if other is None:
            missed.append(name)
            continue
        assert other.run_id != spec.run_id, name
    assert not missed, f"no valid change found for {missed}"
    assert set(spec.flat()) == set(FLAT)


def test_estimate_cost(tmp_path):
    sw = load_sweep(write(tmp_path, GOOD))
    c = estimate_cost(sw.specs[0])
    assert c.states == 23                      # 0.30..0.62 by 0.02 (17) and back to 0.50 (6)
    assert c.atom_steps_low == c.atom_steps_high == 23 * (10.0 / 0.05) * 100
    conv = RunSpec.from_flat({**sw.specs[0].flat(), "relax_mode": "converged",
                              "relax_time_max": 100.0})
    lo, hi = estimate_cost(conv).seconds()
    assert hi == pytest.approx(10 * lo)


def test_demo_sweep_is_valid():
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sw = load_sweep(os.path.join(here, "sweeps", "demo.toml"))
    assert sw.name == "demo" and len(sw.runs) == 4
    assert set(sw.varying) == {"alpha", "seed"}
    s = sw.specs[0]
    assert s.N == 256 and s.protocol == "phi" and s.relax.mode == "converged"
    assert {sp.alpha for sp in sw.specs} == {0.0, 0.001} and {sp.seed for sp in sw.specs} == {1, 2}
    assert 0.6 in s.measure.vdos.phi and s.measure.G.method == "linear_response"


def test_parse_sweep_dict():
    data = {"name": "d", "grid": {"N": [100], "seed": [1]}, "phi": {"phi_max": 0.62}}
    sw = parse_sweep(data, "dict")
    assert len(sw.runs) == 1 and sw.specs[0].phi.phi_max == 0.62


# --- property: any out-of-range or non-finite value is rejected, naming key and field ---------------

from hypothesis import given, settings, strategies as st  # noqa: E402

from workflow.sweep import _field_at  # noqa: E402

BOUNDED = []
for _name, _path in flat_paths().items():
    _info = _field_at(_path)
    _b = {a: getattr(m, a) for m in _info.metadata for a in ("ge", "gt", "le", "lt")
          if getattr(m, a, None) is not None}
    if _b:
        BOUNDED.append((_name, _path, _b))


@st.composite
def bad_value(draw):
    name, path, b = draw(st.sampled_from(BOUNDED))
    choices = [float("nan"), float("inf"), float("-inf")]
    if "ge" in b:
        choices.append(b["ge"] - draw(st.floats(1e-6, 1e3)) * max(1.0, abs(b["ge"])))
    if "gt" in b:
        choices.append(b["gt"] - draw(st.floats(0, 1e3)) * max(1.0, abs(b["gt"])))
    if "le" in b:
        choices.append(b["le"] + draw(st.floats(1e-6, 1e3)) * max(1.0, abs(b["le"])))
    if "lt" in b:
        choices.append(b["lt"] + draw(st.floats(0, 1e3)) * max(1.0, abs(b["lt"])))
    v = draw(st.sampled_from(choices))
    ann = _field_at(path).annotation
    if ann is int and v == v and abs(v) != float("inf"):
        v = int(v) - 1 if ("ge" in b and v < b["ge"]) or ("gt" in b and v <= b["gt"]) else int(v) + 1
    return name, v


@settings(max_examples=150, deadline=None)
@given(bad_value(), st.booleans())
def test_bad_values_rejected_naming_key(bad, as_axis):
    name, value = bad
    data = {"name": "h", "grid": {"N": [200], "seed": [1]},
            "phi": {"phi_initial": 0.3, "phi_max": 0.62, "phi_min": 0.5, "dphi": 0.02}}
    path = flat_paths()[name]
    if name in data["grid"] or as_axis:
        data["grid"][name] = [value]
        for block in list(data):
            if isinstance(data[block], dict) and path[-1] in data[block] and block == path[0]:
                del data[block][path[-1]]
        key = f"grid.{name}[0]"
    else:
        data.setdefault("defaults", {})[name] = value
        for block in list(data):
            if isinstance(data[block], dict) and path[-1] in data[block] and block == path[0]:
                del data[block][path[-1]]
        key = f"defaults.{name}"
    with pytest.raises(SweepError) as e:
        parse_sweep(data, "h.toml")
    assert any(m.startswith(f"h.toml: {key} = ") and name in m for m in e.value.messages), \
        e.value.messages


@pytest.mark.parametrize("doc", ["README.md", "docs/running.md"])
def test_the_sample_sweep_files_of_the_docs_are_valid(doc, tmp_path):
    """Every TOML sweep sample in the docs loads, without warnings: a reader copies them."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / doc).read_text()
    samples = [t for t in re.findall(r"```toml\n(.*?)```", text, re.S) if "[grid]" in t]
    assert samples
    for k, sample in enumerate(samples):
        sw = load_sweep(write(tmp_path, sample, f"{k}.toml"))
        assert sw.runs and not sw.warnings(), (doc, k, sw.warnings())


def test_counts_of_cross_field_errors_say_that_each_combination_gives_its_first():
    """RunSpec's cross-field checks stop at a combination's first failure, so "in 1 of 2 grid
    combinations" undercounts an error that also holds where another came first: the message
    says so when there are several."""
    text = ('name = "p"\n[grid]\nN = [128]\nprotocol = ["pressure"]\nalpha = [0.0, 0.001]\n'
            '[pressure]\np_min = -0.01\n[measure]\nvdos = { phi = [0.6] }\n')
    with pytest.raises(SweepError) as e:
        parse_sweep(tomllib.loads(text), "p.toml", text)
    lines = [x for x in str(e.value).splitlines() if "grid combinations" in x]
    assert len(lines) == 2
    assert all("a combination reports only its first such error" in x for x in lines)


def test_cross_field_errors_are_counted_over_the_combinations_that_reached_them():
    """RunSpec checks between fields only once every field is in range (new-user review): a
    bad alpha in half the grid must not make phi_max <= phi_initial read "in 2 of 4"; the
    count is over the combinations whose fields are in range. (Checks between fields are not
    made with a bad field at some stand-in value: their bounds would be the stand-in's, a
    review found.)"""
    base = ('name = "c"\n[grid]\nalpha = {alpha}\nN = [128]\nseed = {seed}\n[phi]\n'
            'phi_initial = 0.3\nphi_max = 0.25\nphi_min = 0.2\ndphi = 0.005\n')

    def messages(alpha, seed="[1, 2]"):
        text = base.format(alpha=alpha, seed=seed)
        with pytest.raises(SweepError) as e:
            parse_sweep(tomllib.loads(text), "c.toml", text)
        return e.value.messages

    assert messages("[0.0, 0.6]") == [
        "c.toml: grid.alpha[1] = 0.6: alpha must be in [0, 0.5)",
        "c.toml: phi.phi_max = 0.25: must be > phi.phi_initial = 0.3 (in every grid "
        "combination whose fields are in range, e.g. alpha = 0.0, seed = 1)"]
    # every field in range: no count where the error holds in every combination
    assert messages("[0.0, 0.001]") == [
        "c.toml: phi.phi_max = 0.25: must be > phi.phi_initial = 0.3"]


def test_a_protocol_or_relax_block_left_out_is_warned_of(tmp_path):
    """A file without the [phi] (or, for pressure runs, [pressure]) or [relax] block that its
    runs read silently runs RunSpec's defaults, the seed's 8501-state protocol with a fixed
    T_R: valid, with one warning per block naming the defaults (new-user review)."""
    base = 'name = "w"\n[grid]\nalpha = [0.0]\nN = [128]\nseed = [1]\n'
    sw = load_sweep(write(tmp_path, base))
    lines = sw.warnings()
    assert len(lines) == 2
    assert "no [phi] block" in lines[0] and "phi_initial = 0.01" in lines[0]
    assert "dphi = 0.0001" in lines[0]
    assert "no [relax] block" in lines[1] and "relax_mode = fixed" in lines[1]
    given = base + '[phi]\nphi_initial = 0.3\n[relax]\nmode = "converged"\n'
    assert load_sweep(write(tmp_path, given)).warnings() == []
    pressure = given.replace("seed = [1]", 'seed = [1]\nprotocol = ["pressure"]')
    lines = load_sweep(write(tmp_path, pressure)).warnings()
    assert len(lines) == 1 and "no [pressure] block" in lines[0] and "p_max = 0.017" in lines[0]
