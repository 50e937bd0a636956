"""engine.run: one protocol run from a RunSpec to a labelled xarray Dataset.

The run visits the protocol's states in order (``protocols.plan``); at each it rescales (phi
protocol) or retargets the barostat (pressure protocol), relaxes, measures, and appends one row.
A run resumed from a checkpoint written between two states is bitwise identical to an
uninterrupted one.

Checkpoints (``checkpoint=`` a ``Checkpoint``) are ``.npz`` files (numpy, no pickle): positions,
velocities, the box array, the index of the next state, the rows so far (one array per column),
the unjammed-state counter and what the simulation carries from state to state
(``Simulation.resume_state``: at rest or not, FIRE-first's predictor, the Verlet list).
"""

import hashlib
import os
import subprocess
import time
from datetime import datetime, timezone

import numpy as np
import xarray as xr

from . import protocols
from .errors import EngineError
from .observables import percolates
from .packing import random_packing
from .simulation import Simulation

VERSION = "0.1.0"

# name: (units, long_name); the order is the dataset's variable order
VARIABLES = {
    "p": ("E", "pressure (kinetic plus virial)"),
    "sigma_xy": ("E", "shear stress sigma_xy"),
    "G": ("E", "shear modulus (NaN where not measured)"),
    "Z": ("1", "coordination number of the non-rattler network"),
    "n_rattlers": ("1", "number of rattlers"),
    "n_contacts": ("1", "number of interacting non-rattler pairs"),
    "psi": ("1", "fraction of contacts in the locally destabilising regime"),
    "energy": ("k ell_c^2", "potential energy per particle"),
    "kinetic_energy": ("k ell_c^2", "kinetic energy per particle"),
    "max_force": ("k ell_c", "largest net force on a particle"),
    "L": ("ell_c", "box side"),
    "relax_time": ("tau", "relaxation time used at this state (damped dynamics plus FIRE)"),
    "relax_steps": ("1", "MD and FIRE steps integrated at this state"),
    "relax_skipped": ("1", "MD steps advanced exactly by the shortcuts"),
    "converged": ("1", "at rest: max force < force_tol and kinetic energy < ke_tol"),
    "wall_time": ("s", "wall time of this state"),
}


