"""Bad input: every invalid RunSpec is rejected on construction with a ValueError whose message
names the offending field (nested path such as ``phi.dphi`` or its flat name ``dphi``).

A hypothesis property test draws one leaf field and an invalid value for it (NaN, +-inf,
negative or zero sizes, out-of-range numbers, wrong types, bad literals, unknown keys) and checks
both entry points, ``RunSpec(**nested)`` and ``RunSpec.from_flat(flat)``, and, for a number out of
range, that the message gives the bound it violates (the table's bounds); an explicit table adds
the cross-field cases (impossible phi / p ranges, dt beyond the stability bound, inconsistent
branches).
"""

import math
import re

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

import engine
from engine import protocols
from engine.spec import flat_paths

NAN, INF = math.nan, math.inf

# leaf path -> (kind, lower, lower_open, upper, upper_open, optional)
FLOAT, INT, LIT, LIST, BOOL = "float", "int", "literal", "list", "bool"
FIELDS = {
    ("N",): (INT, 2, False, 10_000_000, False, False),
    ("alpha",): (FLOAT, 0.0, False, 0.5, True, False),
    ("seed",): (INT, 0, False, 2**63 - 1, False, False),
    ("protocol",): (LIT, ("phi", "pressure")),
    ("phi", "phi_initial"): (FLOAT, 1e-4, False, 0.30, False, False),
    ("phi", "phi_max"): (FLOAT, 0.0, True, 0.9, True, False),
    ("phi", "phi_min"): (FLOAT, 1e-4, False, 0.9, True, False),
    ("phi", "dphi"): (FLOAT, 0.0, True, 0.1, False, False),
    ("phi", "stop_after_unjammed"): (INT, 1, False, 10**9, False, True),
    ("pressure", "p_max"): (FLOAT, 0.0, True, 1.0, False, False),
    ("pressure", "dp"): (FLOAT, 0.0, True, 0.1, False, False),
    ("pressure", "p_min"): (FLOAT, -1.0, False, 1.0, False, True),
    ("pressure", "A"): (FLOAT, 0.0, True, 1e6, False, False),
    ("pressure", "pressure_tol"): (FLOAT, 0.0, True, None, False, False),
    ("relax", "mode"): (LIT, ("fixed", "converged")),
    ("relax", "time"): (FLOAT, 0.0, True, 1e7, False, False),
    ("relax", "time_max"): (FLOAT, 0.0, True, 1e8, False, True),
    ("relax", "force_tol"): (FLOAT, 0.0, True, 1.0, True, False),
    ("relax", "ke_tol"): (FLOAT, 0.0, True, 1.0, True, True),
    ("relax", "fire_first"): (BOOL,),
    ("measure", "G", "method"): (LIT, ("linear_response", "oscillatory", "quasistatic", "none")),
    ("measure", "G", "every"): (INT, 1, False, 10**9, False, False),
    ("measure", "G", "gamma0"): (FLOAT, 0.0, True, 0.1, False, False),
    ("measure", "G", "omega"): (FLOAT, 0.0, True, 10.0, False, False),
    ("measure", "G", "cycles"): (INT, 1, False, 1000, False, False),
    ("measure", "vdos", "phi"): (LIST,),
    ("measure", "vdos", "branch"): (LIT, ("compression", "decompression", "both")),
    ("measure", "vdos", "bins"): (INT, 4, False, 10000, False, False),
    ("measure", "gr", "phi"): (LIST,),
    ("measure", "gr", "branch"): (LIT, ("compression", "decompression", "both")),
    ("measure", "gr", "bins"): (INT, 4, False, 100000, False, False),
    ("measure", "gr", "r_max"): (FLOAT, 0.0, True, None, False, False),
    ("measure", "snapshot", "phi"): (LIST,),
    ("measure", "snapshot", "branch"): (LIT, ("compression", "decompression", "both")),
    ("engine", "dt"): (FLOAT, 0.0, True, None, False, False),
    ("engine", "eta"): (FLOAT, 0.0, False, 100.0, False, False),
    ("engine", "skin"): (FLOAT, 0.0, True, 1.0, False, False),
    ("p_tol",): (FLOAT, 0.0, True, None, False, False),
}

