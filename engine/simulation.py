"""A running DEM simulation: the mutable state, its neighbour list and how to advance it.

``Simulation`` owns the arrays the kernels work on and exposes a few operations (advance for a
time, relax, rescale, shear) from which the protocols are composed. It chooses the specialised
kernel for the effects in use and applies the exact shortcuts: free flight when no pair
interacts (whole steps x += k dt v, see ``integrate.free_flight_steps``) and no integration at all
when nothing moves and nothing interacts.
"""

import time
from dataclasses import dataclass

import numpy as np

from . import integrate as ig
from . import neighbours
from .box import le_offset, min_image_array, wrap
import warnings

from .errors import EnergyDriftWarning, EngineError
from .packing import Packing, box_length

DEFAULT_SKIN = 0.1  # measured: 0.1 gives 24% more atom-steps/s than 0.2 at phi = 0.66 (docs/benchmarks.md)
MONITOR_EVERY = 2000   # steps between energy-drift checks of undriven runs
DRIFT_TOL = 1e-4       # allowed growth of U + K between checks, relative to max(|U + K|, 1e-12 N)
# The first kernel call of at least PAUSE_ATOM_STEPS atom-steps in an ``advance()`` starts with a
# PAUSE_S sleep. Measured on the project's Xeon VM (benchmarks/pause_before_kernel.py,
# docs/benchmarks.md): a long kernel call that starts straight after the caller's Python work
# (rescale, measurements) runs slower for its whole length than one that starts after the thread
# slept >= 1 ms; a likely cause is the host placing a waking vCPU on an idle core. The pause costs
# no CPU and PAUSE_S of wall. Only the first call of an advance() pauses: the later ones follow
# the engine's own list work, and on the AMD EPYC VM a pause before each of them (a moving gas
# rebuilds its list every ~170 steps) lowered no call's CPU time and cost a fifth of the gas's
# wall time per state (docs/benchmarks.md, the pause tables).
PAUSE_ATOM_STEPS = 500_000
PAUSE_S = 0.002


def pause_before(atom_steps):
    """Sleep PAUSE_S before a kernel call of ``atom_steps`` >= PAUSE_ATOM_STEPS (see above);
    returns whether it slept."""
    if PAUSE_S > 0 and atom_steps >= PAUSE_ATOM_STEPS:
        time.sleep(PAUSE_S)
        return True
    return False


def max_stable_dt(eta, m=1.0, k=1.0, lam_max=16.0):
    """Stability bound of damped leapfrog, lam dt^2 + 2 c dt < 4, for the stiffest mode.

    For x'' = -lam x - c x' with the damping taken at the half step, the amplification matrix is
    stable iff c dt < 2 and lam dt^2 + 2 c dt < 4 (Jury criterion). We bound the stiffest mode of a
    dense monodisperse packing by lam_max = 16 k/m and its damping rate by c = 16 eta/m.
    """
    lam, c = lam_max * k / m, lam_max * eta / m
    if lam == 0:
        return 2.0 / c
    return (-2 * c + np.sqrt(4 * c * c + 16 * lam)) / (2 * lam)


# FIRE's largest step: 8 MD steps (a smaller dt asks for a finer path, as for the violent
# collapse of strong cohesion), at most 0.8 of the bound 2 / sqrt(lam_max) = max_stable_dt(0) of
# FIRE's undamped semi-implicit Euler steps. The earlier 4 dt needed more FIRE steps per
# protocol state at dt = 0.05; 10 dt, at the bound itself, gained little more.
FIRE_DT_MAX, FIRE_DT_MAX_STEPS = 0.8 * max_stable_dt(0.0), 8.0
# FIRE and the unsheared, unrated MD kernels work on a list cut from the Verlet list: its pairs
# within 1 + INNER_SKIN (``neighbours.sublist``; a two-level list, like GROMACS's dynamic
# pruning). The kernels skip pairs beyond the cutoff without arithmetic, so the forces are the
# same bit for bit, but they visit about 15 % fewer pairs in a packing (docs/benchmarks.md,
# "Where the time goes"). A new sub-list is cut when the particles moved half its skin (about
# a step's cost), the Verlet list rebuilt when what is left of its skin falls below half of
# INNER_SKIN. MD uses the sub-list only where it drops at least INNER_MIN_DROP pairs per
# particle: in a moving gas the few listed pairs cost little and the calls would end sooner.
# And an advance() stops cutting sub-lists once one lasted fewer than INNER_MIN_STEPS steps
# (particles moving fast, as in a flowing or vibrating packing): each cut costs about a step.
INNER_SKIN = 0.03
INNER_MIN_DROP = 0.25
INNER_MIN_STEPS = 100
# a kernel call on the sub-list ended because the particles moved half its skin: cut a new one
RECUT = -1


