"""Tests of workflow.analysis.hysteresis on synthetic loops with known answers."""

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from workflow.analysis.hysteresis import (
    branch_view,
    loop_area,
    loop_summary,
    phi_p0,
    seed_average,
    zero_pressure_mask,
)

P_TOL = 1e-7


def make_run(phi_c, p_c, phi_d, p_d, G_c=None, G_d=None):
    """A run dataset in protocol order: compression up in phi, then decompression down."""
    phi = np.concatenate([phi_c, phi_d])
    n_c, n_d = len(phi_c), len(phi_d)
    G = np.concatenate([np.full(n_c, np.nan) if G_c is None else G_c,
                        np.full(n_d, np.nan) if G_d is None else G_d])
    return xr.Dataset(
        {
            "p": ("state", np.concatenate([p_c, p_d]), {"units": "E", "long_name": "pressure"}),
            "G": ("state", G, {"units": "E", "long_name": "shear modulus"}),
            "Z": ("state", np.full(n_c + n_d, 6.0), {"units": "1"}),
        },
        coords={
            "phi": ("state", phi),
            "branch": ("state", np.array(["compression"] * n_c + ["decompression"] * n_d)),
        },
    )


def repulsive_run(phi_j, slope=1.0, dphi=1e-3, lo=0.50, hi=0.70):
    up = np.arange(lo, hi + dphi / 2, dphi)
    down = up[::-1]
    p = lambda phi: slope * np.clip(phi - phi_j, 0, None)  # noqa: E731
    return make_run(up, p(up), down, p(down)), up


def test_zero_pressure_mask():
    p = np.array([0.0, 5e-8, -5e-8, 2e-7, -2e-7, np.nan])
    expected = [True, True, True, False, False, False]
    assert list(zero_pressure_mask(p)) == expected
    da = xr.DataArray(p, dims="state")
    assert isinstance(zero_pressure_mask(da), xr.DataArray)
    assert list(zero_pressure_mask(da).values) == expected
    assert list(zero_pressure_mask(p, p_tol=1e-6)) == [True] * 5 + [False]


def test_branch_view_sorts_by_phi_and_selects():
    run, up = repulsive_run(0.6)
    dec = branch_view(run, "decompression")
    assert dec.sizes["state"] == up.size
    assert np.all(np.diff(dec.phi.values) > 0)
    assert set(dec.branch.values) == {"decompression"}
    with pytest.raises(ValueError):
        branch_view(run, "shear")
    only_up = run.isel(state=run.branch.values == "compression")
    with pytest.raises(ValueError, match="no state"):
        branch_view(only_up, "decompression")


@settings(max_examples=60, deadline=None)
@given(phi_j=st.floats(0.52, 0.66), slope=st.floats(0.01, 10.0))
def test_phi_p0_repulsive(phi_j, slope):
    """p = slope (phi - phi_J)_+: the p_tol crossing between the bracketing states."""
    dphi = 1e-3
    run, up = repulsive_run(phi_j, slope, dphi)
    p = slope * np.clip(up - phi_j, 0, None)
    a = np.flatnonzero(p >= P_TOL)[0]
    expected = up[a - 1] + (P_TOL - p[a - 1]) * (up[a] - up[a - 1]) / (p[a] - p[a - 1])
    for branch in ("compression", "decompression"):
        got = phi_p0(run, branch)
        assert got == pytest.approx(expected, abs=1e-12)
        assert up[a - 1] <= got <= up[a] and abs(got - phi_j) <= dphi


@settings(max_examples=60, deadline=None)
@given(phi0=st.floats(0.52, 0.60), slope=st.floats(0.01, 10.0), phi_j=st.floats(0.53, 0.58))
def test_phi_p0_cohesive(phi0, slope, phi_j):
    """Decompression goes into tension, p = slope (phi - phi0) through zero: the crossing of
    a linear p(phi) is exact, phi0 + p_tol/slope.  Compression: zero-pressure gas up to phi_j."""
    dphi = 1e-3
    up = np.arange(0.45, 0.68, dphi)
    down = up[::-1]
    p_up = np.clip(up - phi_j, 0, None) * 0.5
    p_down = slope * (down - phi0)
    run = make_run(up, p_up, down, p_down)
    assert phi_p0(run, "decompression") == pytest.approx(phi0 + P_TOL / slope, abs=1e-12)
    assert abs(phi_p0(run, "compression") - phi_j) <= dphi


def test_phi_p0_ignores_isolated_pressure_below_jamming_and_tension_before_it():
    up = np.round(np.arange(0.40, 0.60001, 0.01), 10)
    p = np.where(up >= 0.545, up - 0.54, 0.0)
    p[3] = 1e-3  # a dilute state that was not yet at rest
    p[5:8] = -1e-4  # a cohesive cluster in tension
    run = make_run(up, p, up[::-1], p[::-1])
    expected = 0.54 + P_TOL * 0.01 / 0.01  # linear interpolation between 0.54 (p=0) and 0.55
    assert phi_p0(run, "compression") == pytest.approx(expected, abs=1e-12)