FLAT = {path: name for name, path in flat_paths().items()}


def test_catalogue_covers_every_runspec_leaf():
    assert set(FIELDS) == set(FLAT)


def names_for(path):
    """Acceptable mentions of a field: its dotted path, its flat name, its leaf name."""
    return {".".join(path), FLAT[path], path[-1]}


def mentions(msg, names):
    return any(re.search(r"(?<![A-Za-z0-9_])" + re.escape(n) + r"(?![A-Za-z0-9_])", msg)
               for n in names)


def nested(path, value, base=None):
    d = dict(base or {"N": 200})
    cur = d
    for k in path[:-1]:
        cur[k] = dict(cur.get(k, {}))
        cur = cur[k]
    cur[path[-1]] = value
    return d


WRONG_TYPES = st.sampled_from(["abc", "0.1", [0.1], {"x": 1}, (1, 2), b"1", object()])


@st.composite
def invalid_value(draw, path):
    spec = FIELDS[path]
    kind = spec[0]
    if kind == LIT:
        good = spec[1]
        return draw(st.one_of(st.text(max_size=12).filter(lambda s: s not in good),
                              st.integers(), st.none(), st.just(True), WRONG_TYPES))
    if kind == BOOL:  # strict: only True and False
        return draw(st.one_of(st.integers(), st.floats(), st.none(), WRONG_TYPES))
    if kind == LIST:
        bad_item = st.one_of(st.just(NAN), st.just(INF), st.just(-INF),
                             st.floats(max_value=0.0), st.floats(min_value=0.9, allow_infinity=False,
                                                                 allow_nan=False),
                             st.text(max_size=3), st.none())
        return draw(st.one_of(
            st.lists(st.floats(0.05, 0.85), max_size=3).flatmap(
                lambda ok: bad_item.map(lambda b: ok + [b])),
            st.floats(0.1, 0.8), st.text(min_size=1, max_size=5)))
    _, lo, lo_open, hi, hi_open, optional = spec
    options = [WRONG_TYPES, st.just(True), st.just(False)]
    if not optional:
        options.append(st.none())
    if kind == FLOAT:
        options += [st.just(NAN), st.just(INF), st.just(-INF)]
        if lo is not None:
            options.append(st.floats(max_value=lo, exclude_max=not lo_open, allow_nan=False,
                                     allow_infinity=False, width=64).filter(lambda v: v < lo or lo_open and v == lo))
        if hi is not None:
            options.append(st.floats(min_value=hi, exclude_min=not hi_open, allow_nan=False,
                                     allow_infinity=False).filter(lambda v: v > hi or hi_open and v == hi))
    else:
        options += [st.floats(allow_nan=True, allow_infinity=True).filter(lambda v: v != int(v) if math.isfinite(v) else True),
                    st.just(3.0)]  # strict: 3.0 is not an int
        options.append(st.integers(max_value=lo - 1))
        if hi is not None:
            options.append(st.integers(min_value=hi + 1))
    return draw(st.one_of(options))


@st.composite
def bad_spec(draw):
    path = draw(st.sampled_from(sorted(FIELDS)))
    return path, draw(invalid_value(path))


@settings(max_examples=300, deadline=None)
@given(case=bad_spec(), flat=st.booleans())
def test_invalid_field_rejected_naming_the_field(case, flat):
    path, value = case
    with pytest.raises(ValueError) as err:
        if flat:
            engine.RunSpec.from_flat({"N": 200, FLAT[path]: value} if path != ("N",)
                                     else {"N": value})
        else:
            engine.RunSpec(**nested(path, value))
    msg = str(err.value)
    assert mentions(msg, names_for(path)), (path, value, msg)
    kind = FIELDS[path][0]
    if (isinstance(value, float) and math.isfinite(value) and kind == FLOAT
            or isinstance(value, int) and not isinstance(value, bool) and kind == INT):
        assert_gives_bound(path, value, msg)


