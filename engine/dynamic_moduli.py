"""Shear modulus by deforming the packing: the seed's oscillatory protocol and quasistatic steps.

Both methods work on a copy of the packing (the input is never mutated) and return an
``elasticity.Modulus``. Their ``residual`` is a method-specific quality figure (documented below);
``Modulus.info`` holds the other measured numbers.

``oscillatory`` (seed Supplemental, Eq. Shear and the storage-modulus formula): SLLOD under
Lees–Edwards boundaries with shear rate gdot(t) = gamma0 Omega cos(Omega t) for ``cycles`` cycles
from t = 0, so gamma(t) = gamma0 sin(Omega t); the storage and loss moduli come from the last cycle,

    G' = (Omega/pi) int_last sigma(t) sin(Omega t) / gamma0 dt,
    G'' = (Omega/pi) int_last sigma(t) cos(Omega t) / gamma0 dt,

with sigma = sigma_xy the full stress of the seed (kinetic term with peculiar velocities plus the
virial of the elastic *and* damping pair forces; the damping force uses the lab-frame relative
velocity v_i - v_j + gdot y_ij e_x, as the integrator does). sigma is sampled every
``sample_every`` steps by a small Numba kernel on the simulation's own neighbour list and
integrated with the trapezoid rule on the sample times. The residual stress of a finite packing
(often larger than gamma0 G) integrates to zero over an exact cycle; the sampled window is a
whole number of steps, within dt of a cycle, so sigma's mean over the window is subtracted
first (identical to the seed's formula for an exact cycle, and free of the window error).
``value`` = G', ``residual`` = |G''/G'| (the loss tangent: it vanishes in the quasistatic limit
Omega -> 0 and measures how far from it the measurement is).
Cost: cycles 2 pi / (Omega dt) MD steps; the seed's Omega = 1e-4, dt = 0.05, four cycles are
5.0e6 steps (1.26e6 per cycle; ~80 s at N = 200 on one core).

``quasistatic``: affine simple-shear steps x -> x + gamma y (positions and the Lees–Edwards
strain) of -gamma0, 0 and +gamma0 from the input, each relaxed at fixed strain with damped
dynamics to max |F_i| < force_tol (and kinetic energy per particle < force_tol), then the
central difference G = [sigma(+gamma0) - sigma(-gamma0)] / (2 gamma0) of the static sigma_xy.
``residual`` = |sigma(+) - 2 sigma(0) + sigma(-)| / |sigma(+) - sigma(-)|, the curvature of the
stress-strain curve relative to its slope: ~gamma0 for a linear response, O(1) when a contact
change or a plastic event happened inside the strain window. ``affine`` is the same central
difference before relaxation.

The relaxation at fixed strain integrates with the Lees–Edwards (sheared) kernel at zero shear
rate: ``Simulation.relax`` and ``engine.relax`` pick the unsheared kernel, which ignores the
strain's image offset, so they must not be used on a strained packing.
"""

import numpy as np
from numba import njit

from . import integrate as ig
from .box import le_offset, min_image, wrap
from .elasticity import Modulus
from .errors import EngineError
from .observables import shear_stress
from .simulation import Simulation

METHODS = ("oscillatory", "quasistatic")
OSC_MIN_STEPS_PER_CYCLE = 8   # an oscillatory cycle spans at least this many steps
QS_MIN_STRAIN_PER_FTOL = 100  # quasistatic: gamma0 >= this * force_tol (check_quasistatic_strain)


def check_quasistatic_strain(gamma0, force_tol, names=("gamma0", "force_tol")):
    """ValueError unless gamma0 >= QS_MIN_STRAIN_PER_FTOL force_tol: a smaller strain leaves the
    strained packings within force_tol of rest, and G comes out as the affine modulus.
    ``names``: how the message calls the two (RunSpec: its fields)."""
    if gamma0 < QS_MIN_STRAIN_PER_FTOL * force_tol:
        raise ValueError(f"{names[0]} = {gamma0!r}: the quasistatic method needs {names[0]} >= "
                         f"{QS_MIN_STRAIN_PER_FTOL} {names[1]} = "
                         f"{QS_MIN_STRAIN_PER_FTOL * force_tol:g} (below it the strained packings "
                         "start within force_tol of rest, and G comes out as the affine modulus)")


OPTIONS = ("gamma0", "omega", "cycles", "eta", "dt", "force_tol", "sample_every", "time_max")
"""The options of ``measure``: the union of both methods' (each ignores the other's)."""