def test_phi_p0_not_found_is_nan():
    phi = np.linspace(0.5, 0.6, 11)
    never_jammed = make_run(phi, np.zeros(11), phi[::-1], np.zeros(11))
    assert np.isnan(phi_p0(never_jammed, "compression"))
    stays_jammed = make_run(phi, 0.1 + phi, phi[::-1], 0.1 + phi[::-1])
    assert np.isnan(phi_p0(stays_jammed, "decompression"))
    # ended unjammed although jammed on the way: not a valid crossing either
    ends_low = make_run(phi, np.where(phi < 0.58, 1.0, 0.0), phi[::-1], np.zeros(11))
    assert np.isnan(phi_p0(ends_low, "compression"))


def grid(draw_n, lo, hi, rng):
    inner = np.sort(rng.uniform(lo, hi, draw_n))
    return np.unique(np.concatenate([[lo], inner, [hi]]))


@settings(max_examples=60, deadline=None)
@given(a=st.floats(-2, 2), b=st.floats(-2, 2), c=st.floats(-2, 2), d=st.floats(-2, 2),
       n_c=st.integers(2, 40), n_d=st.integers(2, 40), seed=st.integers(0, 2**31))
def test_loop_area_of_linear_branches_is_exact(a, b, c, d, n_c, n_d, seed):
    """Different grids and ranges; linear curves: the trapezoid is exact on the overlap."""
    rng = np.random.default_rng(seed)
    phi_c, phi_d = grid(n_c, 0.50, 0.66, rng), grid(n_d, 0.53, 0.70, rng)
    run = make_run(phi_c, a + b * phi_c, phi_d[::-1], c + d * phi_d[::-1])
    lo, hi = 0.53, 0.66
    F = lambda x: (a - c) * x + (b - d) * x**2 / 2  # noqa: E731
    assert loop_area(run) == pytest.approx(F(hi) - F(lo), abs=1e-12)


def test_loop_area_analytic_curved_loop_and_sign():
    """Compression p = (phi-0.5), decompression p = (phi-0.5) - h sin(pi (phi-0.5)/w):
    area 2 h w / pi, positive as the compression curve lies above."""
    h, w = 0.02, 0.2
    phi = np.linspace(0.5, 0.7, 2001)
    p_c, p_d = phi - 0.5, (phi - 0.5) - h * np.sin(np.pi * (phi - 0.5) / w)
    run = make_run(phi, p_c, phi[::-1], p_d[::-1], G_c=2 * p_c, G_d=2 * p_d[::-1])
    assert loop_area(run) == pytest.approx(2 * h * w / np.pi, rel=1e-6)
    assert loop_area(run, "G") == pytest.approx(4 * h * w / np.pi, rel=1e-6)
    flipped = make_run(phi, p_d, phi[::-1], p_c[::-1])
    assert loop_area(flipped) == pytest.approx(-2 * h * w / np.pi, rel=1e-6)


def test_loop_area_skips_unmeasured_states_and_rejects_no_overlap():
    phi = np.linspace(0.5, 0.6, 11)
    G = 1.0 + phi
    G_holes = G.copy()
    G_holes[1::2] = np.nan
    run = make_run(phi, phi, phi[::-1], phi[::-1], G_c=G_holes, G_d=(G - 0.5)[::-1])
    assert loop_area(run, "G") == pytest.approx(0.5 * 0.1, rel=1e-12)
    apart = make_run(phi, phi, phi[::-1] + 0.2, phi[::-1])
    with pytest.raises(ValueError, match="share no phi"):
        loop_area(apart)


def test_loop_area_of_p_counts_a_granular_gas_as_zero_pressure():
    """Gas states (no contact network) carry only kinetic pressure; the p loop, like phi_p0,
    counts them as zero: the area is that of the static curves, p = slope (phi - phi_J)+."""
    run, up = repulsive_run(0.6, dphi=0.01, lo=0.5, hi=0.7)
    n = up.size
    gas = np.concatenate([up, up[::-1]]) < 0.6
    kinetic = np.where(gas, np.r_[np.full(n, 3e-3), np.full(n, 1e-3)], 0.0)  # more on the way up
    moving = run.assign(p=run.p + kinetic, n_contacts=("state", np.where(gas, 0, 100)))
    assert loop_area(moving.drop_vars("n_contacts")) > 1e-4  # the gas alone makes a loop
    assert loop_area(moving) == pytest.approx(loop_area(run), abs=1e-15)
    assert loop_area(run) == pytest.approx(0.0, abs=1e-15)