def assert_gives_bound(path, value, msg):
    """An out-of-range number's message gives the bound (of the table) it violates."""
    _, lo, lo_open, hi, _, _ = FIELDS[path]
    bound = lo if lo is not None and (value < lo or lo_open and value == lo) else hi
    m = re.search(r"(?:greater|less) than (?:or equal to )?(-?[0-9.]+(?:e[-+]?[0-9]+)?)", msg)
    got = m and (int if re.fullmatch(r"-?[0-9]+", m.group(1)) else float)(m.group(1))
    assert got == bound, (path, value, msg)


def just_outside(path):
    """For each finite bound of a numeric field, the nearest value it rejects."""
    kind, lo, lo_open, hi, hi_open, _ = FIELDS[path]
    out = []
    for bound, is_open, side in ((lo, lo_open, -1), (hi, hi_open, +1)):
        if bound is None:
            continue
        if is_open:
            out.append(float(bound) if kind == FLOAT else bound)
        else:
            out.append(math.nextafter(bound, side * INF) if kind == FLOAT else bound + side)
    return out


@pytest.mark.parametrize("path, value", [
    (path, v) for path in sorted(FIELDS) if FIELDS[path][0] in (FLOAT, INT)
    for v in just_outside(path)], ids=str)
def test_each_bound_rejects_the_nearest_value_beyond_it(path, value):
    """Deterministic companion of the property test: every table bound, at the value just
    beyond it, is rejected with a message that names the field and gives that bound (so the
    table and the spec cannot drift apart unnoticed)."""
    with pytest.raises(ValueError) as err:
        engine.RunSpec(**nested(path, value))
    msg = str(err.value)
    assert mentions(msg, names_for(path)), (path, value, msg)
    assert_gives_bound(path, value, msg)


@settings(max_examples=60, deadline=None)
@given(key=st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12),
       block=st.sampled_from([(), ("phi",), ("pressure",), ("relax",), ("measure",),
                              ("measure", "G"), ("measure", "vdos"), ("engine",)]),
       flat=st.booleans())
@example(key="seed", block=("phi",), flat=True)  # a known flat name drawn with a block
def test_unknown_keys_rejected_naming_the_key(key, block, flat):
    known = {p[len(block)] for p in FIELDS if p[:len(block)] == block and len(p) > len(block)}
    if flat:
        if key in FLAT.values():
            return  # a known flat name: the flat form has no blocks
    elif key in known or (not block and key in FLAT.values()) or key in (
            "phi", "pressure", "relax", "measure", "engine"):
        return
    with pytest.raises(ValueError) as err:
        if flat:
            engine.RunSpec.from_flat({"N": 200, key: 1})
        else:
            engine.RunSpec(**nested(block + (key,), 1))
    assert key in str(err.value)


@settings(max_examples=40, deadline=None)
@given(block=st.sampled_from(["phi", "pressure", "relax", "measure", "engine"]),
       value=st.one_of(st.integers(), st.text(max_size=4), st.none(), st.lists(st.integers(), max_size=2)))
def test_wrong_type_for_a_whole_block(block, value):
    with pytest.raises(ValueError) as err:
        engine.RunSpec(N=200, **{block: value})
    assert mentions(str(err.value), {block})


# --- explicit cases, including cross-field consistency ---------------------------------------

