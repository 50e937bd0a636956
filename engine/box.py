"""Cubic periodic box of side L with a Lees–Edwards shear strain gamma.

Images of the box are displaced by (n_x L + n_y gamma L, n_y L, n_z L): a particle leaving through
the top face (y >= L) re-enters at the bottom with x shifted by -gamma L. Velocities are peculiar
(SLLOD, seed Eqs. S1–S2), so they are unchanged by the wrap. ``gamma`` is the total accumulated
strain; only its fractional part matters for the geometry.
"""

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def le_offset(L, gamma):
    """The x shift of the image above the box, reduced to [-L/2, L/2)."""
    g = gamma - np.floor(gamma + 0.5)
    return g * L


@njit(cache=True, inline="always")
def min_image(dx, dy, dz, L, offset):
    """Minimum-image separation under Lees–Edwards boundaries (offset from ``le_offset``)."""
    ny = np.floor(dy / L + 0.5)
    dy -= ny * L
    dx -= ny * offset
    dx -= np.floor(dx / L + 0.5) * L
    dz -= np.floor(dz / L + 0.5) * L
    return dx, dy, dz


@njit(cache=True, inline="always")
def min_image_wrapped(dx, dy, dz, L):
    """Minimum image without shear, for positions wrapped into [0, L) (plus drift well below
    L / 2 since the wrap): one conditional shift per axis, cheaper than ``min_image``'s floors."""
    h = 0.5 * L
    if dx > h:
        dx -= L
    elif dx < -h:
        dx += L
    if dy > h:
        dy -= L
    elif dy < -h:
        dy += L
    if dz > h:
        dz -= L
    elif dz < -h:
        dz += L
    return dx, dy, dz


@njit(cache=True, inline="always")
def wrap_one(x, i, L, offset):
    """Put particle i back into [0, L)^3, shifting x across the sheared y faces (``wrap``)."""
    if 0.0 <= x[i, 0] < L and 0.0 <= x[i, 1] < L and 0.0 <= x[i, 2] < L:
        return  # most particles never leave the box in a step
    ny = np.floor(x[i, 1] / L)
    if ny != 0.0:
        x[i, 1] -= ny * L
        x[i, 0] -= ny * offset
    x[i, 0] -= np.floor(x[i, 0] / L) * L
    x[i, 2] -= np.floor(x[i, 2] / L) * L
    # floor of a value just below 0 can round the result up to exactly L
    for a in range(3):
        if x[i, a] >= L:
            x[i, a] -= L


@njit(cache=True)
def wrap(x, L, offset):
    """Put every particle back into [0, L)^3, shifting x across the sheared y faces."""
    for i in range(x.shape[0]):
        wrap_one(x, i, L, offset)


def min_image_array(d, L, gamma):
    """Vectorised minimum image of separations d (..., 3) for numpy callers and tests."""
    d = np.array(d, dtype=np.float64, copy=True)
    off = (gamma - np.floor(gamma + 0.5)) * L
    ny = np.floor(d[..., 1] / L + 0.5)
    d[..., 1] -= ny * L
    d[..., 0] -= ny * off
    d[..., 0] -= np.floor(d[..., 0] / L + 0.5) * L
    d[..., 2] -= np.floor(d[..., 2] / L + 0.5) * L
    return d