def test_seed_average_known_mean_and_ranges():
    offsets = np.array([0.1, -0.2, 0.4])
    ranges = [(0.50, 0.60), (0.52, 0.62), (0.50, 0.62)]
    runs = []
    for off, (lo, hi) in zip(offsets, ranges):
        phi = np.linspace(lo, hi, 51)
        G = 3 * phi + off
        G[7] = np.nan  # unmeasured state: interpolated across, not averaged as NaN
        runs.append(make_run(phi, phi, phi[::-1], phi[::-1], G_c=G, G_d=G[::-1]))
    grid_ = np.array([0.49, 0.51, 0.55, 0.61, 0.63])
    out = seed_average(runs, "G", "decompression", phi_grid=grid_)
    assert list(out.n.values) == [0, 2, 3, 2, 0]
    assert np.isnan(out.G_mean.values[[0, 4]]).all() and np.isnan(out.G_sem.values[[0, 4]]).all()
    assert out.G_mean.values[2] == pytest.approx(3 * 0.55 + offsets.mean(), abs=1e-12)
    assert out.G_sem.values[2] == pytest.approx(offsets.std(ddof=1) / np.sqrt(3), abs=1e-12)
    assert out.G_mean.values[1] == pytest.approx(3 * 0.51 + offsets[[0, 2]].mean(), abs=1e-12)
    assert out.G_mean.values[3] == pytest.approx(3 * 0.61 + offsets[[1, 2]].mean(), abs=1e-12)
    assert out.G_mean.attrs["units"] == "E"
    assert out.attrs["branch"] == "decompression" and out.attrs["n_runs"] == 3


@settings(max_examples=30, deadline=None)
@given(offsets=st.lists(st.floats(-1, 1), min_size=1, max_size=6))
def test_seed_average_default_grid(offsets):
    phi = np.linspace(0.5, 0.6, 21)
    runs = [make_run(phi, phi**2 + o, phi[::-1], phi[::-1]) for o in offsets]
    out = seed_average(runs, "p", "compression")
    np.testing.assert_allclose(out.phi.values, phi)
    np.testing.assert_allclose(out.p_mean.values, phi**2 + np.mean(offsets), atol=1e-12)
    assert (out.n.values == len(offsets)).all()
    if len(offsets) == 1:
        assert np.isnan(out.p_sem.values).all()
    else:
        np.testing.assert_allclose(out.p_sem.values,
                                   np.std(offsets, ddof=1) / np.sqrt(len(offsets)), atol=1e-9)


def test_phi_p0_ignores_kinetic_pressure_of_gas_states():
    import xarray as xr
    phi = np.array([0.50, 0.55, 0.60, 0.62, 0.64, 0.66])
    p = np.array([3e-6, 2e-6, 1e-6, 1e-6, 1e-3, 2e-3])     # hot gas below jamming
    nc = np.array([0, 0, 0, 0, 500, 600])
    ds = xr.Dataset({"p": ("state", p), "n_contacts": ("state", nc)},
                    coords={"phi": ("state", phi), "branch": ("state", ["compression"] * 6)})
    from workflow.analysis.hysteresis import phi_p0
    expected = 0.62 + (1e-7 - 0.0) * 0.02 / (1e-3 - 0.0)
    assert phi_p0(ds, "compression") == pytest.approx(expected)
    # without the contact count every state has p >= p_tol: no crossing is found at all
    assert np.isnan(phi_p0(ds.drop_vars("n_contacts"), "compression"))


def test_loop_summary_of_an_analytic_loop_and_nan_where_undefined():
    """Jamming at 0.55 on both branches, a sin bump of the compression pressure above it: the
    summary holds the crossings and the analytic area; G never measured gives a NaN G area."""
    h, w = 0.02, 0.15
    phi = np.linspace(0.5, 0.7, 2001)
    p_c = np.clip(phi - 0.55, 0, None) + h * np.sin(np.pi * (phi - 0.55) / w) * (phi > 0.55)
    run = make_run(phi, p_c, phi[::-1], np.clip(phi - 0.55, 0, None)[::-1])
    s = loop_summary(run, P_TOL)
    assert set(s) == {"phi_p0_compression", "phi_p0_decompression", "loop_p", "loop_G"}
    assert s["phi_p0_compression"] == pytest.approx(0.55, abs=2e-4)
    assert s["phi_p0_decompression"] == pytest.approx(0.55, abs=2e-4)
    area = 2 * h * w / np.pi  # the integral of the sin bump over [0.55, 0.7]
    assert s["loop_p"] == pytest.approx(area, rel=1e-4)
    assert np.isnan(s["loop_G"])


def test_loop_area_is_exact_for_piecewise_linear_branches_on_different_grids():
    """Compression p = phi - 0.5 measured at 0.50 and 0.60 only; decompression a tent with its
    peak 0.01 at 0.55, a state the compression branch does not have. Both curves are piecewise
    linear, so the area is exact: int (phi - 0.5) - tent = 0.005 - 0.0005."""
    run = make_run(np.array([0.50, 0.60]), np.array([0.0, 0.1]),
                   np.array([0.60, 0.55, 0.50]), np.array([0.0, 0.01, 0.0]))
    assert loop_area(run) == pytest.approx(0.005 - 0.0005, rel=1e-12)
    flipped = make_run(np.array([0.50, 0.55, 0.60]), np.array([0.0, 0.01, 0.0]),
                       np.array([0.60, 0.50]), np.array([0.1, 0.0]))
    assert loop_area(flipped) == pytest.approx(-(0.005 - 0.0005), rel=1e-12)