# FIRE-first (``Simulation.relax``) only for small steps from a minimum: |d ln L| <= 2e-3 is
# dphi / phi <= 6e-3, which takes the seed's dphi = 1e-4 and the quick sweeps' 1e-3 everywhere
# above phi = 0.17; a packing handed over is at rest if max |F_i| < AT_REST_FORCE and its
# kinetic energy per particle < AT_REST_FORCE^2 (the converged mode's default ke_tol).
FIRE_FIRST_MAX_STRAIN = 2e-3
# ... and for a packing that is not a solid, whose bonds must not change (``_fire_first``),
# |d ln L| <= 1e-2: the seed's dphi = 1e-4 from phi = 0.0033, the quick sweeps' 1e-3 from 0.033
FIRE_FIRST_MAX_STRAIN_GAS = 1e-2
AT_REST_FORCE = 1e-6
PREDICT_MAX_RATIO = 2.0  # the predictor (``Simulation._fire_first``) only between similar steps


@dataclass
class Relaxation:
    """What one relaxation did: time used, steps integrated, steps skipped, whether converged."""
    time: float
    steps: int
    skipped: int
    converged: bool
    max_force: float
    kinetic_energy: float


class Simulation:
    def __init__(self, packing, *, eta=1.0, dt=0.05, skin=DEFAULT_SKIN, run_id=None,
                 shortcuts=True, specialise=True, check_dt=True):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r}: must be a finite number > 0")
        if check_dt and dt >= max_stable_dt(eta):
            raise ValueError(f"dt = {dt}: must be in (0, {max_stable_dt(eta):.4f}) for eta = "
                             f"{eta} (leapfrog stability bound; check_dt=False to override)")
        self.alpha = packing.alpha
        self.eta, self.dt, self.skin = float(eta), float(dt), float(skin)
        self._memo = {}  # per-state pairs and contacts (``_per_state``)
        self.r_list = 1.0 + self.skin
        self.x = packing.positions.copy()
        self.v = packing.velocities.copy()
        self.F = np.zeros_like(self.x)
        self.disp = np.zeros_like(self.x)
        self.box = np.zeros(5)
        self.box[ig.B_L], self.box[ig.B_GAMMA] = packing.L, packing.strain
        self.out = np.zeros(ig.NOUT)
        self.kemask = np.ones(self.x.shape[0])
        self.run_id, self.shortcuts, self.specialise = run_id, shortcuts, specialise
        self.phi_label = None  # the protocol's nominal phi, for error messages
        self.fire_first_restored = 0  # relaxations where FIRE-first was undone (``relax``)
        self._inner_ok = True  # (``_call``, INNER_MIN_STEPS)
        self._sub_used = True  # whether MD's last cut gave a sub-list (``_cut``)
        self._pad = None  # (N, 4) arrays of the padded kernels (``_padded``)
        self.rebuild()
        # at a minimum (``relax``, fire_first): handed over at rest, or the last relaxation
        # converged; ``strain_since_rest`` sums |d ln L| of the rescales since then
        self.at_rest = bool(0.5 * np.sum(self.v * self.v) < AT_REST_FORCE**2 * self.N
                            and self._elastic_max_force() < AT_REST_FORCE)
        self.strain_since_rest = self.dlnL_since_rest = 0.0
        self._response = None  # (non-affine displacement, d ln L) of the last FIRE-first step
        self._rest_pairs = self._pair_keys() if self.at_rest else None

    # --- state -------------------------------------------------------------------------------
    def resume_state(self):
        """What a checkpoint must carry beside the positions, velocities and box for a resumed
        run to be bitwise the uninterrupted one (``engine.driver``), as numpy arrays:

        - the relaxation bookkeeping that outlives a state (``relax``, FIRE-first): at rest or
          not, the strain since, the predictor and the interacting pairs at rest, and the
          kernels' ``out`` array, whose box rate the barostat starts the next call from.
          Without them a resumed run would start its first state without the predictor (phi
          protocol, FIRE-first) or at zero box rate (pressure protocol);
        - the Verlet list, its boundary split and the moves since it was built (``list_*``,
          ``disp``). The list is rebuilt only when the moves and the box change since the
          build call for it, not at every state; a resumed run with a list of its own would sum
          the pairs in another order.
        """
        u, dlnl = self._response if self._response is not None else (np.zeros((0, 3)), 0.0)
        keys = self._rest_pairs if self._rest_pairs is not None else np.zeros(0, np.int64)
        return {"at_rest": np.array(self.at_rest), "strain_since_rest": np.array(
                    self.strain_since_rest), "dlnL_since_rest": np.array(self.dlnL_since_rest),
                "has_response": np.array(self._response is not None), "response_u": u,
                "response_dlnL": np.array(dlnl), "has_rest_pairs": np.array(
                    self._rest_pairs is not None), "rest_pairs": keys,
                "fire_first_restored": np.array(self.fire_first_restored),
                "out": self.out.copy(),  # the barostat's box rate carries over (O_EDOT)
                "list_start": self.start, "list_nbr": self.nbr, "list_mid": self.mid,
                "list_raw_valid": np.array(self.raw_valid), "disp": self.disp.copy()}

    def set_resume_state(self, state):
        """Restore what ``resume_state`` returned (after the positions, velocities and box; the
        box array holds the box of the list's build). A state without the list (a checkpoint
        from before it was saved) gets a new list."""
        self.at_rest = bool(state["at_rest"])
        self.strain_since_rest = float(state["strain_since_rest"])
        self.dlnL_since_rest = float(state["dlnL_since_rest"])
        self._response = ((np.array(state["response_u"], dtype=float),
                           float(state["response_dlnL"])) if bool(state["has_response"])
                          else None)
        self._rest_pairs = (np.array(state["rest_pairs"], dtype=np.int64)
                            if bool(state["has_rest_pairs"]) else None)
        self.fire_first_restored = int(state["fire_first_restored"])
        if "out" in state:
            self.out[:] = state["out"]
        if "list_start" in state:
            self.start = np.array(state["list_start"], dtype=np.int64)
            self.nbr = np.array(state["list_nbr"], dtype=np.int64)
            self.mid = np.array(state["list_mid"], dtype=np.int64)
            self.raw_valid = bool(state["list_raw_valid"])
            self.disp[:] = state["disp"]
            self._memo.clear()  # (``_per_state``: its key does not see a restored list)
        else:
            self.rebuild()

    @property
    def L(self):
        return self.box[ig.B_L]

    @property
    def gamma(self):
        return self.box[ig.B_GAMMA]

    @property
    def N(self):
        return self.x.shape[0]

    @property
    def phi(self):
        return self.N * np.pi * (1.0 - self.alpha) ** 3 / (6.0 * self.L**3)

    def packing(self):
        """The current state as a Packing, positions wrapped into the box (between list rebuilds
        the unsheared kernels leave them unwrapped, see ``rebuild``)."""
        x = self.x.copy()
        wrap(x, self.L, le_offset(self.L, self.gamma))
        return Packing(x, float(self.L), self.alpha, float(self.gamma), self.v.copy())

    def rebuild(self):
        """Rebuild the Verlet list from the current positions (and reset the drift bookkeeping).

        The positions are wrapped into the box here, and each row of the list is split into its
        interior and boundary pairs (``neighbours.split_rows``, ``self.mid``): until the next
        rebuild the unsheared kernels leave the positions unwrapped and take the minimum image
        of boundary pairs only. The Lees–Edwards kernel wraps at every step and takes it for
        every pair; after it, ``raw_valid`` is False and the next unsheared call rebuilds first.
        """
        if not (np.all(np.isfinite(self.x)) and np.isfinite(self.L)):
            raise EngineError("non-finite positions: the integration blew up", phi=self.phi_label,
                              run_id=self.run_id)
        wrap(self.x, self.L, le_offset(self.L, self.gamma))
        try:
            self.start, self.nbr = neighbours.build(self.x, self.L, self.gamma, self.r_list)
        except ValueError as e:  # the box shrank below what the minimum image allows
            raise EngineError(str(e), phi=self.phi_label or round(float(self.phi), 6),
                              run_id=self.run_id) from None
        self.mid = neighbours.split_rows(self.x, self.start, self.nbr, self.L)
        self.raw_valid = True
        r2, i, j = neighbours.closest_listed_pair(self.x, self.start, self.nbr, self.L, self.gamma)
        if r2 == 0.0:
            raise ValueError(f"positions: particles {i} and {j} coincide (r = 0); the force "
                             "direction is undefined")
        self.disp[:] = 0.0
        self.box[ig.B_L0], self.box[ig.B_GAMMA0] = self.L, self.gamma
        self.n_builds = getattr(self, "n_builds", 0) + 1

    def rescale(self, phi):
        """Affine change of L and positions to packing fraction phi (seed protocol step)."""
        L = box_length(self.N, phi, self.alpha)
        neighbours.check_box(L, self.r_list)  # ValueError: this phi is too dense for N
        self.strain_since_rest += abs(np.log(L / self.L))
        self.dlnL_since_rest += np.log(L / self.L)
        self.x *= L / self.L
        self.box[ig.B_L] = L
        if neighbours.drift_bound(self._max_disp(), L, self.box[ig.B_L0], self.gamma,
                                  self.box[ig.B_GAMMA0], self.r_list) >= self.skin:
            self.rebuild()

    def _refresh_split(self, raw):
        """Rebuild first if a kernel about to take the interior pairs' raw differences (``raw``:
        the specialised unsheared MD kernels, and FIRE's forces in an unstrained box) would see
        positions that a wrapping kernel moved across the faces since the split (``rebuild``)."""
        if raw and not self.raw_valid:
            self.rebuild()

    def _max_disp(self):
        return float(np.sqrt(np.max(np.einsum("ij,ij->i", self.disp, self.disp))))

    def _kernel(self, sheared, rated, padded=False):
        if not self.specialise:  # (the general kernel has no padded variant; nor sub-lists)
            assert not padded, "padded: only the specialised kernels"
            return ig.kernel(True, True, True, True)
        return ig.kernel(self.alpha > 0, self.eta > 0, sheared, rated, padded)

    def _par(self, gdot=0.0, omega=0.0, p_target=0.0, A=1.0, edot_max=0.0, ftol=0.0, ketol=0.0):
        par = np.zeros(ig.NPAR)
        par[ig.P_ALPHA], par[ig.P_ETA], par[ig.P_DT] = self.alpha, self.eta, self.dt
        par[ig.P_GDOT], par[ig.P_OMEGA] = gdot, omega
        par[ig.P_PTARGET], par[ig.P_A], par[ig.P_EDOTMAX] = p_target, A, edot_max
        par[ig.P_FTOL], par[ig.P_KETOL] = ftol, ketol
        par[ig.P_SKIN], par[ig.P_RLIST], par[ig.P_LSKIN] = self.skin, self.r_list, self.skin
        return par

    # --- advancing ---------------------------------------------------------------------------
    def advance(self, nsteps, *, gdot=0.0, omega=0.0, barostat=None, ftol=0.0, ketol=0.0,
                check_every=0, sheared=None, on_chunk=None, kemask_rattlers=False):
        """Integrate up to ``nsteps`` steps; stop early when converged (if ftol > 0).

        ``barostat`` = (p_target, A, edot_max, p_tol) switches on the box-rate terms. ``on_chunk`` is
        called with the steps done after each kernel call. ``kemask_rattlers`` leaves the rattlers
        of a solid out of the at-rest kinetic-energy criterion (refreshed every chunk of
        ``MONITOR_EVERY`` steps, the energy-drift monitor's interval).
        Returns (steps integrated, steps skipped exactly, converged).
        """
        if sheared is None:  # a strained box needs the Lees–Edwards kernel even at gdot = 0
            sheared = gdot != 0.0 or le_offset(self.L, self.gamma) != 0.0
        self.at_rest = False  # any dynamics leaves the minimum (``relax`` sets it again)
        self._response = None
        rated = barostat is not None
        p_target, A, edot_max, ptol = barostat if rated else (0.0, 1.0, 0.0, 0.0)
        par = self._par(gdot, omega, p_target, A, edot_max, ftol, ketol)
        par[ig.P_PTOL] = ptol
        run = self._kernel(sheared, rated)
        raw_kernel = self.specialise and not sheared
        inner = raw_kernel and not rated  # the sub-list (``_call``)
        done = skipped = 0
        converged = False
        monitor = not sheared and not rated
        unchecked = 0  # steps since the last drift check (a call cut short by a rebuild is
        # not checked on its own: in a moving gas that would be every ~200 steps)
        try:
            self._refresh_split(raw_kernel)
            self._inner_ok = True
            self._pause_due = True  # before the first long kernel call (see PAUSE_S)
            energy = self.energy() if monitor else 0.0
            while done + skipped < nsteps:
                left = nsteps - done - skipped
                if monitor:
                    left = min(left, MONITOR_EVERY - unchecked)
                if kemask_rattlers:
                    self.update_kemask()  # rattlers may change as contacts form: refresh per chunk
                n, status = self._call(run, par, left, check_every if ftol > 0 else 0, inner)
                done += n
                if on_chunk is not None:
                    on_chunk(n)
                if status == ig.UNSTABLE:
                    raise EngineError(f"a particle moved more than half the skin "
                                      f"({self.skin:g} / 2) in one step of dt = {self.dt}: the "
                                      "integration is unstable, the step too long for the forces "
                                      "(leapfrog past its stability bound) or for a fast particle "
                                      "(a hot gas: a smaller dt or a larger engine.skin)",
                                      step=done + skipped,
                                      phi=self.phi_label or round(float(self.phi), 6),
                                      run_id=self.run_id)
                if status == ig.NONFINITE or not np.isfinite(self.box[ig.B_L]):
                    raise EngineError("non-finite force or velocity: the integration blew up "
                                      f"(dt = {self.dt} too large?)", step=done + skipped,
                                      phi=self.phi_label or round(float(self.phi), 6),
                                      run_id=self.run_id)
                unchecked += n
                if monitor and unchecked > 0 and (status not in (ig.REBUILD, RECUT)
                                                  or unchecked >= MONITOR_EVERY):
                    energy = self._check_drift(energy, done)
                    unchecked = 0
                if status == ig.CONVERGED:
                    if self._elastic_max_force() < ftol:
                        converged = True
                        break
                    # the damping force cancelled the elastic one (creep): not at rest; go on
                    n1, st = self._call(run, par, min(200, nsteps - done - skipped), 0, inner)
                    done += n1
                    if st == ig.REBUILD:
                        self.rebuild()
                if status == ig.REBUILD:
                    self.rebuild()
                elif status == ig.FREE:
                    left -= n  # (the call's n steps are done: free flight only for the rest)
                    if left <= 0:
                        continue
                    if not self.shortcuts:
                        # integrate one plain step so that the no-shortcut path makes progress
                        n1, st = self._call(run, par, 1, -1, inner)
                        done += n1
                        if st == ig.REBUILD:
                            self.rebuild()
                        continue
                    k = self._free_flight(left)
                    skipped += k
                    if ftol > 0 and np.all(self.v == 0.0):
                        converged = True  # nothing interacts and nothing moves: at rest for good
                        break
                    if k == 0:
                        # a contact is imminent: integrate a step (FREE is only reported when no
                        # pair interacts, so integrate with the check switched off)
                        n1, st = self._call(run, par, 1, -1, inner)
                        done += n1
                        if st == ig.REBUILD:
                            self.rebuild()
        except EngineError as e:  # raised below (a rebuild): say at which step of this call
            if e.step is not None:
                raise
            raise e.at(step=done + skipped) from e
        if kemask_rattlers:
            self.kemask[:] = 1.0
        if not raw_kernel:
            self.raw_valid = False  # the Lees–Edwards kernel wraps the positions (``rebuild``)
        return done, skipped, converged

    def _call(self, run, par, nsteps, check_every, inner=False):
        """One call of the step kernel ``run`` on this simulation's arrays: on the Verlet list,
        or (``inner``: the unsheared, unrated kernel of this run's effects) on the sub-list
        ``_cut`` gives, when it does, by that kernel's padded variant on (N, 4) copies of the
        arrays (``_padded``). A call on the sub-list that ends because the particles moved
        half its skin returns RECUT instead of REBUILD: the next call cuts a new one."""
        cut = self._cut(md=True) if inner and self._inner_ok else None
        if self._pause_due and pause_before(nsteps * self.N):  # right before the kernel
            self._pause_due = False  # (the first long call of an advance(), see PAUSE_S)
        if cut is None:
            return run(self.x, self.v, self.F, self.disp, self.start, self.nbr, self.mid,
                       self.box, par, nsteps, check_every, self.out, self.kemask)
        start, nbr, mid, skin_i = cut
        p = par.copy()  # the kernel's drift bound adds the box change since the build
        p[ig.P_LSKIN] = skin_i + neighbours.drift_bound(0.0, self.L, self.box[ig.B_L0], self.gamma,
                                                        self.box[ig.B_GAMMA0], self.r_list)
        x, v, F, moved = self._padded()
        n, status = self._kernel(False, False, padded=True)(
            x, v, F, moved, start, nbr, mid, self.box, p, nsteps, check_every, self.out,
            self.kemask)
        self._unpad()
        if status != ig.REBUILD:
            return n, status
        self._inner_ok = n >= INNER_MIN_STEPS  # (see INNER_MIN_STEPS)
        return n, RECUT

    def _padded(self):
        """(x, v, F, moved): (N, 4) arrays for a padded kernel (``integrate.kernel``), the
        first three columns x, v and F of now, the fourth column and moved zero. Kept between
        calls; the copies in and out are O(N), as one step's drift loop is."""
        if self._pad is None:
            self._pad = tuple(np.zeros((self.N, 4)) for _ in range(4))
        x, v, F, moved = self._pad
        x[:, :3], v[:, :3], F[:, :3] = self.x, self.v, self.F
        x[:, 3] = v[:, 3] = F[:, 3] = moved[:] = 0.0
        return self._pad

    def _unpad(self):
        """x, v and F back from the ``_padded`` arrays after a padded kernel, its moves added
        to the displacements since the Verlet list's build."""
        x, v, F, moved = self._pad
        self.x[:], self.v[:], self.F[:] = x[:, :3], v[:, :3], F[:, :3]
        self.disp += moved[:, :3]

    def _cut(self, md):
        """(start, nbr, mid, skin) of the sub-list within 1 + skin of the Verlet list's pairs,
        skin = INNER_SKIN or what is left of the Verlet list's after the moves and the box
        change since its build (see INNER_SKIN). With too little left the Verlet list is
        rebuilt first. For MD (``md``) a cut that would not drop INNER_MIN_DROP pairs per
        particle gives None instead: the call takes the Verlet list itself and rebuilds it
        when its drift bound says so; and with too little left after such a cut (a gas) MD
        keeps the Verlet list, None, rather than rebuilding early. (Until 2026-12-21 MD always
        did so: a packing where a few particles had moved far, in a local rearrangement say,
        ran on the whole Verlet list (see INNER_SKIN) until the list's own rebuild;
        docs/benchmarks.md.)"""
        left = self.skin - neighbours.drift_bound(self._max_disp(), self.L, self.box[ig.B_L0],
                                                  self.gamma, self.box[ig.B_GAMMA0], self.r_list)
        if self.skin <= INNER_SKIN:  # (``engine.skin`` set that low) no room for a sub-list
            if md:
                return None
            if left <= 0.0:
                self.rebuild()
                left = self.skin
            return self.start, self.nbr, self.mid, left
        if left < 0.5 * INNER_SKIN:
            if md and not self._sub_used:  # (the last cut dropped too few pairs: a gas)
                return None
            self.rebuild()
            left = self.skin
        skin = min(INNER_SKIN, left)
        start, nbr, mid = neighbours.sublist(self.x, self.start, self.nbr, self.mid, self.L,
                                             self.gamma, 1.0 + skin)
        if md:
            self._sub_used = self.nbr.size - nbr.size >= INNER_MIN_DROP * self.N
            if not self._sub_used:
                return None
        return start, nbr, mid, skin

    def _elastic_max_force(self):
        from .minimize import elastic_forces
        F = np.empty_like(self.x)
        self._refresh_split(le_offset(self.L, self.gamma) == 0.0)
        return float(np.sqrt(elastic_forces(self.x, self.start, self.nbr, self.mid, self.L,
                                            self.gamma, self.alpha, F)))

    def energy(self):
        """U + K (kinetic energy from the half-step velocities); U from the Verlet list."""
        from .observables import potential_energy
        return (potential_energy(self.packing(), self.pairs())
                + 0.5 * float(np.sum(self.v * self.v)))

    def _check_drift(self, previous, step):
        """Energy-drift monitor: without driving, damped or not, U + K must not grow."""
        now = self.energy()
        # K from half-step velocities differs from K(t) by ~ (dt/2) dK/dt <= dt omega_max K:
        # allow that (omega_max <= 4 here) on top of the relative drift tolerance
        kinetic = 0.5 * float(np.sum(self.v * self.v))
        slack = DRIFT_TOL * max(abs(previous), 1e-12 * self.N) + 4.0 * self.dt * kinetic
        if now - previous > slack:
            warnings.warn(EnergyDriftWarning(
                f"total energy grew from {previous:.6g} to {now:.6g} without driving "
                f"(run {self.run_id}, step {step}, phi {self.phi:.6g}, dt {self.dt}): "
                "the integration is drifting toward instability"), stacklevel=3)
        return now

    def _free_flight(self, left):
        budget = 0.5 * self.skin - self._max_disp()
        k = ig.free_flight_steps(self.x, self.v, self.start, self.nbr, self.L, self.dt,
                                 max(budget, 0.0), left)
        if k > 0:
            u = (k * self.dt) * self.v
            self.x += u
            self.disp += u
            self.box[ig.B_T] += k * self.dt  # unwrapped until the rebuild, as in the kernels
            if k < left and 2.0 * self._max_disp() >= 0.9 * self.skin:
                self.rebuild()
        elif self._max_disp() > 0.25 * self.skin:
            self.rebuild()
        return k

    def relax(self, time, *, mode="fixed", force_tol=1e-10, ke_tol=None, time_max=None,
              check_every=10, fire_first=False):
        """Damped relaxation at fixed box (seed: run T_R = ``time``).

        ``fixed``: integrate exactly ``time`` (with exact shortcuts where nothing interacts).
        ``converged``: stop as soon as the packing is at rest — max |F_i| < force_tol and kinetic
        energy per particle (rattlers of a solid excluded) < ke_tol (default
        force_tol^2).

        - ``fire_first`` (off by default; ``relax.fire_first``): a small protocol step of a
          packing at a minimum is a small perturbation of that minimum, which FIRE relaxes in
          far fewer steps than damped dynamics. FIRE then runs at once when the packing was at
          rest before the step (``at_rest``: the last relaxation converged, or it was handed
          over with max |F_i| < AT_REST_FORCE and kinetic energy per particle <
          AT_REST_FORCE^2) and either is a solid (``observables.Contacts.solid``: a
          non-rattler network that wraps the box, or one cluster of all particles) and the
          rescales since then sum to |d ln L| <= FIRE_FIRST_MAX_STRAIN, or is not a solid but
          has bonded clusters (a cohesive gas) and |d ln L| <= FIRE_FIRST_MAX_STRAIN_GAS
          (``_fire_first``). The result is kept, converged or out of FIRE time, only if the
          packing is still a solid (for clusters: has exactly the bonds it had at rest).
          Otherwise (the step unjammed it, a bond broke or formed) the state is restored
          exactly and relaxed as below, so that a packing that unjams becomes a moving gas as
          in the seed's dynamics, never a frozen one. Far from a minimum (a random placement,
          a large step) it is never used: a quench by FIRE stops in the nearest local minimum
          (for strong cohesion a loose network instead of the collapsed cluster the dynamics
          reach). It is a different protocol, not a faster route to the same states: FIRE and
          the damped dynamics descend into different minima after some steps (measured per
          state in docs/accuracy.md, relax knob: at N = 256, alpha = 1e-3, far from jamming, one
          step of dphi = 1e-3 ends 19 % off in p, where the damped-first mode ends 0.65 % off;
          over whole protocols in docs/benchmarks.md, "FIRE-first").
        - Otherwise the seed's damped dynamics run for at most ``time``, checked every
          ``check_every`` steps. A granular gas that still moves at ``time`` is not cut short
          and not prolonged: it stops at ``time`` like the fixed mode (unconverged), also when
          rigid clusters float in it. A solid (``observables.Contacts.solid``) not yet at
          rest is then finished by FIRE (``minimize``). (Until 2026-12-21 any non-rattler
          network was, so that a floating cluster had FIRE stop the whole gas.)

        FIRE gets at most ``time_max`` (default 10 ``time``) of FIRE time, less the damped time
        already used.
        """
        ke_tol = force_tol**2 if ke_tol is None else ke_tol
        nsteps = int(round(time / self.dt))
        if mode == "fixed":
            done, skipped, _ = self.advance(nsteps)
            conv = self.is_at_rest(force_tol, ke_tol)
        else:
            if fire_first and self.at_rest and self.strain_since_rest <= FIRE_FIRST_MAX_STRAIN_GAS:
                r = self._fire_first(force_tol, 10 * time if time_max is None else time_max)
                if r is not None:
                    self._rested(True, True)
                    return r
            done, skipped, conv = self.advance(nsteps, ftol=force_tol, ketol=ke_tol,
                                               check_every=check_every, kemask_rattlers=True)
            if not conv and self.solid():
                tmax = 10 * time if time_max is None else time_max
                steps, conv, t_fire = self.minimize(force_tol, max(tmax - time, 0.0))
                self._forces_now()
                self._rested(conv, fire_first)
                return Relaxation((done + skipped) * self.dt + t_fire, done + steps, skipped,
                                  conv, float(np.sqrt(self.out[ig.O_MAXF2])), 0.0)
        self._forces_now()
        self._rested(conv, fire_first)
        return Relaxation((done + skipped) * self.dt, done, skipped, conv,
                          float(np.sqrt(self.out[ig.O_MAXF2])), float(self.out[ig.O_KE] / self.N))

    def _rested(self, at_rest, fire_first):
        """Bookkeeping at the end of a relaxation: at a minimum or not, and (only for
        FIRE-first, the one user) the interacting pairs at rest."""
        self.at_rest = bool(at_rest)
        self.strain_since_rest = self.dlnL_since_rest = 0.0
        self._rest_pairs = self._pair_keys() if self.at_rest and fire_first else None

    def _pair_keys(self, pairs=None):
        p = self.pairs() if pairs is None else pairs
        return np.sort(np.minimum(p.i, p.j) * self.N + np.maximum(p.i, p.j))

    def _fire_first(self, force_tol, time_max):
        """FIRE at once after a small step from a minimum; None (state restored exactly) unless
        the result may stand for the damped dynamics' (``relax``):

        - a solid must end still a solid;
        - a packing that is not a solid (clusters of a cohesive gas) must end with exactly
          the interacting pairs it had at rest before the step, which are also those after the
          step: no bond broke and none formed, so there was no collision or break-up whose
          outcome the dynamics would decide; a step that leaves no pair interacting needs no
          FIRE (the damped path advances it exactly).

        A FIRE that runs out of ``time_max`` and passes these checks ends the relaxation
        unconverged, as the damped path would after the same time, only further along.

        FIRE starts from a predictor: the previous FIRE-first step's non-affine displacement u,
        scaled by the ratio of the two steps' d ln L. To first order u = H^-1 Xi d ln L (the
        linear response of the minimum to the affine strain, Hessian H, affine forces Xi), so
        on a branch of equal steps the predicted start is close to the new minimum. It is kept
        only if it lowers max |F_i| below the affine start's (where the contact network changed
        it does not); FIRE corrects what the predictor got wrong.
        """
        start = self.contacts()
        if start.n_interacting == 0 or (start.solid
                                        and self.strain_since_rest > FIRE_FIRST_MAX_STRAIN):
            return None
        keys = None if start.solid else self._pair_keys()
        if keys is not None and not (self._rest_pairs is not None
                                     and np.array_equal(keys, self._rest_pairs)):
            return None
        saved = (self.x.copy(), self.v.copy(), self.disp.copy(), self.box.copy())
        if self._response is not None:
            u, dlnl = self._response
            ratio = self.dlnL_since_rest / dlnl
            if abs(ratio) <= PREDICT_MAX_RATIO:
                f_affine = self._elastic_max_force()
                self.x += ratio * u
                if self._elastic_max_force() < f_affine:
                    self.disp += ratio * u
                else:  # the contact network changed: the affine start is the better one
                    self.x[:] = saved[0]
        self._response = None
        steps, conv, t_fire = self.minimize(force_tol, time_max)
        if self.solid() if keys is None else np.array_equal(self._pair_keys(), keys):
            self._forces_now()
            if conv and self.dlnL_since_rest != 0.0:
                d = min_image_array(self.x - saved[0], self.L, self.gamma)
                self._response = (d, self.dlnL_since_rest)
            return Relaxation(t_fire, steps, 0, conv, float(np.sqrt(self.out[ig.O_MAXF2])), 0.0)
        self.x[:], self.v[:], self.disp[:], self.box[:] = saved
        self.rebuild()
        self.fire_first_restored += 1
        return None

    def minimize(self, force_tol, time_max):
        """FIRE to max |F_i| < force_tol at fixed box (``engine.minimize``, its padded variant
        on (N, 4) copies of the arrays, ``_padded``); velocities end at 0.

        Returns (FIRE steps, converged, FIRE time).
        """
        from .minimize import FIRE_CONVERGED, FIRE_NONFINITE, padded_fire_steps
        fire_steps = padded_fire_steps()
        self._refresh_split(le_offset(self.L, self.gamma) == 0.0)
        dt_max = min(FIRE_DT_MAX_STEPS * self.dt, FIRE_DT_MAX)
        state = np.array([min(self.dt, dt_max), dt_max, 0.1, 0.0, 0.0])
        self.v[:] = 0.0
        steps = 0
        while state[4] < time_max:
            start, nbr, mid, skin_f = self._cut(md=False)  # (may rebuild: the arrays of now)
            x, v, F, moved = self._padded()  # moved: since the sub-list was cut
            n, status = fire_steps(x, v, F, moved, start, nbr, mid, float(self.L),
                                   float(self.gamma), float(self.alpha), state, float(force_tol),
                                   float(skin_f), 2000, float(time_max))
            self._unpad()
            steps += n
            if status == FIRE_NONFINITE:
                raise EngineError("non-finite force during FIRE minimisation", step=steps,
                                  phi=self.phi_label or round(float(self.phi), 6),
                                  run_id=self.run_id)
            if status == FIRE_CONVERGED:
                self.v[:] = 0.0
                return steps, True, float(state[4])
            # FIRE_REBUILD: the particles moved half of skin_f; cut a new sub-list
        self.v[:] = 0.0
        return steps, False, float(state[4])

    def _per_state(self, name, compute):
        """``compute()`` once per state: while the positions (compared exactly), the box and
        the Verlet list are those it was computed for (a rebuild may order a row's pairs
        differently, which sums over the pairs would see at round-off). A protocol state asks
        for its pairs and contacts several times at the same positions (the relaxation's
        rigidity check, the bookkeeping at rest, ``protocols.measure_state``). The arrays
        handed out are read-only, so that no caller can change what the next one gets."""
        key = (float(self.L), float(self.gamma), getattr(self, "n_builds", 0))
        memo = self._memo
        if memo.get("key") != key or not np.array_equal(memo["x"], self.x):
            memo.clear()
            memo.update(key=key, x=self.x.copy())
        if name not in memo:
            value = compute()
            for a in vars(value).values():
                if isinstance(a, np.ndarray):
                    a.flags.writeable = False
            memo[name] = value
        return memo[name]

    def pairs(self):
        """Every pair closer than ell_c (``observables.Pairs``), from the Verlet list (valid
        between rebuilds: it holds every pair within r_list) instead of a new cell search."""
        from .observables import Pairs, _pair_geometry

        def compute():
            i, sep = _pair_geometry(self.x, self.start, self.nbr, self.L, self.gamma)
            r = np.sqrt(np.einsum("ij,ij->i", sep, sep))
            m = r < 1.0
            return Pairs(i[m], self.nbr[m], sep[m], r[m])
        return self._per_state("pairs", compute)

    def contacts(self):
        """``observables.contacts`` of the current state."""
        from .observables import contacts
        return self._per_state("contacts", lambda: contacts(self.packing(), self.pairs()))

    def update_kemask(self):
        """Exclude the rattlers of a solid (``observables.Contacts.solid``) from the at-rest
        kinetic-energy criterion (not those of a gas with rigid clusters: the gas must come
        to rest)."""
        c = self.contacts()
        self.kemask[:] = 1.0
        if c.solid:
            self.kemask[c.rattler] = 0.0

    def solid(self):
        """Is the packing one solid (``observables.Contacts.solid``: a non-rattler network that
        wraps the box, or one cluster of all particles)? Only a solid is finished by FIRE or
        prolonged past T_R: rigid clusters floating in a moving granular gas are not (FIRE
        would stop the gas, and with it their collisions)."""
        return self.contacts().solid

    def _forces_now(self):
        """Refresh F and out[] at the current state without moving (a zero-step kernel call)."""
        par = self._par(ftol=0.0)
        sheared = le_offset(self.L, self.gamma) != 0.0
        self._refresh_split(self.specialise and not sheared)
        run = self._kernel(sheared, False)
        x, v, disp = self.x.copy(), self.v.copy(), self.disp.copy()
        box = self.box.copy()
        run(x, v, self.F, disp, self.start, self.nbr, self.mid, box, par, 1, 1, self.out,
            self.kemask)
        if self.out[ig.O_NINTER] == 0:
            self.F[:] = 0.0

    def is_at_rest(self, force_tol, ke_tol):
        """max |F_i| < force_tol and kinetic energy per particle (rattlers excluded) < ke_tol."""
        self.update_kemask()
        self._forces_now()
        ke = 0.5 * float(np.sum(self.kemask * np.einsum("ij,ij->i", self.v, self.v)))
        self.kemask[:] = 1.0
        return bool(np.sqrt(self.out[ig.O_MAXF2]) < force_tol and ke < ke_tol * self.N)
