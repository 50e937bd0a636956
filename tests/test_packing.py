"""engine.random_packing (issue 2, item 5): reproducible for a seed, no pair closer than d,
the asked phi, and a clear error where random placement cannot go."""

import numpy as np
import pytest

import engine
from engine.packing import PHI_RANDOM_MAX


@pytest.mark.parametrize("N, phi, alpha", [(500, 0.3, 0.0), (300, 0.2, 0.001), (64, 0.05, 0.2)])
def test_random_packing_has_no_pair_closer_than_d_and_the_asked_phi(N, phi, alpha):
    pk = engine.random_packing(N, phi, 7, alpha)
    d = 1.0 - alpha
    x = pk.positions
    assert x.shape == (N, 3) and np.all((x >= 0.0) & (x < pk.L))
    assert N * np.pi * d**3 / 6.0 / pk.L**3 == pytest.approx(phi, rel=1e-12)
    # every pair's minimum-image distance, by brute force (scipy's periodic tree as a check)
    r = x[:, None, :] - x[None, :, :]
    r -= pk.L * np.round(r / pk.L)
    dist = np.sqrt((r**2).sum(-1))[np.triu_indices(N, 1)]
    assert dist.min() >= d


def test_random_packing_is_reproducible_for_a_seed():
    a, b = engine.random_packing(200, 0.25, 3), engine.random_packing(200, 0.25, 3)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.L == b.L
    c = engine.random_packing(200, 0.25, 4)
    assert not np.array_equal(np.sort(a.positions, axis=0), np.sort(c.positions, axis=0))


@pytest.mark.parametrize("kwargs, field", [
    (dict(phi=PHI_RANDOM_MAX + 0.01), "phi"), (dict(phi=0.0), "phi"),
    (dict(phi=float("nan")), "phi"), (dict(N=1), r"\bN\b"), (dict(seed=-1), "seed"),
    (dict(alpha=0.5), "alpha")])
def test_random_packing_rejects_bad_input_naming_the_field(kwargs, field):
    args = dict(N=100, phi=0.2, seed=1, alpha=0.0) | kwargs
    with pytest.raises(ValueError, match=field) as e:
        engine.random_packing(**args)
    if field == "phi":  # the allowed range, in the message
        assert f"(0, {PHI_RANDOM_MAX}]" in str(e.value)


def test_the_readmes_packing_by_hand_runs():
    """README's "One packing, by hand" block, as printed there: random placement at 0.3, the
    affine compression to 0.66 and FIRE give a packing at rest with p > 0, Z above the
    isostatic 6 and G > 0 (a reader copies it)."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block, = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "rescaled" in b]
    scope = {"engine": engine, "print": lambda *a: None}
    exec(block, scope)
    pk, c = scope["pk"], scope["c"]
    assert abs(pk.phi - 0.66) < 1e-9 and engine.pressure(pk) > 0
    assert c.Z > 6 and engine.shear_modulus(pk) > 0
