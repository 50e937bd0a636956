"""A configuration of N monodisperse spheres in a Lees–Edwards box, and how to make one."""

import functools
from dataclasses import dataclass, field, replace

import numpy as np

from numba import njit

from .box import min_image
from .neighbours import cells_per_axis
from .forces import check_alpha

#: Random sequential addition jams near phi = 0.38; beyond this placement is refused.
PHI_RANDOM_MAX = 0.30


@dataclass(frozen=True, eq=False)
class Packing:
    """Positions (N, 3) in [0, L)^3, box side ``L``, Lees–Edwards ``strain`` and ``alpha``.

    ``velocities`` are SLLOD peculiar velocities (zeros when at rest). Diameters are
    d = (1 - alpha) ell_c, so phi = N pi d^3 / (6 L^3).
    """

    positions: np.ndarray
    L: float
    alpha: float = 0.0
    strain: float = 0.0
    velocities: np.ndarray = field(default=None)

    def __post_init__(self):
        x = np.ascontiguousarray(self.positions, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] < 2:
            raise ValueError(f"positions: shape {x.shape}: must be (N, 3) with N >= 2")
        if not np.all(np.isfinite(x)):
            raise ValueError("positions: must be finite")
        if not (np.isfinite(self.L) and self.L > 0):
            raise ValueError(f"L = {self.L!r}: box length must be a finite number > 0")
        if not np.isfinite(self.strain):
            raise ValueError(f"strain = {self.strain!r}: must be finite")
        check_alpha(self.alpha)
        v = np.zeros_like(x) if self.velocities is None else np.ascontiguousarray(
            self.velocities, dtype=np.float64)
        if v.shape != x.shape or not np.all(np.isfinite(v)):
            raise ValueError("velocities: must be finite and of the same shape as positions")
        object.__setattr__(self, "positions", x)
        object.__setattr__(self, "velocities", v)
        object.__setattr__(self, "L", float(self.L))
        object.__setattr__(self, "alpha", float(self.alpha))
        object.__setattr__(self, "strain", float(self.strain))

    @property
    def N(self):
        return self.positions.shape[0]

    @property
    def d(self):
        return 1.0 - self.alpha

    @property
    def volume(self):
        return self.L**3

    @property
    def phi(self):
        return phi_of(self.N, self.L, self.alpha)

    def with_(self, **changes):
        """A copy with some fields replaced (the packing itself is immutable)."""
        return replace(self, **changes)

    def rescaled(self, phi):
        """The affine rescaling of positions and L to packing fraction ``phi`` (seed protocol);
        ValueError unless phi is a finite number > 0 (it may exceed close packing, ~0.74: soft
        spheres overlap)."""
        if not (isinstance(phi, (int, float, np.number)) and np.isfinite(phi) and phi > 0):
            raise ValueError(f"phi = {phi!r}: must be a finite number > 0")
        L = box_length(self.N, phi, self.alpha)
        return self.with_(positions=self.positions * (L / self.L), L=L)

    def relabelled(self, order):
        """The same packing with particles listed in ``order`` (a permutation)."""
        return self.with_(positions=self.positions[order], velocities=self.velocities[order])


def takes_packing(func):
    """Decorate a public function whose first argument is a Packing: anything else is a
    TypeError that says what to pass (a run's dataset, say, holds histories, not a packing)."""
    @functools.wraps(func)
    def checked(packing, *args, **kwargs):
        if not isinstance(packing, Packing):
            hint = ""
            if hasattr(packing, "data_vars"):
                hint = ("; a run's dataset holds its histories: engine.snapshot_packing(ds, k) "
                        "gives the packing of a stored snapshot (measure.snapshot)")
            elif isinstance(packing, np.ndarray):
                hint = "; make one with engine.Packing(positions, L, alpha)"
            kind = type(packing)
            raise TypeError(f"{func.__name__}: the first argument must be an engine.Packing, "
                            f"not {kind.__module__}.{kind.__qualname__}{hint}")
        return func(packing, *args, **kwargs)
    return checked


def phi_of(N, L, alpha):
    d = 1.0 - alpha
    return N * np.pi * d**3 / (6.0 * L**3)


