"""Which mechanical measurements a run makes at which state, and how they enter its dataset.

G is measured every ``measure.G.every``-th state (state index modulo ``every``) by
``measure.G.method``; the dataset records the method and its parameters in the attributes of
``G`` and the solver residual per state in ``G_residual``. G is measured only where a
non-rattler contact network exists (the Z rule); elsewhere it is recorded as 0, exact for a
fluid. (The linear response itself keeps the Z-rule rattlers held in tension,
``hessian.floppy_rattlers``; a frame made only of such particles, strings under tension
without any particle of 4 or more neighbours, has G > 0 but is recorded 0 here.)
The vDOS, g(r) and position snapshots are taken at the states their selections name.
"""

import numpy as np

from . import protocols


def measure_G_at(packing, spec, index, contacts):
    g = spec.measure.G
    if g.method == "none" or index % g.every:
        return np.nan, {"G_residual": np.nan}
    if not contacts.rigid:
        return 0.0, {"G_residual": 0.0}
    from .elasticity import shear_modulus_details
    opts = {}
    if g.method != "linear_response":
        opts = dict(gamma0=g.gamma0, omega=g.omega, cycles=g.cycles, eta=spec.engine.eta,
                    dt=spec.engine.dt, force_tol=spec.relax.force_tol)
    m = shear_modulus_details(packing, g.method, equilibrium_tol=None, **opts)
    return m.value, {"G_residual": m.residual}


def measure_extras(packing, spec, step, index, extra):
    ms, dphi = spec.measure, spec.phi.dphi
    if protocols.selected(ms.vdos, step, dphi):
        from .spectra import vdos
        block = vdos(packing, bins=ms.vdos.bins, equilibrium_tol=None)  # (the state as it is)
        extra["vdos"].append((index, step.branch, step.phi, block))
    if protocols.selected(ms.gr, step, dphi):
        from .structure import pair_distribution
        extra["gr"].append((index, step.branch, step.phi,
                            pair_distribution(packing, bins=ms.gr.bins, r_max=ms.gr.r_max)))
    if protocols.selected(ms.snapshot, step, dphi):
        extra["snapshot"].append((index, step.branch, step.phi, packing.positions.copy()))


def annotate(ds, spec, rows, extra):
    g = spec.measure.G
    ds["G"].attrs.update(method=g.method, every=g.every)
    if g.method in ("oscillatory", "quasistatic"):
        ds["G"].attrs.update(gamma0=g.gamma0)
    if g.method == "oscillatory":
        ds["G"].attrs.update(omega=g.omega, cycles=g.cycles)
    ds["G_residual"] = ("state", np.asarray(rows["G_residual"], float),
                        {"units": "1", "long_name": "relative residual of the G measurement"})
    if extra["vdos"]:
        import xarray as xr
        blocks = [e[3] for e in extra["vdos"]]
        v = xr.concat(blocks, dim="vdos_state")
        v = v.assign_coords(vdos_state=np.arange(len(blocks)),
                            vdos_index=("vdos_state", [e[0] for e in extra["vdos"]]),
                            vdos_branch=("vdos_state", np.array([e[1] for e in extra["vdos"]], str)),
                            vdos_phi=("vdos_state", [e[2] for e in extra["vdos"]]))
        for k in v.data_vars:
            ds[k] = v[k]
            # how D is normalised, the log of S, the zero-mode tolerance, the rattler rule:
            # on the spectra's variables, as for g(r) below
            ds[k].attrs.update(blocks[0].attrs)
        for k in ("vdos_index", "vdos_branch", "vdos_phi", "omega"):
            ds.coords[k] = v[k]
    if extra["gr"]:
        import xarray as xr
        blocks = [e[3] for e in extra["gr"]]
        gr = xr.concat(blocks, dim="gr_state")
        gr = gr.assign_coords(gr_state=np.arange(len(blocks)),
                              gr_index=("gr_state", [e[0] for e in extra["gr"]]),
                              gr_branch=("gr_state", np.array([e[1] for e in extra["gr"]], str)),
                              gr_phi=("gr_state", [e[2] for e in extra["gr"]]))
        for k in gr.data_vars:
            ds[k] = gr[k]
        for k in ("gr_index", "gr_branch", "gr_phi", "r"):
            ds.coords[k] = gr[k]
        # the regime boundaries and normalisation describe g(r): on its variable, so that the
        # dataset's attributes stay the RunSpec fields and the run's metadata (DESIGN.md)
        ds["gr"].attrs.update(blocks[0].attrs)
    if extra["snapshot"]:
        snaps = extra["snapshot"]
        ds["positions"] = (("snapshot", "particle", "xyz"), np.stack([s[3] for s in snaps]),
                           {"units": "ell_c", "long_name": "particle positions"})
        ds.coords["snapshot_index"] = ("snapshot", [s[0] for s in snaps])
        ds.coords["snapshot_branch"] = ("snapshot", np.array([s[1] for s in snaps], str))
        ds.coords["snapshot_phi"] = ("snapshot", [s[2] for s in snaps])
    for block in ("vdos", "gr", "snapshot"):
        _label_block_coordinates(ds, block)


