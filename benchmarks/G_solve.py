"""The linear-response G's non-affine solve M u = Xi: which solver, how long (issue 10, item 2).

    python benchmarks/G_solve.py --json results/bench/G_solve.json
    python benchmarks/report.py G_solve

G = (1/V)[affine - Xi^T M^+ Xi] (``engine.elasticity``) needs one sparse solve per state. This
script times it four ways on the same M and Xi, one thread, best of ``--repeats`` (thread CPU):

- ``cg``: the engine's route, block-Jacobi CG matrix-free on the pair blocks in one Numba kernel
  (``engine.cg``, ``hessian.PairHessian``), with the symmetric-mode LU as fallback when CG stops
  (``elasticity._solve(..., solver="cg")``); the JSON says which solver gave the answer;
- ``scipy_cg``: the route before it, ``scipy.sparse.linalg.cg`` on the assembled CSR matrix with
  the same block-Jacobi preconditioner and tolerance (no fallback; "stopped" says how it ended);
- ``direct``: SuperLU in symmetric mode, particle 0 pinned, the particles in METIS's nested
  dissection order (``elasticity._solve_direct``, the fallback);
- ``direct_mmd``: the same LU in SuperLU's own ordering, minimum degree on M + M^T (the
  fallback before).

Systems: jammed packings (``--N``, alpha = 1e-3, phi = 0.66: random at phi = 0.3, rescaled and
relaxed by FIRE to max |F_i| < 1e-10; cached under results/bench/configs), and the states of
the seed's protocol at N = 4000, alpha = 1e-3 where G is dearest, when the protocol benchmark's
ladder exists (``protocol_end_to_end.py``): from each window's ladder state, 4 states in the
mode ``converged:1e-6:fire``, then the solve. The Xi^T u of every route is recorded; they must
agree (``agree``: the largest relative difference of a converged route from the direct
solution's).
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

NS = (250, 500, 1000, 2000, 4000)
GEL_WINDOWS = (("compression", 0.55), ("compression", 0.64), ("compression", 0.66),
               ("decompression", 0.62), ("decompression", 0.58), ("decompression", 0.55),
               ("decompression", 0.52))


def jammed(N, alpha=0.001, phi=0.66, seed=1):
    import engine
    path = C.OUT / "configs" / f"jammed_N{N}_phi{phi}_a{alpha}_s{seed}.npz"
    if path.exists():
        return C.load_packing(path)
    pk = engine.relax(engine.random_packing(N, 0.3, seed, alpha).rescaled(phi),
                      force_tol=1e-10, time_max=2e4)
    C.save_packing(pk, path)
    return pk


def protocol_state(branch, phi0, N=4000, alpha=0.001, states=4):
    import protocol_end_to_end as P
    from engine.simulation import Simulation
    path = P.ladder_dir(N, alpha, 2e-3) / f"{branch}_{phi0:.4f}.npz"
    if not path.exists():
        return None
    spec = P.make_spec(N, alpha, "converged:1e-6:fire")
    sim = Simulation(C.load_packing(path), eta=1.0, dt=0.05)
    sgn = 1.0 if branch == "compression" else -1.0
    for k in range(states):
        P.run_state(sim, spec, round(phi0 + sgn * 1e-4 * (k + 1), 10), branch)
    return sim.packing()


def _scipy_cg(H, Xi):
    """scipy's CG on the assembled matrix, the same preconditioner and stopping rule."""
    import scipy.sparse.linalg as spla
    from engine import cg, elasticity as el
    b = Xi.reshape(-1, 3)
    b = (b - b.mean(axis=0)).ravel()
    D9 = cg.block_jacobi(H).reshape(-1, 3, 3)
    P = spla.LinearOperator(H.shape, dtype=float, matvec=lambda x: np.einsum(
        "kab,kb->ka", D9, x.reshape(-1, 3)).ravel())
    A = H.tocsr()
    n = [0]
    u, info = spla.cg(A, b, rtol=el.CG_RTOL, atol=0.0, M=P, maxiter=el.CG_MAX_ITER,
                      callback=lambda xk: n.__setitem__(0, n[0] + 1))
    return u, {"iterations": n[0], "stopped": "converged" if info == 0 else f"info {info}"}


