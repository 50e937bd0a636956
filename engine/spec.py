"""RunSpec: every parameter of one run, validated on construction.

A RunSpec is nested (protocol blocks, relaxation, measurements, engine settings) but every leaf
also has a unique *flat name* used by sweep grids, dataset attributes and the catalog:
``phi.dphi -> dphi``, ``relax.mode -> relax_mode``, ``measure.G.method -> G_method``,
``measure.vdos.phi -> vdos_phi``, ``engine.dt -> dt``. ``RunSpec.flat()`` and
``RunSpec.from_flat()`` convert. The run id is a hash of the canonical JSON of the resolved
spec (as signac does for state points): same parameters, same id.

Decisions where the seed is silent (see DESIGN.md):
- decompression ends at ``phi_min``, or earlier once the packing has had no non-rattler contact
  network for ``stop_after_unjammed`` consecutive states (``None``: never stop early);
- ``relax.mode = "converged"`` stops a relaxation early only when max |F_i| < force_tol *and*
  the kinetic energy per particle < ke_tol (default force_tol^2); a moving gas runs the full
  relax.time as in the fixed mode; a solid not yet at rest (``observables.Contacts``) is
  finished by FIRE, up to
  ``relax.time_max`` (default 10 relax.time) — see ``Simulation.relax``. ``relax.fire_first``
  (off by default) is a different protocol: FIRE at once after each small step from a minimum,
  much cheaper, but it lands in other minima than the seed's damped dynamics (docs/accuracy.md
  "FIRE at once");
- the pressure protocol steps p_target from dp up to p_max and back down to p_min (default dp),
  each branch ending on its bound (``protocols.pressure_targets``); in the converged mode a
  state that is not a solid at T_P = relax.time (a moving gas) ends there, as in the phi
  protocol; at a negative target a state whose network does not wrap the box ends the run
  (a tensile failure, ``engine.driver.run``).
"""

import hashlib
import json
import math
from typing import Literal, Optional

import numpy as np

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .packing import PHI_RANDOM_MAX, box_length

MAX_STATES = 10_000_000       # states of one run (a finer dphi or dp would not fit its memory)
MAX_STEPS_PER_STATE = 10**9   # MD steps a state may take: its relaxation cap or oscillatory G
PHI_TOP_PRESSURE = 0.74  # highest phi a pressure-protocol run is sized for (box-size check)
PHI_LOWEST = 1e-4  # lowest phi_initial, phi_min: six significant digits on the rounded grid
P_MAX_SAFE = 0.05       # p_max above which phi could exceed PHI_TOP_PRESSURE (p(0.74) ~ 0.06 E)

_CFG = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

Branch = Literal["compression", "decompression", "both"]


class PhiProtocol(BaseModel):
    """phi-controlled compression then decompression (seed main text and Supplemental)."""
    model_config = _CFG
    # (phi >= PHI_LOWEST: the grid is rounded to PHI_DECIMALS decimals, protocols.phi_grid)
    phi_initial: float = Field(0.01, ge=PHI_LOWEST, le=PHI_RANDOM_MAX,
                               description="particles are placed at random without overlaps, "
                                           f"possible up to {PHI_RANDOM_MAX}; compress from "
                                           "there")
    phi_max: float = Field(0.68, gt=0.0, lt=0.9)
    phi_min: float = Field(0.50, ge=PHI_LOWEST, lt=0.9)
    dphi: float = Field(1e-4, gt=0.0, le=0.1)
    stop_after_unjammed: Optional[int] = Field(None, ge=1, le=10**9)


class PressureProtocol(BaseModel):
    """Pressure-controlled protocol (seed Supplemental Material, 'Scaling plot from ...')."""
    model_config = _CFG
    p_max: float = Field(0.017, gt=0.0, le=1.0)
    dp: float = Field(1e-5, gt=0.0, le=0.1)
    p_min: Optional[float] = Field(None, ge=-1.0, le=1.0)
    A: float = Field(10.0, gt=0.0, le=1e6)  # (larger: the box would not move in a run's time)
    pressure_tol: float = Field(1e-7, gt=0.0)


