import functools
import os

import numpy as np
import pytest
from hypothesis import settings

import engine

# Property tests draw fresh random examples on every run, except where CI is set (.ci/run sets
# it; most CI services do): there each test's examples are derived from the test itself, so a
# CI result is reproducible, and a failure found locally can be pinned with @example.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@functools.lru_cache(maxsize=None)
def jammed_packing(N=200, phi=0.70, alpha=0.0, seed=1, force_tol=1e-12):
    """A relaxed packing well above jamming: random at phi = 0.3, rescaled, relaxed."""
    pk = engine.random_packing(N, 0.3, seed, alpha).rescaled(phi)
    return engine.relax(pk, force_tol=force_tol, time_max=2e4)


@pytest.fixture(scope="session")
def jammed():
    return jammed_packing


def pad4_copies(*arrays):
    """(N, 4) copies of (N, 3) arrays, the fourth column zero, as ``Simulation._padded`` makes
    them for the padded kernels (``engine.integrate``, ``engine.minimize``)."""
    out = []
    for a in arrays:
        p = np.zeros((a.shape[0], 4))
        p[:, :3] = a
        out.append(p)
    return out


@pytest.fixture(scope="session")
def pad4():
    return pad4_copies


def small_spec(**kw):
    base = dict(N=200, alpha=0.0, seed=1,
                phi=dict(phi_initial=0.30, phi_max=0.70, phi_min=0.55, dphi=0.02),
                relax=dict(mode="converged", time=50.0, time_max=500.0, force_tol=1e-9),
                measure=dict(G=dict(method="linear_response", every=1)))
    for k, v in kw.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            base[k] = {**base[k], **v}
        else:
            base[k] = v
    return engine.RunSpec(**base)


@pytest.fixture(scope="session")
def spec_factory():
    return small_spec


def resume_after_interrupt(spec, path, stop_at, every_states, check=None):
    """Run ``spec`` with a checkpoint every ``every_states`` states, stop it as state
    ``stop_at`` begins (as a killed worker), call ``check`` on the loaded checkpoint (if
    given), then resume from it; returns the resumed run's dataset."""
    from engine.driver import Checkpoint

    class Stop(Exception):
        pass

    def interrupt(i, n, step):
        if i == stop_at:
            raise Stop

    with pytest.raises(Stop):
        engine.run(spec, checkpoint=Checkpoint(path, every_states, 1e9), progress=interrupt)
    assert path.exists()
    if check is not None:
        with np.load(path) as z:
            check(z)
    return engine.run(spec, checkpoint=Checkpoint(path, every_states, 1e9))


@pytest.fixture(scope="session")
def resume_run():
    return resume_after_interrupt