class Checkpoint:
    """Periodic checkpoints of a run in a ``.npz`` file, written atomically."""

    def __init__(self, path, every_states=50, every_seconds=60.0):
        self.path, self.every_states, self.every_seconds = str(path), every_states, every_seconds
        self._last = time.monotonic()
        self._n = 0

    def load(self):
        if not os.path.exists(self.path):
            return None
        with np.load(self.path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    def due(self):
        self._n += 1
        return self._n >= self.every_states or time.monotonic() - self._last >= self.every_seconds

    def save(self, data):
        tmp = f"{self.path}.tmp-{os.getpid()}.npz"
        np.savez(tmp, **data)
        os.replace(tmp, self.path)
        self._last, self._n = time.monotonic(), 0

    def remove(self):
        if os.path.exists(self.path):
            os.remove(self.path)


def _hash_sources():
    here = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    for name in sorted(os.listdir(here)):
        if name.endswith(".py"):
            with open(os.path.join(here, name), "rb") as f:
                h.update(name.encode() + b"\0" + f.read() + b"\0")
    return h.hexdigest()


_SOURCES = _hash_sources()  # when the engine is imported (its package imports this module)


def engine_sources():
    """SHA-256 (hex) of the engine's sources, engine/*.py, as they were when the engine was
    imported: the identity of the code that computes a run, also where the working tree
    differs from ``git_commit`` (stored in each run's attributes, first 16 digits, as
    ``engine_sources``). An edit after the import does not change it."""
    return _SOURCES


def git_commit():
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        return subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def initial_packing(spec):
    return random_packing(spec.N, spec.phi.phi_initial, spec.seed, spec.alpha)


def run(spec, *, checkpoint=None, progress=None, initial=None, shortcuts=True, specialise=True,
        sweep=None):
    """Run the protocol of ``spec`` and return its dataset (DESIGN.md 'Run dataset').

    ``progress(i, n, step)`` is called before each state; ``initial`` replaces the random
    initial packing; ``shortcuts`` and ``specialise`` switch the exact free-flight shortcuts and
    the specialised kernels off (for tests: the results agree to round-off).
    Raises EngineError (with step, phi and run id) on numerical failure; never returns NaN
    except for G where it was not measured.
    """
    from . import mechanics
    run_id = spec.run_id
    steps = protocols.plan(spec)
    t_run = time.perf_counter()
    pk0 = initial if initial is not None else initial_packing(spec)
    if pk0.alpha != spec.alpha or pk0.N != spec.N:
        raise ValueError("initial: packing must have the spec's N and alpha")
    sim = Simulation(pk0, eta=spec.engine.eta, dt=spec.engine.dt, skin=spec.engine.skin,
                     run_id=run_id, shortcuts=shortcuts, specialise=specialise)
    rows, extra = {}, {"vdos": [], "gr": [], "snapshot": []}
    first, unjammed = 0, 0
    ended_by = "plan"  # or the rule that ended the run at its last state, even where that is
    #                    the last planned one (attribute ``ended_by``)
    wall_before = 0.0  # wall time of the earlier sessions up to the checkpoint resumed from
    state = checkpoint.load() if checkpoint is not None else None
    if state is not None:
        sim.x[:], sim.v[:] = state["x"], state["v"]
        sim.box[:] = state["box"]
        if "sim_at_rest" in state:  # checkpoints since the relaxation bookkeeping was added
            sim.set_resume_state({k[4:]: state[k] for k in state if k.startswith("sim_")})
        else:  # an older checkpoint (its engine's runs are not resumed bitwise anyway)
            sim.rebuild()
            sim.at_rest = False  # the first state relaxes by the damped dynamics
        first, unjammed = int(state["next"]), int(state["unjammed"])
        wall_before = float(state["wall_before"]) if "wall_before" in state else 0.0
        rows = {k[4:]: list(state[k]) for k in state if k.startswith("row_")}
        extra = mechanics.extras_from_checkpoint(state)
    for i in range(first, len(steps)):
        step = steps[i]
        if progress is not None:
            progress(i, len(steps), step)
        clock = protocols.Clock()
        sim.phi_label = step.phi if spec.protocol == "phi" else None
        try:
            if spec.protocol == "phi":
                sim.rescale(step.phi)  # rebuilds the list only if the drift calls for it
                rx = spec.relax
                relax = sim.relax(rx.time, mode=rx.mode, force_tol=rx.force_tol, ke_tol=rx.ke_tol,
                                  time_max=rx.time_max, fire_first=rx.fire_first)
            else:
                relax = protocols.relax_at_pressure(sim, step.p_target, spec)
            edot = protocols.box_rate(sim) if spec.protocol == "pressure" else 0.0
            pk, c, row = protocols.measure_state(sim, spec.engine.eta, edot)
            G, G_info = mechanics.measure_G_at(pk, spec, i, c)  # (its errors, too, name the
            mechanics.measure_extras(pk, spec, step, i, extra)   # state's phi and the run)
        except EngineError as e:
            raise e.at(phi=float(f"{sim.phi:.6g}"), run_id=run_id) from None
        # (a pressure run's measured phi to PHI_DECIMALS significant digits: a box expanded
        # under tension reaches phi far below the phi grid's 10 decimals)
        row["phi"] = (float(f"{sim.phi:.{protocols.PHI_DECIMALS}g}") if spec.protocol == "pressure"
                      else step.phi)
        row["branch"] = step.branch
        row["p_target"] = step.p_target
        row.update(relax_time=relax.time, relax_steps=relax.steps, relax_skipped=relax.skipped,
                   converged=relax.converged)
        row["G"] = G
        for k, v in G_info.items():
            row[k] = v
        bad = [k for k, v in row.items() if isinstance(v, float) and not np.isfinite(v)
               and k not in ("G", "p_target", "phi", "G_residual")]
        if bad:
            raise EngineError(f"non-finite {', '.join(bad)} measured", phi=row["phi"],
                              run_id=run_id)
        row["wall_time"] = clock()
        for k, v in row.items():
            rows.setdefault(k, []).append(v)
        if step.branch == "decompression" and spec.protocol == "phi":
            unjammed = 0 if c.rigid else unjammed + 1
            if spec.phi.stop_after_unjammed and unjammed >= spec.phi.stop_after_unjammed:
                ended_by = "stop_after_unjammed"
                break
        if (spec.protocol == "pressure" and step.p_target < 0
                and not percolates(pk, sim.pairs())):
            # a tensile failure: a network that does not wrap the box (a gas, or clusters,
            # rigid or not) holds no tension across it, and the barostat would expand the box
            # around it at edot_max for every target left (README, "Decisions the seed leaves
            # open")
            ended_by = "tensile_failure"
            break
        if checkpoint is not None and checkpoint.due() and i + 1 < len(steps):
            data = {"x": sim.x, "v": sim.v, "box": sim.box, "next": i + 1, "unjammed": unjammed,
                    "wall_before": wall_before + time.perf_counter() - t_run}
            data.update({f"sim_{k}": v for k, v in sim.resume_state().items()})
            data.update({f"row_{k}": np.asarray(v) for k, v in rows.items()})
            data.update(mechanics.extras_to_checkpoint(extra))
            checkpoint.save(data)
    ds = to_dataset(spec, rows, extra, sweep=sweep)
    # the sessions' wall time that made the result (an interrupted session's up to its last
    # checkpoint: the states after it were computed again)
    ds.attrs["total_wall_time"] = wall_before + time.perf_counter() - t_run
    ds.attrs["n_planned_states"] = len(steps)
    ds.attrs["ended_by"] = ended_by
    return ds


def to_dataset(spec, rows, extra, sweep=None):
    """Assemble the run dataset with units and long names on every variable."""
    from . import mechanics
    n = len(rows["p"])
    coords = {"state": np.arange(n), "branch": ("state", np.array(rows["branch"], dtype=str)),
              "phi": ("state", np.asarray(rows["phi"], float))}
    if spec.protocol == "pressure":
        coords["p_target"] = ("state", np.asarray(rows["p_target"], float))
    ds = xr.Dataset(coords=coords)
    ds["state"].attrs.update(units="1", long_name="protocol state number")
    ds["phi"].attrs.update(units="1", long_name="packing fraction")
    ds["branch"].attrs.update(units="", long_name="protocol branch")  # (a label: no unit)
    if "p_target" in ds.coords:
        ds["p_target"].attrs.update(units="E", long_name="target pressure")
    for name, (units, long_name) in VARIABLES.items():
        values = np.asarray(rows[name])
        if name == "converged":
            values = values.astype(np.int8)
        ds[name] = ("state", values, {"units": units, "long_name": long_name})
    mechanics.annotate(ds, spec, rows, extra)
    ds.attrs.update(spec_attrs(spec))
    ds.attrs.update(run_id=spec.run_id, spec_json=spec.canonical_json(), jamsweep_version=VERSION,
                    git_commit=git_commit(), engine_sources=engine_sources()[:16],
                    status="complete",
                    created=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    if sweep is not None:
        ds.attrs["sweep"] = sweep
    return ds


def spec_attrs(spec):
    """The flat RunSpec fields as netCDF-storable attributes (None -> 'none', lists -> JSON)."""
    import json
    out = {}
    for k, v in spec.flat().items():
        if v is None:
            v = "none"
        elif isinstance(v, bool):
            v = int(v)
        elif isinstance(v, list):
            v = json.dumps(v)
        out[k] = v
    return out