def box_length(N, phi, alpha):
    """L such that N spheres of diameter 1 - alpha fill the fraction phi."""
    d = 1.0 - alpha
    return (N * np.pi * d**3 / (6.0 * phi)) ** (1.0 / 3.0)


def random_packing(N, phi, seed, alpha=0.0):
    """N spheres placed uniformly at random with no pair closer than d (random sequential addition).

    Reproducible for a seed (numpy PCG64). Raises ValueError for phi above ``PHI_RANDOM_MAX``,
    where random placement without overlap becomes impractically slow.
    """
    check_alpha(alpha)
    if not isinstance(N, (int, np.integer)) or N < 2:
        raise ValueError(f"N = {N!r}: N must be an integer >= 2")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"seed = {seed!r}: must be an integer in [0, 2**64) (numpy's PCG64; "
                         "RunSpec.seed takes [0, 2**63), which netCDF and pandas store)")
    if not (np.isfinite(phi) and 0.0 < phi <= PHI_RANDOM_MAX):
        raise ValueError(
            f"phi = {phi!r}: random placement needs phi in (0, {PHI_RANDOM_MAX}]; "
            "compress a dilute packing to reach higher phi")
    rng = np.random.default_rng(seed)
    L = box_length(N, phi, alpha)
    d = 1.0 - alpha
    ncell = cells_per_axis(L, d, N)  # (capped for a dilute box)
    h = L / max(1, int(L // d))  # the spatial order's layer width (below), as before the cap
    x = np.empty((N, 3))
    head = np.full(ncell**3, -1, np.int64)
    link = np.empty(N, np.int64)
    placed, tries = 0, 0
    while placed < N:
        # candidates in blocks: the same stream as one rng.random(3) per trial
        block = rng.random((max(64, 2 * (N - placed)), 3)) * L
        placed = _place(block, x, placed, L, d, ncell, head, link)
        tries += block.shape[0]
        if placed < N and tries > 10000 * N:
            raise ValueError(f"phi = {phi}: random placement failed after {tries} trials")
    order = np.lexsort((x[:, 0], x[:, 1], (x[:, 2] // h)))  # spatial order: cache-friendly
    return Packing(x[order], L, alpha)


@njit(cache=True)
def _place(cand, x, placed, L, d, ncell, head, link):
    """Random sequential addition of the candidates in order; returns the number placed.

    Linked cells of side h = L / ncell >= d: every particle closer than d to a candidate lies in
    the candidate's cell or one of its 26 neighbours (periodic).
    """
    N = x.shape[0]
    h = L / ncell
    d2 = d * d
    for t in range(cand.shape[0]):
        if placed == N:
            break
        px, py, pz = cand[t, 0], cand[t, 1], cand[t, 2]
        cx = int(px / h) % ncell
        cy = int(py / h) % ncell
        cz = int(pz / h) % ncell
        ok = True
        for ax in range(-1, 2):
            for ay in range(-1, 2):
                for az in range(-1, 2):
                    c = (((cx + ax) % ncell) * ncell + (cy + ay) % ncell) * ncell + (cz + az) % ncell
                    j = head[c]
                    while j >= 0 and ok:
                        dx, dy, dz = min_image(px - x[j, 0], py - x[j, 1], pz - x[j, 2], L, 0.0)
                        if dx * dx + dy * dy + dz * dz < d2:
                            ok = False
                        j = link[j]
        if ok:
            x[placed, 0], x[placed, 1], x[placed, 2] = px, py, pz
            c = (cx * ncell + cy) * ncell + cz
            link[placed] = head[c]
            head[c] = placed
            placed += 1
    return placed


def lattice_packing(kind, cells, phi, alpha=0.0):
    """A perfect crystal: ``kind`` "fcc" (4 per cubic cell) or "sc" (simple cubic), cells^3 cells."""
    basis = {"fcc": np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]),
             "sc": np.zeros((1, 3))}
    if kind not in basis:
        raise ValueError(f"kind = {kind!r}: must be one of {sorted(basis)}")
    g = np.arange(cells)
    origins = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 1, 3)
    unit = (origins + basis[kind][None]).reshape(-1, 3)
    N = unit.shape[0]
    L = box_length(N, phi, alpha)
    return Packing((unit + 0.25) * (L / cells) % L, L, alpha)
