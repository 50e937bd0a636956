"""jamsweep's DEM engine: frictionless monodisperse spheres with the piecewise-linear cohesive
force of Otsuki, Yoshii & Mizuno (seed Eq. 1), SLLOD dynamics under Lees–Edwards boundaries, the
phi- and pressure-controlled protocols and the measurements of p, G, Z, Psi, the Hessian, the
vibrational spectra and g(r). Units k = m = ell_c = 1. Imports nothing from workflow or catalog.
"""

import numpy as np

from .errors import EnergyDriftWarning, EngineError
from .forces import from_koeze, pair_energy, pair_force, stiffness_sign, to_koeze
from .packing import Packing, lattice_packing, random_packing, takes_packing
from .observables import contacts, potential_energy, pressure, shear_stress, stress_tensor
from .spec import RunSpec
from .hessian import hessian
from .elasticity import bulk_modulus, shear_modulus
from .driver import Checkpoint
from .mechanics import snapshot_packing
from .order import bond_order
from .spectra import vdos
from .structure import pair_distribution


@takes_packing
def relax(packing, force_tol=1e-12, *, dt=0.05, time_max=1e5):
    """FIRE minimisation to mechanical equilibrium (max |F_i| < force_tol) at fixed box.

    Returns the relaxed Packing (velocities zero). Raises EngineError if not converged within
    ``time_max`` of FIRE time, ValueError for a force_tol or time_max that is not a finite
    number > 0. See ``engine.minimize``.
    """
    from .simulation import Simulation
    for name, value in (("force_tol", force_tol), ("time_max", time_max)):
        if (isinstance(value, bool) or not isinstance(value, (int, float, np.number))
                or not (np.isfinite(value) and value > 0)):
            raise ValueError(f"{name} = {value!r}: must be a finite number > 0")
    sim = Simulation(packing, eta=0.0, dt=dt)
    _, ok, _ = sim.minimize(force_tol, time_max)
    if not ok:
        from .observables import net_forces
        F = net_forces(sim.packing())
        raise EngineError(f"relax: not converged after {time_max} tau of FIRE (max force "
                          f"{np.sqrt((F * F).sum(1).max()):.3g} > {force_tol:g})",
                          phi=round(packing.phi, 6))
    return sim.packing().with_(velocities=None)


def run(spec, **options):
    """One protocol run -> xarray.Dataset (see ``engine.driver.run``)."""
    from .driver import run as _run
    return _run(spec, **options)


__all__ = ["Checkpoint", "EnergyDriftWarning", "EngineError", "Packing", "RunSpec", "bond_order", "bulk_modulus", "contacts", "from_koeze",
           "hessian", "lattice_packing", "pair_distribution", "pair_energy", "pair_force",
           "potential_energy", "pressure", "random_packing", "relax", "run", "shear_modulus",
           "shear_stress", "snapshot_packing", "stiffness_sign", "stress_tensor", "to_koeze", "vdos"]