class Relax(BaseModel):
    model_config = _CFG
    mode: Literal["fixed", "converged"] = "fixed"
    time: float = Field(100.0, gt=0.0, le=1e7)
    time_max: Optional[float] = Field(None, gt=0.0, le=1e8)
    force_tol: float = Field(1e-10, gt=0.0, lt=1.0)
    ke_tol: Optional[float] = Field(None, gt=0.0, lt=1.0)  # None: force_tol**2
    fire_first: bool = False  # converged mode: FIRE at once after a small step (Simulation.relax)


class GMeasure(BaseModel):
    model_config = _CFG
    method: Literal["linear_response", "oscillatory", "quasistatic", "none"] = "linear_response"
    every: int = Field(1, ge=1, le=10**9)
    gamma0: float = Field(1e-4, gt=0.0, le=0.1)
    omega: float = Field(1e-4, gt=0.0, le=10.0)
    cycles: int = Field(4, ge=1, le=1000)


class StateSelection(BaseModel):
    """States picked by phi (within dphi/2) on a branch, for the vDOS, g(r) and snapshots."""
    model_config = _CFG
    phi: list[float] = Field(default_factory=list)
    branch: Branch = "compression"


class VdosMeasure(StateSelection):
    bins: int = Field(60, ge=4, le=10000)


class GrMeasure(StateSelection):
    bins: int = Field(300, ge=4, le=100000)
    r_max: float = Field(2.0, gt=0.0)


class Measure(BaseModel):
    model_config = _CFG
    G: GMeasure = GMeasure()
    vdos: VdosMeasure = VdosMeasure()
    gr: GrMeasure = GrMeasure()
    snapshot: StateSelection = StateSelection()


class EngineParams(BaseModel):
    model_config = _CFG
    dt: float = Field(0.05, gt=0.0)
    eta: float = Field(1.0, ge=0.0, le=100.0)
    skin: float = Field(0.1, gt=0.0, le=1.0)