def check_options(options):
    """ValueError naming any option that is not one of OPTIONS (a misspelling would otherwise
    measure at the default)."""
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"{', '.join(unknown)}: not an option of the oscillatory or quasistatic "
                         f"method (options: {', '.join(OPTIONS)})")


def measure(packing, method, *, gamma0=1e-4, omega=1e-4, cycles=4, eta=1.0, dt=0.05,
            force_tol=1e-10, sample_every=None, time_max=1e5):
    """G of ``packing`` by ``method`` ("oscillatory" or "quasistatic"); see module docstring.

    ``gamma0`` strain amplitude (both methods), ``omega``, ``cycles`` the oscillation,
    ``eta``, ``dt`` the dynamics, ``force_tol`` the quasistatic relaxation criterion and
    ``time_max`` its time limit per relaxation. ``sample_every`` (oscillatory) the steps between
    stress samples (default: at most 10, and at least 1000 samples per cycle). Each method
    ignores the other's options (the protocol passes the union, OPTIONS).
    Raises ValueError on bad input, EngineError on numerical failure.
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r}: must be one of {METHODS}")
    for name, v in (("gamma0", gamma0), ("eta", eta), ("dt", dt)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v!r}: must be a finite number > 0")
    if method == "oscillatory":
        if not (np.isfinite(omega) and omega > 0):
            raise ValueError(f"omega = {omega!r}: must be a finite number > 0")
        if not (isinstance(cycles, (int, np.integer)) and cycles >= 1):
            raise ValueError(f"cycles = {cycles!r}: must be an integer >= 1")
        return oscillatory(packing, gamma0=gamma0, omega=omega, cycles=int(cycles), eta=eta,
                           dt=dt, sample_every=sample_every)
    if not (np.isfinite(force_tol) and force_tol > 0):
        raise ValueError(f"force_tol = {force_tol!r}: must be a finite number > 0")
    check_quasistatic_strain(gamma0, force_tol)
    return quasistatic(packing, gamma0=gamma0, eta=eta, dt=dt, force_tol=force_tol,
                       time_max=time_max)


# --- oscillatory -------------------------------------------------------------------------------

@njit(cache=True)
def _sigma_xy(x, v, start, nbr, L, gamma, alpha, eta, gdot):
    """sigma_xy = -(1/V)[sum_i v_ix v_iy + sum_<ij> x_ij F_ij,y] with the damping force at gdot."""
    off = le_offset(L, gamma)
    d = 1.0 - alpha
    sig = 1.0 - 2.0 * alpha
    txy = 0.0
    for i in range(x.shape[0]):
        txy += v[i, 0] * v[i, 1]
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            dx, dy, dz = min_image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], L, off)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 >= 1.0:
                continue
            r = np.sqrt(r2)
            f = sig - r if r < d else r - 1.0
            if eta > 0.0 and r < d:
                rvx = v[i, 0] - v[j, 0] + gdot * dy
                rvy = v[i, 1] - v[j, 1]
                rvz = v[i, 2] - v[j, 2]
                f -= eta * (rvx * dx + rvy * dy + rvz * dz) / r
            txy += dx * f * dy / r
    return -txy / (L * L * L)


def _sample(sim, gamma0, omega, eta):
    t = sim.box[ig.B_T]
    gdot = gamma0 * omega * np.cos(omega * t)
    return t, _sigma_xy(sim.x, sim.v, sim.start, sim.nbr, sim.L, sim.gamma, sim.alpha, eta, gdot)


def _integrands(t, s, omega):
    sn, cs = np.sin(omega * t), np.cos(omega * t)
    return np.array([1.0, s, sn, cs, s * sn, s * cs])


def oscillatory(packing, *, gamma0, omega, cycles, eta, dt, sample_every=None):
    """The seed's oscillatory storage modulus (module docstring)."""
    sim = Simulation(packing, eta=eta, dt=dt)
    sim.box[ig.B_T] = 0.0
    period = 2.0 * np.pi / omega
    n_total = int(round(cycles * period / dt))
    n_last = int(round(period / dt))
    if n_last < OSC_MIN_STEPS_PER_CYCLE:
        raise ValueError(f"omega = {omega}: a cycle must span at least {OSC_MIN_STEPS_PER_CYCLE} "
                         f"steps of dt = {dt}")
    k = sample_every if sample_every is not None else max(1, min(10, n_last // 1000))
    if not (isinstance(k, (int, np.integer)) and k >= 1):
        raise ValueError(f"sample_every = {sample_every!r}: must be an integer >= 1")
    gdot0 = gamma0 * omega
    sim.advance(n_total - n_last, gdot=gdot0, omega=omega, sheared=True)
    t_prev, s_prev = _sample(sim, gamma0, omega, eta)
    acc = np.zeros(6)  # trapezoid integrals of 1, sigma, sin, cos, sigma sin, sigma cos
    done = 0
    while done < n_last:
        n = min(k, n_last - done)
        sim.advance(n, gdot=gdot0, omega=omega, sheared=True)
        done += n
        t, s = _sample(sim, gamma0, omega, eta)
        acc += 0.5 * (t - t_prev) * (_integrands(t_prev, s_prev, omega) + _integrands(t, s, omega))
        t_prev, s_prev = t, s
    one, i_sig, i_s, i_c, i_sig_s, i_sig_c = acc
    mean = i_sig / one
    g_storage = omega / np.pi * (i_sig_s - mean * i_s) / gamma0
    g_loss = omega / np.pi * (i_sig_c - mean * i_c) / gamma0
    if not (np.isfinite(g_storage) and np.isfinite(g_loss)):
        raise EngineError("oscillatory G: non-finite stress integral")
    # (exactly 0 where no pair interacted in the cycles, a gas: G = 0 as the other methods give
    # it, the loss tangent infinite)
    tan_delta = abs(g_loss / g_storage) if g_storage != 0 else np.inf
    aff = _affine_from_stress(packing, gamma0)
    return Modulus(float(g_storage), float(tan_delta), aff, "oscillatory",
                   info={"loss_modulus": float(g_loss), "steps": n_total,
                         "sample_every": int(k), "omega": float(omega),
                         "gamma0": float(gamma0), "cycles": int(cycles)})


# --- quasistatic -------------------------------------------------------------------------------

def sheared_copy(packing, dgamma):
    """The affine simple shear x -> x + dgamma y of positions and Lees–Edwards strain (a copy)."""
    x = packing.positions.copy()
    x[:, 0] += dgamma * x[:, 1]
    g = packing.strain + dgamma
    wrap(x, packing.L, le_offset(packing.L, g))
    return packing.with_(positions=x, strain=g)


def relax_at_strain(packing, force_tol, *, eta=1.0, dt=0.05, time_max=1e5, ke_tol=None):
    """Damped relaxation at fixed box and fixed Lees–Edwards strain (module docstring).

    Converged when max |F_i| < force_tol and the kinetic energy per particle < ``ke_tol``
    (default force_tol). F includes the damping force, so the force criterion already holds the
    contact network at rest; the kinetic criterion is loose on purpose: a rattler in free flight
    inside its cage feels no force and no damping and can take ~gap/v to stop, while it does not
    change sigma_xy.
    """
    sim = Simulation(packing.with_(velocities=None), eta=eta, dt=dt)
    ke = force_tol if ke_tol is None else ke_tol
    nsteps = int(round(time_max / dt))
    _, _, conv = sim.advance(nsteps, gdot=0.0, sheared=True, ftol=force_tol, ketol=ke,
                             check_every=10)
    if not conv:
        raise EngineError(f"quasistatic G: relaxation at strain {packing.strain:.3g} not "
                          f"converged after {time_max} tau (force_tol {force_tol:g})",
                          phi=round(packing.phi, 6))
    return sim.packing().with_(velocities=None)


def _affine_from_stress(packing, gamma0):
    rest = packing.with_(velocities=None)
    sp, sm = shear_stress(sheared_copy(rest, gamma0)), shear_stress(sheared_copy(rest, -gamma0))
    return float((sp - sm) / (2.0 * gamma0))


def quasistatic(packing, *, gamma0, eta, dt, force_tol, time_max=1e5):
    """Central difference of sigma_xy over relaxed strain steps +-gamma0 (module docstring)."""
    rest = packing.with_(velocities=None)
    sig = {}
    for s in (-1, 0, 1):
        pk = relax_at_strain(sheared_copy(rest, s * gamma0), force_tol, eta=eta, dt=dt,
                             time_max=time_max)
        sig[s] = shear_stress(pk)
    slope = sig[1] - sig[-1]
    G = slope / (2.0 * gamma0)
    curv = abs(sig[1] - 2.0 * sig[0] + sig[-1])
    residual = curv / abs(slope) if slope != 0 else (0.0 if curv == 0 else np.inf)
    if not (np.isfinite(G) and np.isfinite(residual)):
        raise EngineError("quasistatic G: non-finite result")
    return Modulus(float(G), float(residual), _affine_from_stress(rest, gamma0), "quasistatic",
                   info={"sigma_minus": sig[-1], "sigma_0": sig[0], "sigma_plus": sig[1],
                         "gamma0": float(gamma0), "force_tol": float(force_tol)})