def snapshot_packing(ds, snapshot=0):
    """The Packing of a run's stored snapshot (``measure.snapshot``; ``snapshot`` numbers them
    in the order taken, ``ds.snapshot_phi`` says where): its positions in the box L of its
    state (``ds.L`` at ``ds.snapshot_index``), unsheared, at rest. From there any measurement
    of the engine applies: ``engine.pair_distribution(pk)``, ``engine.shear_modulus(pk)``,
    ``engine.vdos(pk)``."""
    from .packing import Packing
    if "positions" not in getattr(ds, "variables", {}):
        asked = str(getattr(ds, "attrs", {}).get("snapshot_phi", "[]"))
        if asked not in ("[]", "none", ""):
            raise ValueError(f"this run stored no snapshot: none of its snapshot states "
                             f"(snapshot_phi = {asked} on the "
                             f"{ds.attrs.get('snapshot_branch', '?')} branch) was reached "
                             "(decompression ended early: phi.stop_after_unjammed?)")
        raise ValueError("this run stored no snapshot: give its RunSpec measure.snapshot = "
                         "{phi = [...], branch = ...} (sweep file: snapshot_phi, "
                         "snapshot_branch)")
    n = ds.sizes["snapshot"]
    if not (isinstance(snapshot, (int, np.integer)) and -n <= snapshot < n):
        raise ValueError(f"snapshot = {snapshot!r}: this run has {n} (0 .. {n - 1}, at phi "
                         f"{', '.join(f'{v:g}' for v in ds['snapshot_phi'].values)})")
    L = float(ds["L"].values[int(ds["snapshot_index"].values[snapshot])])
    return Packing(np.asarray(ds["positions"].values[snapshot]), L, float(ds.attrs["alpha"]))


def _label_block_coordinates(ds, block):
    """Units and long names of a block's coordinates (which state it was taken at), if the run
    has the block; a label has the unit "" (none)."""
    for suffix, units, long_name in (("state", "1", f"{block} block number"),
                                     ("index", "1", f"protocol state of the {block} block"),
                                     ("branch", "", f"protocol branch of the {block} block"),
                                     ("phi", "1", f"packing fraction of the {block} block")):
        name = f"{block}_{suffix}"
        if name in ds.variables:
            ds[name].attrs.update(units=units, long_name=long_name)


def extras_to_checkpoint(extra):
    """vDOS/g(r) blocks are recomputed on resume only if lost; store snapshots and indices."""
    import json
    out = {}
    for kind in ("vdos", "gr"):
        if extra[kind]:
            out[f"extra_{kind}"] = np.array(json.dumps(
                [(e[0], e[1], e[2], e[3].to_dict(data="list")) for e in extra[kind]]))
    if extra["snapshot"]:
        out["extra_snap_meta"] = np.array(json.dumps([(s[0], s[1], s[2]) for s in extra["snapshot"]]))
        out["extra_snap_pos"] = np.stack([s[3] for s in extra["snapshot"]])
    return out


def extras_from_checkpoint(state):
    import json
    import xarray as xr
    extra = {"vdos": [], "gr": [], "snapshot": []}
    for kind in ("vdos", "gr"):
        key = f"extra_{kind}"
        if key in state:
            extra[kind] = [(a, b, c, xr.Dataset.from_dict(d))
                           for a, b, c, d in json.loads(str(state[key]))]
    if "extra_snap_meta" in state:
        meta = json.loads(str(state["extra_snap_meta"]))
        extra["snapshot"] = [(m[0], m[1], m[2], p) for m, p in zip(meta, state["extra_snap_pos"])]
    return extra