CASES = [
    # (nested kwargs, names one of which the message must contain)
    (dict(N=2), {"N"}),
    (dict(N=0), {"N"}),
    (dict(N=-5), {"N"}),
    (dict(N=200.0), {"N"}),
    (dict(N="200"), {"N"}),
    (dict(N=200, alpha=NAN), {"alpha"}),
    (dict(N=200, alpha=-1e-9), {"alpha"}),
    (dict(N=200, alpha=0.5), {"alpha"}),
    (dict(N=200, seed=-1), {"seed"}),
    (dict(N=200, protocol="volume"), {"protocol"}),
    (dict(N=200, phi=dict(phi_initial=0.0)), {"phi.phi_initial", "phi_initial"}),
    (dict(N=200, phi=dict(phi_initial=0.35)), {"phi.phi_initial"}),
    (dict(N=200, phi=dict(phi_max=INF)), {"phi.phi_max"}),
    (dict(N=200, phi=dict(dphi=0.0)), {"phi.dphi"}),
    (dict(N=200, phi=dict(dphi=-1e-4)), {"phi.dphi"}),
    # impossible phi ranges
    (dict(N=200, phi=dict(phi_initial=0.3, phi_max=0.2)), {"phi.phi_max", "phi_max"}),
    (dict(N=200, phi=dict(phi_initial=0.3, phi_max=0.3)), {"phi.phi_max"}),
    (dict(N=200, phi=dict(phi_min=0.68, phi_max=0.68)), {"phi.phi_min"}),
    (dict(N=200, phi=dict(phi_min=0.7, phi_max=0.6)), {"phi.phi_min"}),
    (dict(N=200, phi=dict(phi_initial=0.3, phi_max=0.35, phi_min=0.3, dphi=0.08)), {"phi.dphi"}),
    (dict(N=200, phi=dict(stop_after_unjammed=0)), {"phi.stop_after_unjammed"}),
    # impossible p ranges
    (dict(N=200, protocol="pressure", pressure=dict(p_max=0.0)), {"pressure.p_max"}),
    (dict(N=200, protocol="pressure", pressure=dict(p_max=1e-5, dp=1e-5)), {"pressure.p_min"}),
    (dict(N=200, protocol="pressure", pressure=dict(p_max=0.01, p_min=0.02)), {"pressure.p_min"}),
    (dict(N=200, protocol="pressure", pressure=dict(p_min=-0.01)), {"pressure.p_min"}),
    (dict(N=200, protocol="pressure", pressure=dict(dp=NAN)), {"pressure.dp"}),
    (dict(N=200, protocol="pressure", pressure=dict(A=0.0)), {"pressure.A"}),
    (dict(N=200, protocol="pressure", pressure=dict(A=-INF)), {"pressure.A"}),
    # relaxation
    (dict(N=200, relax=dict(time=0.0)), {"relax.time"}),
    (dict(N=200, relax=dict(time=100.0, time_max=50.0)), {"relax.time_max"}),
    (dict(N=200, relax=dict(force_tol=0.0)), {"relax.force_tol"}),
    (dict(N=200, relax=dict(mode="forever")), {"relax.mode"}),
    # measurements and branches
    (dict(N=200, measure=dict(G=dict(method="oscillating"))), {"measure.G.method"}),
    (dict(N=200, measure=dict(G=dict(every=0))), {"measure.G.every"}),
    (dict(N=200, measure=dict(vdos=dict(phi=[0.6, NAN]))), {"measure.vdos.phi"}),
    (dict(N=200, measure=dict(vdos=dict(phi=[0.95]))), {"measure.vdos.phi"}),
    (dict(N=200, measure=dict(gr=dict(phi=[0.0]))), {"measure.gr.phi"}),
    (dict(N=200, measure=dict(vdos=dict(branch="up"))), {"measure.vdos.branch"}),
    (dict(N=200, measure=dict(snapshot=dict(branch=None))), {"measure.snapshot.branch"}),
    (dict(N=200, measure=dict(gr=dict(r_max=-1.0))), {"measure.gr.r_max"}),
    # engine: the stability bound names engine.dt and its range
    (dict(N=200, engine=dict(dt=0.2)), {"engine.dt"}),
    (dict(N=200, engine=dict(dt=0.0)), {"engine.dt"}),
    (dict(N=200, engine=dict(eta=100.0)), {"engine.dt"}),
    (dict(N=200, engine=dict(eta=-1.0)), {"engine.eta"}),
    (dict(N=200, engine=dict(skin=0.0)), {"engine.skin"}),
    (dict(N=200, engine=dict(skin=0.9)), {"N"}),          # skin too big for the box
    (dict(N=200, p_tol=NAN), {"p_tol"}),
]


@pytest.mark.parametrize("kwargs, names", CASES, ids=[str(i) for i in range(len(CASES))])
def test_explicit_invalid_case(kwargs, names):
    with pytest.raises(ValueError) as err:
        engine.RunSpec(**kwargs)
    msg = str(err.value)
    assert mentions(msg, names), msg


