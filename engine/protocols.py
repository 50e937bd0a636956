"""The seed's compression/decompression protocols, as sequences of (relax, measure) states.

phi protocol (seed main text, Supplemental 'Details of numerical simulations'): states at
phi_k = phi_initial + k dphi up to phi_max (compression), then phi_max - k dphi down to phi_min
(decompression), each branch ending on its bound (the last step shorter where dphi does not
divide it; until 2026-12-21 decompression stopped at the last whole step). Each step rescales
L and the positions affinely, relaxes, and measures. Decompression stops early once the
packing has had no non-rattler contact network for ``stop_after_unjammed`` consecutive states
(DESIGN.md: a decision the seed leaves open).

pressure protocol (seed Supplemental, 'Scaling plot from pressure-controlled simulations'):
targets p_k = k dp up to p_max, then back down to p_min (each branch ends on its bound, the
last step shorter where dp does not divide it; as for phi, until 2026-12-21 decompression
stopped short of p_min). At each target the SLLOD box-rate terms run with edot =
(p - p_target)/A (the stable sign: the box shrinks while p < p_target; the seed prints the
opposite sign, which runs away), clipped to ``edot_max`` so that the affine move of a step
stays within skin/10 (``edot_limit``). While nothing interacts and nothing moves the dynamics
is a pure affine shrink at the constant rate -p_target/A, advanced exactly in whole steps up to
the step before first contact. At a negative target the run ends (``engine.driver.run``,
attribute ``ended_by = "tensile_failure"``) at the first state whose network of interacting
pairs does not wrap the box (``observables.percolates``): nothing then holds the tension, and
the box would expand at edot_max for every target left (until 2026-12-21 it did).
"""

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import integrate as ig
from .errors import EngineError
from .observables import net_forces, potential_energy, stress_tensor

PHI_DECIMALS = 10  # phi grids are rounded so that runs with the same dphi share their values
LADDER_SNAP = 1e-3  # a branch ends on its bound, or within this fraction of dphi (dp) of it


def _ladder(start, stop, step):
    """start, start + step, ... up to stop (or down, step < 0), with stop itself appended where
    the last whole step ends more than LADDER_SNAP of a step short of it (the last step then
    shorter), so that no two states fall within the grid's rounding of each other."""
    k = int(np.floor((stop - start) / step + 1e-9))
    out = start + step * np.arange(k + 1)
    # (and beyond the phi grid's rounding, and the catalog's 12 digits of p_target)
    tol = max(LADDER_SNAP * abs(step), 10.0**-PHI_DECIMALS, 1e-10 * abs(stop))
    if abs(stop - out[-1]) > tol:
        out = np.append(out, stop)
    return out


def phi_grid(phi_initial, phi_max, phi_min, dphi):
    """(compression, decompression) packing fractions of the phi protocol: phi_initial to
    phi_max, then down to phi_min, in steps of dphi (each branch ends on its bound)."""
    comp = _ladder(phi_initial, phi_max, dphi)
    decomp = _ladder(phi_max, phi_min, -dphi)[1:]
    return np.round(comp, PHI_DECIMALS), np.round(decomp, PHI_DECIMALS)


def pressure_targets(dp, p_max, p_min):
    """(compression, decompression) targets of the pressure protocol: dp to p_max, then down to
    p_min, in steps of dp (each branch ends on its bound)."""
    return _ladder(0.0, p_max, dp)[1:], _ladder(p_max, p_min, -dp)[1:]


@dataclass
class Step:
    """One protocol state to visit."""
    branch: str
    phi: float = np.nan
    p_target: float = np.nan


def plan(spec):
    """The list of Steps of a run (stop_after_unjammed may end decompression earlier)."""
    if spec.protocol == "phi":
        ph = spec.phi
        comp, decomp = phi_grid(ph.phi_initial, ph.phi_max, ph.phi_min, ph.dphi)
        return ([Step("compression", phi=float(p)) for p in comp]
                + [Step("decompression", phi=float(p)) for p in decomp])
    pr = spec.pressure
    p_min = pr.dp if pr.p_min is None else pr.p_min
    up, down = pressure_targets(pr.dp, pr.p_max, p_min)
    return ([Step("compression", p_target=float(p)) for p in up]
            + [Step("decompression", p_target=float(p)) for p in down])


def edot_limit(sim):
    """Box strain rate whose affine move per step is skin/20 at |x| = L sqrt(3)/2 from the origin
    the box scales about; at most skin/10 for positions in [0, L)^3 (particles drift outside it
    between rebuilds only by less than the skin). Pairs' separations change by far less, edot dt
    r_list, which the list's drift bound counts."""
    return sim.skin / (20.0 * sim.dt * sim.L * np.sqrt(3.0) / 2.0)


def affine_shrink_to_contact(sim, rate, nsteps):
    """Exact affine shrink while nothing interacts and nothing moves (pressure protocol).

    Each step multiplies positions and L by (1 + rate dt), rate < 0. Returns the whole steps
    advanced: as many as possible (<= nsteps) with every pair still at r >= ell_c.
    """
    x = sim.packing().positions  # wrapped (the kernels leave them unwrapped between rebuilds)
    tree = cKDTree(x, boxsize=sim.L * (1 + 1e-15))
    dist, _ = tree.query(x, k=2)
    r_min = float(dist[:, 1].min())
    step = 1.0 + rate * sim.dt
    if not 0.0 < step < 1.0:  # (a rate too small to change L in a step: no shortcut)
        return 0
    k = int(np.floor(np.log(1.0 / r_min) / np.log(step) * (1 - 1e-9)))  # r_min * step^k >= 1
    k = max(0, min(k, nsteps))
    if k:
        lam = step**k
        sim.x *= lam
        sim.box[ig.B_L] *= lam
        sim.box[ig.B_T] += k * sim.dt
        sim.rebuild()
    return k