def _direct_mmd(A, Xi):
    """The symmetric-mode LU of the pinned M in SuperLU's minimum degree order of M + M^T."""
    import scipy.sparse.linalg as spla
    lu = spla.splu(A[3:, 3:].tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options=dict(SymmetricMode=True))
    u = np.zeros_like(Xi)
    u[3:] = lu.solve(Xi[3:])
    return u


def solve_all(pk, repeats):
    from engine import elasticity as el
    from engine.hessian import PairHessian, hessian_blocks
    H, pairs, B, keep, (i, j) = hessian_blocks(pk, stressed=True, remove_rattlers=True)
    d = el._strain_derivative(pairs.sep, "shear", "xy")
    Bd, Xi = el._affine_forces(B, d, keep.size, i, j)
    scale = float(np.linalg.norm(Bd))
    fresh = lambda: PairHessian(H.n, H.i, H.j, H.B)  # noqa: E731 (no cached CSR between runs)
    A = H.tocsr()

    def route(name):
        if name == "cg":
            st = {}
            u, res = el._solve(fresh(), Xi, scale=scale, solver="cg", stats=st)
            return u, {"answer_from": st["solver"], "iterations": st.get("cg_iterations"),
                       "stopped": st.get("cg_stopped"),
                       "negative_curvature": st.get("cg_negative_curvature"), "residual": res}
        if name == "scipy_cg":
            u, st = _scipy_cg(fresh(), Xi)
            return u, {**st, "residual": el._residual(A, u, Xi, max(np.linalg.norm(Xi), scale))}
        if name == "direct_mmd":
            u = _direct_mmd(A, Xi)
            return u, {"residual": el._residual(A, u, Xi, max(np.linalg.norm(Xi), scale))}
        u = el._solve_direct(A, Xi, True)
        return u, {"residual": el._residual(A, u, Xi, max(np.linalg.norm(Xi), scale))}

    out = {"N_kept": int(keep.size), "pairs": int(i.size), "dof": 3 * int(keep.size)}
    for name in ("cg", "scipy_cg", "direct", "direct_mmd"):
        times = []
        for _ in range(repeats):
            t0 = time.thread_time()
            u, info = route(name)
            times.append(time.thread_time() - t0)
        out[name] = {"cpu_s": min(times), "all_s": [round(t, 4) for t in times],
                     "XiTu": float(Xi @ u), **info}
    ref = out["direct"]["XiTu"]
    out["agree"] = max(abs(out[k]["XiTu"] - ref) / abs(ref)
                       for k in ("cg", "scipy_cg", "direct_mmd")
                       if k != "scipy_cg" or out[k]["stopped"] == "converged")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, action="append", help=f"jammed packings (default {NS})")
    ap.add_argument("--no-protocol", action="store_true", help="skip the protocol's gel states")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json")
    ns = ap.parse_args(argv)
    import os
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":   # one thread: re-run in that env
        import subprocess
        return subprocess.call([sys.executable, __file__, *(argv or sys.argv[1:])],
                               env=C.single_thread_env())
    out = {"machine": C.machine(), "provenance": C.provenance(), "command": " ".join(sys.argv),
           "systems": []}
    systems = [(f"jammed N = {N}", lambda N=N: jammed(N)) for N in ns.N or NS]
    if not ns.no_protocol:
        systems += [(f"protocol N = 4000, {b} from {p}", lambda b=b, p=p: protocol_state(b, p))
                    for b, p in GEL_WINDOWS]
    for label, make in systems:
        pk = make()
        if pk is None:
            out["systems"].append({"system": label, "skipped": "no protocol ladder"})
            print(f"{label}: skipped (no ladder; run protocol_end_to_end.py first)",
                  file=sys.stderr)
            continue
        with C.Load() as ld:
            r = solve_all(pk, ns.repeats)
        r.update(system=label, phi=round(pk.phi, 5), **ld.record)
        out["systems"].append(r)
        print(f"{label}: cg {r['cg']['cpu_s']:.3f} s ({r['cg']['iterations']} it, "
              f"{r['cg']['stopped']}, answer from {r['cg']['answer_from']}), scipy_cg "
              f"{r['scipy_cg']['cpu_s']:.3f} s, direct {r['direct']['cpu_s']:.3f} s (MMD "
              f"{r['direct_mmd']['cpu_s']:.3f} s); agree "
              f"{r['agree']:.1e}", file=sys.stderr, flush=True)
    out["load_at_end"] = C.loadavg()
    print(C.dump(out, ns.json or C.OUT / "G_solve.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