def test_dt_message_gives_the_allowed_range():
    with pytest.raises(ValueError, match=r"engine\.dt = 0\.2: must be in \(0, 0\.1180\)"):
        engine.RunSpec(N=200, engine=dict(dt=0.2))


def test_size_message_gives_the_smallest_N():
    with pytest.raises(ValueError, match=r"N = 10: .*N must be >= \d+"):
        engine.RunSpec(N=10)


def test_valid_base_and_boundary_values_accepted():
    engine.RunSpec(N=200)
    engine.RunSpec(N=200, alpha=0.0, phi=dict(phi_initial=0.30, dphi=0.1))
    engine.RunSpec(N=200, engine=dict(eta=0.0, dt=0.49))   # bound 0.5 without damping
    engine.RunSpec(N=200, protocol="pressure", alpha=0.01, pressure=dict(p_min=-0.01))


# --- gaps: specs accepted that cannot run as specified ------------------------------------------

def test_pressure_step_larger_than_range_rejected():
    with pytest.raises(ValueError, match="pressure.dp"):
        spec = engine.RunSpec(N=200, protocol="pressure",
                              pressure=dict(dp=0.05, p_max=0.017, p_min=0.0))
        protocols.plan(spec)  # what engine.run does first


def test_empty_decompression_branch_rejected():
    with pytest.raises(ValueError, match="phi.dphi"):
        engine.RunSpec(N=200, phi=dict(phi_initial=0.3, phi_max=0.68, phi_min=0.62, dphi=0.1))


@pytest.mark.parametrize("kw", [
    dict(measure=dict(vdos=dict(phi=[0.85]))),                                # above phi_max
    dict(measure=dict(gr=dict(phi=[0.30], branch="decompression"))),          # below phi_min
    dict(protocol="pressure", measure=dict(vdos=dict(phi=[0.6]))),            # no phi grid
], ids=["above_phi_max", "below_phi_min_on_decompression", "pressure_protocol"])
def test_unreachable_selection_rejected(kw):
    with pytest.raises(ValueError, match="measure"):
        engine.RunSpec(N=200, **kw)


def test_pressure_protocol_too_dense_for_the_box_fails_early_or_as_engine_error():
    try:
        spec = engine.RunSpec(N=66, protocol="pressure",
                              pressure=dict(p_max=0.3, dp=0.1, A=1.0),
                              relax=dict(mode="fixed", time=100.0),
                              measure=dict(G=dict(method="none")))
    except ValueError as e:   # rejected up front: fine
        assert "N" in str(e)
        return
    try:
        engine.run(spec)
    except engine.EngineError as e:
        assert e.run_id == spec.run_id


# --- the engine's functions outside RunSpec ---------------------------------------------------

@pytest.mark.parametrize("value", [-1.0, 0.0, NAN, INF, "1e-12", True])
def test_relax_rejects_a_tolerance_or_time_that_is_not_a_finite_positive_number(value):
    """A negative force_tol once returned the packing unrelaxed, a zero or NaN one ran the whole
    time cap, True passed as 1: all are errors naming the argument, before any FIRE step."""
    pk = engine.random_packing(64, 0.3, 1, 0.001).rescaled(0.7)
    with pytest.raises(ValueError, match=r"force_tol = .*: must be a finite number > 0"):
        engine.relax(pk, force_tol=value)
    with pytest.raises(ValueError, match=r"time_max = .*: must be a finite number > 0"):
        engine.relax(pk, 1e-10, time_max=value)


@pytest.mark.parametrize("phi", [-1.0, 0.0, NAN, INF])
def test_rescaled_rejects_a_packing_fraction_that_is_not_a_finite_positive_number(phi):
    pk = engine.random_packing(64, 0.3, 1, 0.001)
    with pytest.raises(ValueError, match=r"phi = .*: must be a finite number > 0"):
        pk.rescaled(phi)


def test_pair_distribution_names_a_bad_method_before_checking_r_max():
    pk = engine.random_packing(64, 0.3, 1, 0.001)
    with pytest.raises(ValueError, match="method = 'bogus'"):
        engine.pair_distribution(pk, r_max=100.0, method="bogus")