def relax_at_pressure(sim, p_target, spec):
    """Relax under the barostat for T_P = relax.time (fixed), or (converged) until at rest at
    the target: max |F_i| < force_tol, kinetic energy per particle < ke_tol and |p - p_target|
    < pressure_tol. As in ``Simulation.relax``, a converged-mode state that is not a solid at
    T_P (a moving gas, with or without rigid clusters, ``observables.Contacts.solid``) ends
    there, unconverged; a solid goes on to relax.time_max (default 10 T_P) while it stays one
    (checked every 500 steps). (Until 2026-12-21 a gas went on to time_max too: under the
    barostat that is ten times the compression per target.) Returns a Relaxation."""
    from .simulation import Relaxation
    rx, pr = spec.relax, spec.pressure
    converged_mode = rx.mode == "converged"
    ke_tol = rx.force_tol**2 if rx.ke_tol is None else rx.ke_tol
    total = (rx.time_max or 10 * rx.time) if converged_mode else rx.time
    nsteps = int(round(total / sim.dt))
    # T_P first; past it only a solid goes on (to time_max), as in ``Simulation.relax``
    t_p = min(int(round(rx.time / sim.dt)), nsteps)
    done = skipped = 0
    conv = False
    try:
        while done + skipped < nsteps:
            if done + skipped >= t_p and not sim.solid():
                break  # a gas, or unjammed since: not prolonged (time under the barostat
                #        is compression)
            left = (t_p if done + skipped < t_p else nsteps) - done - skipped
            sim._forces_now()
            if sim.out[ig.O_NINTER] == 0 and not np.any(sim.v):
                rate = max(-p_target / pr.A, -edot_limit(sim)) if p_target > 0 else 0.0
                if rate == 0.0:
                    skipped += left
                    break
                k = affine_shrink_to_contact(sim, rate, left)
                skipped += k
                if k < left:
                    n, _, c = sim.advance(1, barostat=(p_target, pr.A, edot_limit(sim),
                                                       pr.pressure_tol))
                    done += n
                continue
            chunk = min(left, 500)
            ftol = rx.force_tol if converged_mode else 0.0
            if converged_mode:
                sim.update_kemask()
            n, s, c = sim.advance(chunk, barostat=(p_target, pr.A, edot_limit(sim),
                                                   pr.pressure_tol),
                                  ftol=ftol, ketol=ke_tol, check_every=10)
            done, skipped = done + n, skipped + s
            if c:
                conv = True
                break
    except EngineError as e:  # ``advance`` counts the steps of its call: count the state's
        raise e.at(step=done + skipped + (e.step or 0)) from e
    sim.kemask[:] = 1.0
    sim._forces_now()
    p_now = measure_pressure(sim)
    if not converged_mode:
        conv = sim.is_at_rest(rx.force_tol, ke_tol) and abs(p_now - p_target) < pr.pressure_tol
    return Relaxation((done + skipped) * sim.dt, done, skipped, conv,
                      float(np.sqrt(sim.out[ig.O_MAXF2])), float(sim.out[ig.O_KE] / sim.N))


def box_rate(sim):
    """The barostat's box strain rate edot, as the next step's damping takes it (out[O_EDOT]).
    The lab-frame velocities of a state under the barostat include the box flow edot r, so its
    pressure does too (``measure_state``): the pressure the barostat holds at p_target."""
    return float(sim.out[ig.O_EDOT])


def measure_pressure(sim):
    pk = sim.packing()
    return float(np.trace(stress_tensor(pk, kinetic=True, eta=sim.eta, edot=box_rate(sim))) / 3.0)


def measure_state(sim, eta, edot=0.0):
    """The per-state observables of the run dataset (DESIGN.md 'Run dataset'); ``edot``: the
    box strain rate of a state under the barostat (``box_rate``), in the damping's lab-frame
    velocities. (Until 2026-12-21 the pressure protocol's p left that term out: off by
    -eta edot sum_{r<d} r^2 / 3V, a tenth of p - p_target at an unconverged state.)"""
    pk = sim.packing()
    pairs = sim.pairs()
    T = stress_tensor(pk, kinetic=True, eta=eta, edot=edot, pairs=pairs)
    c = sim.contacts()  # contacts(pk, pairs), computed once per state
    F = net_forces(pk, pairs)
    return pk, c, {
        "p": float(np.trace(T) / 3.0),
        "sigma_xy": float(-T[0, 1]),
        "Z": c.Z,
        "n_rattlers": c.n_rattlers,
        "n_contacts": int(c.pairs.shape[0]),
        "psi": c.psi,
        "energy": potential_energy(pk, pairs) / pk.N,
        "kinetic_energy": 0.5 * float(np.sum(pk.velocities**2)) / pk.N,
        "max_force": float(np.sqrt(np.max(np.einsum("ij,ij->i", F, F)))),
        "L": pk.L,
    }


def selected(sel, step, dphi):
    """Is this state one of those a StateSelection asks for (phi within dphi/2 on its branch)?"""
    if not sel.phi or sel.branch not in (step.branch, "both"):
        return False
    return any(abs(step.phi - p) <= 0.5 * dphi + 1e-12 for p in sel.phi)


class Clock:
    """Wall time of one state."""

    def __init__(self):
        self.t0 = time.perf_counter()

    def __call__(self):
        return time.perf_counter() - self.t0