class RunSpec(BaseModel):
    """Every parameter of one run (units k = m = ell_c = 1). Raises ValueError on bad input."""
    model_config = _CFG
    protocol: Literal["phi", "pressure"] = "phi"
    N: int = Field(ge=2, le=10_000_000,
                   description="the box must also be longer than 3 neighbour-list ranges "
                               "at the densest state, checked with phi")
    alpha: float = Field(0.0, ge=0.0, lt=0.5)
    seed: int = Field(0, ge=0, le=2**63 - 1)  # (what netCDF's and pandas' int64 hold)
    phi: PhiProtocol = PhiProtocol()
    pressure: PressureProtocol = PressureProtocol()
    relax: Relax = Relax()
    measure: Measure = Measure()
    engine: EngineParams = EngineParams()
    p_tol: float = Field(1e-7, gt=0.0)

    @model_validator(mode="before")
    @classmethod
    def _plain_numbers(cls, data):
        """numpy scalars and arrays as the Python numbers and lists they hold, so that a loop
        over np.arange(...) or an array of alphas can build specs; the validation stays
        strict otherwise (no strings for numbers, no booleans for integers)."""
        return _plain(data)

    @model_validator(mode="after")
    def _consistent(self):
        from .simulation import max_stable_dt
        ph, pr = self.phi, self.pressure
        if ph.phi_max <= ph.phi_initial:
            raise ValueError(f"phi.phi_max = {ph.phi_max}: must be > phi.phi_initial = {ph.phi_initial}")
        if not ph.phi_min < ph.phi_max:
            raise ValueError(f"phi.phi_min = {ph.phi_min}: must be < phi.phi_max = {ph.phi_max}")
        if ph.dphi > ph.phi_max - ph.phi_initial + 1e-12:
            raise ValueError(f"phi.dphi = {ph.dphi}: must be <= phi_max - phi_initial = "
                             f"{ph.phi_max - ph.phi_initial:.6g}")
        if ph.dphi > ph.phi_max - ph.phi_min + 1e-12:
            raise ValueError(f"phi.dphi = {ph.dphi}: must be <= phi_max - phi_min = "
                             f"{ph.phi_max - ph.phi_min:.6g} (a step larger than the range)")
        dt_max = max_stable_dt(self.engine.eta)
        if self.engine.dt >= dt_max:
            raise ValueError(f"engine.dt = {self.engine.dt}: must be in (0, {dt_max:.4f}) for "
                             f"eta = {self.engine.eta} (leapfrog stability bound)")
        phi_top = ph.phi_max if self.protocol == "phi" else PHI_TOP_PRESSURE
        L = box_length(self.N, phi_top, self.alpha)
        r_list = 1.0 + self.engine.skin
        if L <= 3.0 * r_list:
            n_min = math.ceil((3.0 * r_list) ** 3 * 6 * phi_top / (math.pi * (1 - self.alpha) ** 3))
            raise ValueError(f"N = {self.N}: too small for a box at phi = {phi_top} with skin "
                             f"{self.engine.skin}; N must be >= {n_min} (the box must be wider "
                             f"than three list cutoffs, 3 (1 + skin) = {3 * r_list:g})")
        p_min = pr.dp if pr.p_min is None else pr.p_min
        if p_min >= pr.p_max:
            raise ValueError(f"pressure.p_min = {p_min}: must be < pressure.p_max = {pr.p_max}")
        if pr.dp > pr.p_max + 1e-15 or pr.dp > pr.p_max - p_min + 1e-15:
            raise ValueError(f"pressure.dp = {pr.dp}: must be <= p_max = {pr.p_max} and <= "
                             f"p_max - p_min = {pr.p_max - p_min:.6g}")
        if self.protocol == "pressure" and pr.p_max > P_MAX_SAFE:
            raise ValueError(f"pressure.p_max = {pr.p_max}: must be <= {P_MAX_SAFE} (the box "
                             f"size check assumes phi <= {PHI_TOP_PRESSURE})")
        if p_min < 0 and self.alpha == 0:
            raise ValueError(f"pressure.p_min = {p_min}: negative pressure targets need alpha > 0 "
                             "(repulsive packings cannot hold tension); allowed range [0, p_max)")
        self._check_sizes()
        if self.relax.time_max is not None and self.relax.time_max < self.relax.time:
            raise ValueError(f"relax.time_max = {self.relax.time_max}: must be >= relax.time = "
                             f"{self.relax.time}")
        for name, sel in (("vdos", self.measure.vdos), ("gr", self.measure.gr),
                          ("snapshot", self.measure.snapshot)):
            if sel.phi and self.protocol == "pressure":
                raise ValueError(f"measure.{name}.phi: selecting states by phi needs the phi "
                                 "protocol (pressure-protocol states have no preset phi)")
            for k, v in enumerate(sel.phi):
                lo = ph.phi_initial if sel.branch == "compression" else ph.phi_min
                if sel.branch == "both":
                    lo = min(ph.phi_initial, ph.phi_min)
                if not lo - 0.5 * ph.dphi <= v <= ph.phi_max + 0.5 * ph.dphi:
                    raise ValueError(f"measure.{name}.phi[{k}] = {v}: the {sel.branch} branch "
                                     f"visits phi in [{lo}, {ph.phi_max}] only")
        gr = self.measure.gr
        if gr.phi:
            half = 0.5 * box_length(self.N, max(gr.phi) + 0.5 * ph.dphi, self.alpha)
            if gr.r_max >= half:
                raise ValueError(f"measure.gr.r_max = {gr.r_max}: must be < L/2 = {half:.4g} at "
                                 f"phi = {max(gr.phi)} for N = {self.N}")
        return self

    def _check_sizes(self):
        """Bounds on what a run would take, so that a run that cannot finish is refused before
        it starts: states, steps per state, the G methods' resolution."""
        from .dynamic_moduli import OSC_MIN_STEPS_PER_CYCLE, check_quasistatic_strain
        ph, pr, rx, dt = self.phi, self.pressure, self.relax, self.engine.dt
        if self.protocol == "phi":
            n = (2 * ph.phi_max - ph.phi_initial - ph.phi_min) / ph.dphi
            if n > MAX_STATES:
                raise ValueError(f"phi.dphi = {ph.dphi}: the run would have {n:.3g} states; at "
                                 f"most {MAX_STATES:.0e}, so dphi >= {ph.dphi * n / MAX_STATES:.3g}")
        else:
            p_min = pr.dp if pr.p_min is None else pr.p_min
            n = (2 * pr.p_max - p_min) / pr.dp
            if n > MAX_STATES:
                raise ValueError(f"pressure.dp = {pr.dp}: the run would have {n:.3g} states; "
                                 f"at most {MAX_STATES:.0e}, so dp >= {pr.dp * n / MAX_STATES:.3g}")
        t = (rx.time_max or 10 * rx.time) if rx.mode == "converged" else rx.time
        if t / dt > MAX_STEPS_PER_STATE:
            raise ValueError(f"engine.dt = {dt}: a state's relaxation (up to {t:g} tau) would "
                             f"take {t / dt:.3g} steps; at most {MAX_STEPS_PER_STATE:.0e}, so dt "
                             f">= {t / MAX_STEPS_PER_STATE:.3g}")
        g = self.measure.G
        if g.method == "oscillatory":
            per_cycle = 2 * math.pi / g.omega / dt
            if per_cycle < OSC_MIN_STEPS_PER_CYCLE:
                raise ValueError(f"measure.G.omega = {g.omega}: a cycle must span at least "
                                 f"{OSC_MIN_STEPS_PER_CYCLE} steps of dt = {dt}, so omega <= "
                                 f"{2 * math.pi / (OSC_MIN_STEPS_PER_CYCLE * dt):.4g}")
            if g.cycles * per_cycle > MAX_STEPS_PER_STATE:
                raise ValueError(f"measure.G.omega = {g.omega}: {g.cycles} cycles would take "
                                 f"{g.cycles * per_cycle:.3g} steps; at most "
                                 f"{MAX_STEPS_PER_STATE:.0e}, so omega >= "
                                 f"{g.omega * g.cycles * per_cycle / MAX_STEPS_PER_STATE:.3g}")
        if g.method in ("oscillatory", "quasistatic") and self.engine.eta == 0:
            raise ValueError(f"engine.eta = 0: measure.G.method = {g.method!r} runs the damped "
                             "dynamics and needs eta > 0 (or G method linear_response)")
        if g.method == "quasistatic":
            check_quasistatic_strain(g.gamma0, rx.force_tol,
                                     ("measure.G.gamma0", "relax.force_tol"))

    # --- identity ----------------------------------------------------------------------------
    def canonical_json(self):
        return json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))

    @property
    def run_id(self):
        """16 hex digits of the SHA-256 of the canonical JSON of the resolved spec."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()[:16]

    # --- flat names --------------------------------------------------------------------------
    def flat(self):
        """{flat name: value} for every leaf (module docstring)."""
        out = {}
        for path, value in _leaves(self.model_dump()):
            out[flat_name(path)] = value
        return out

    @classmethod
    def from_flat(cls, values):
        """Build a RunSpec from flat names (unknown names raise ValueError naming them)."""
        paths = flat_paths()
        nested = {}
        for name, value in values.items():
            if name not in paths:
                raise ValueError(f"{name}: unknown RunSpec field; known fields: "
                                 f"{', '.join(sorted(paths))}")
            d = nested
            *head, last = paths[name]
            for h in head:
                d = d.setdefault(h, {})
            d[last] = value
        return cls.model_validate(nested)


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


_PREFIXED = {"relax": "relax_", "G": "G_", "vdos": "vdos_", "gr": "gr_", "snapshot": "snapshot_"}


def flat_name(path):
    """('measure', 'G', 'method') -> 'G_method'; ('phi', 'dphi') -> 'dphi'."""
    if len(path) == 1:
        return path[0]
    parent = path[-2]
    return _PREFIXED.get(parent, "") + path[-1]


def _leaves(d, prefix=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, prefix + (k,))
        else:
            yield prefix + (k,), v


def _schema_paths(model, prefix=()):
    for name, field in model.model_fields.items():
        ann = field.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            yield from _schema_paths(ann, prefix + (name,))
        else:
            yield prefix + (name,)


def flat_paths():
    """{flat name: path} for every RunSpec leaf."""
    out = {}
    for p in _schema_paths(RunSpec):
        name = flat_name(p)
        assert name not in out, name
        out[name] = p
    return out