PACKING_FUNCTIONS = ["contacts", "potential_energy", "pressure", "shear_stress", "stress_tensor",
                     "hessian", "shear_modulus", "bulk_modulus", "vdos", "pair_distribution",
                     "relax"]


@pytest.mark.parametrize("name", PACKING_FUNCTIONS)
def test_a_function_of_a_packing_says_so_when_given_something_else(name):
    """A run's dataset or a bare position array is a TypeError that names the function and
    what to pass, not an AttributeError from deep inside."""
    import numpy as np
    import xarray as xr
    func = getattr(engine, name)
    with pytest.raises(TypeError, match=rf"^{name}: the first argument must be an "
                                        r"engine.Packing, not xarray.*snapshot_packing"):
        func(xr.Dataset({"p": ("state", [0.0])}))
    with pytest.raises(TypeError, match=r"not numpy.ndarray; make one with engine.Packing"):
        func(np.zeros((64, 3)))


@pytest.mark.parametrize("seed", [-1, 2**64, 1.5, "1", True, None])
def test_random_packing_names_a_bad_seed(seed):
    with pytest.raises(ValueError, match=r"seed = .*: must be an integer in \[0, 2\*\*64\)"):
        engine.random_packing(64, 0.3, seed)


def test_runspec_takes_numpy_numbers_and_stays_strict_otherwise():
    """Specs built in a loop over numpy values are the specs of the same Python numbers (the
    same run id); strings and booleans stay errors."""
    import numpy as np
    for N, seed, alpha in zip(np.array([64, 128]), np.arange(2), np.array([0.0, 1e-3])):
        spec = engine.RunSpec(N=N, seed=seed, alpha=alpha,
                              measure=dict(vdos=dict(phi=np.array([0.6]))))
        plain = engine.RunSpec(N=int(N), seed=int(seed), alpha=float(alpha),
                               measure=dict(vdos=dict(phi=[0.6])))
        assert spec.run_id == plain.run_id and type(spec.N) is int
    for bad in (dict(N="64"), dict(N=np.bool_(True)), dict(N=64, seed=np.float64(1.0))):
        with pytest.raises(ValueError):
            engine.RunSpec(**bad)


@pytest.mark.parametrize("call, field", [
    (lambda pk: engine.shear_modulus(pk, planes=["xy"]), "planes"),
    (lambda pk: engine.shear_modulus(pk, solver="x"), "solver"),
    (lambda pk: engine.hessian(pk, stressed="no"), "stressed"),
    (lambda pk: engine.vdos(pk, zero_tol=float("nan")), "zero_tol"),
    (lambda pk: engine.vdos(pk, zero_tol=-1.0), "zero_tol"),
    (lambda pk: engine.vdos(pk, bins=True), "bins"),
    (lambda pk: engine.pair_distribution(pk, bins=True), "bins"),
])
def test_analysis_functions_name_a_bad_argument(jammed, call, field):
    """Found by an adversarial review: these were a raw TypeError, or accepted (a string as
    True, NaN as a tolerance nothing passes, True as one bin, an unknown solver on a gas)."""
    pk = jammed(N=64, phi=0.7)
    with pytest.raises(ValueError, match=rf"^{field} = "):
        call(pk)


def test_the_argument_checks_take_numbers_and_flags_of_every_kind(jammed):
    """The checks above refuse strings and bools as numbers, but take what numpy and the
    standard library give: numpy bools and 0-d arrays as flags, Fraction, Decimal and numpy
    floats as alpha, numpy numbers as tolerances."""
    from decimal import Decimal
    from fractions import Fraction
    pk = jammed(N=64, phi=0.7)
    ref = engine.hessian(pk).toarray()
    for flag in (np.True_, np.array(True), 1):
        np.testing.assert_array_equal(engine.hessian(pk, stressed=flag).toarray(), ref)
    engine.hessian(pk, remove_rattlers=np.True_)
    for a in (Fraction(1, 1000), Decimal("0.001"), np.array(0.001), np.float64(0.001)):
        assert engine.pair_force(0.9995, a) == engine.pair_force(0.9995, 0.001)
    engine.vdos(pk, zero_tol=np.float64(1e-10))
    engine.vdos(pk, zero_tol=np.array(0))
