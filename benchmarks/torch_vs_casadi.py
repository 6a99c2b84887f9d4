"""Torch solver against IPOPT (CasADi, MUMPS) on the same problems, same machine, one run.

For each problem: the torch solver with its default continuation and with the tight one of the
cross-checks (``SolveOptions.tight()``), and IPOPT: iterations, wall seconds, objective, largest
violation and KKT residual of each, and the time ratios torch / IPOPT. IPOPT runs with a
limited-memory Hessian on every problem and with the exact Hessian on the small ones (on the
broad jump, building the exact Hessian's expression takes a minute and IPOPT 300 iterations: set
IPOPT_EXACT_ALL=1; PROBLEMS=broad-jump,short runs only the problems whose names start so); a
capped run is marked max_iterations, so compare objectives only where both converged. IPOPT's seconds include building the CasADi functions. For the broad jump a last row
starts IPOPT (exact Hessian) from the tight torch solution (IpoptOptions(warm=True)): a KKT
point keeps it there. The KKT columns are :func:`~sketchmotion.solve.casadi_solver.kkt_residual`
of each end point (relative to the objective gradient; least-squares multipliers, so a lower
bound)."""
from __future__ import annotations

import os
import sys
import time

from sketchmotion import load_sketch
from sketchmotion.examples import example_path
from sketchmotion.motion import Keyframe, Sketch
from sketchmotion.problem import build_problem
from sketchmotion.problem.initial import crouch_start
from sketchmotion.solve import SolveOptions, solve_torch
from sketchmotion.solve.casadi_solver import IpoptOptions, kkt_residual, solve_casadi

CAP = int(os.environ.get("IPOPT_ITER", "300"))


def short_jump(sk: Sketch) -> Sketch:
    """24 frames: a hop 15 cm up and 40 cm forward, keyed like the broad jump (as in the tests)."""
    y = sk.keyframes[0].values["pelvis:ty"]
    keys = tuple(Keyframe(f, {"pelvis:tx": 0.0, "pelvis:ty": y + dy, "pelvis:tz": z})
                 for f, dy, z in ((6, 0.0, 0.0), (10, 0.15, 0.2), (14, 0.0, 0.4)))
    return Sketch(sk.character, 24, sk.fps, keys, "short jump", sk.parts)


def problems():
    """(name, problem, IPOPT Hessians to run)."""
    sk = load_sketch(example_path("broad-jump"))
    both = ("limited-memory", "exact")
    yield "standing 12 frames", build_problem(Sketch(sk.character, 12, sk.fps, (Keyframe(5, {"pelvis:ty": 0.85}),),
                                                     parts=sk.parts)), both
    yield "short jump 24 frames", build_problem(short_jump(sk)), both
    if not os.environ.get("QUICK"):
        hess = both if os.environ.get("IPOPT_EXACT_ALL") else ("limited-memory",)
        for name in ("broad-jump", "twist-jumps"):
            yield f"{name} (no prior)", build_problem(load_sketch(example_path(name))), hess


def _torch(pb, options):
    t = time.perf_counter()
    q, p, rep, _ = solve_torch(pb, crouch_start(pb), options=options)
    return q, p, rep, time.perf_counter() - t


def main():
    print(f"{os.cpu_count()} cores; IPOPT at most {CAP} iterations; columns: iterations, seconds, objective, "
          f"[largest violation,] KKT residual")
    print(f"{'problem':<22} {'vars':>5} | {'torch default':<30} | {'torch tight':<30} | {'IPOPT':<16} "
          f"{'':<39} | {'ratios':>11}")
    only = [p for p in os.environ.get("PROBLEMS", "").split(",") if p]
    for name, pb, hessians in problems():
        if only and not any(name.startswith(p) for p in only):
            continue
        qd, pd, rd, td = _torch(pb, SolveOptions(progress=False))
        qt, pt, rt, tt = _torch(pb, SolveOptions.tight(progress=False))
        kd, kt = kkt_residual(pb, qd, pd)["relative"], kkt_residual(pb, qt, pt)["relative"]
        runs = [(hess, crouch_start(pb), None, IpoptOptions(max_iterations=CAP, hessian=hess)) for hess in hessians]
        if name.startswith("broad-jump"):
            runs.append(("exact, from tight", qt, pt, IpoptOptions(max_iterations=CAP, hessian="exact", warm=True)))
        for label, q0, p0, iopt in runs:
            t = time.perf_counter()
            qc, pc, rc, _ = solve_casadi(pb, q0, p0, options=iopt)
            tc = time.perf_counter() - t
            vc = max(rc.violations.values())
            kc = kkt_residual(pb, qc, pc)["relative"]
            print(f"{name:<22} {pb.n_variables:5d} | {rd.iterations:4d} {td:5.1f} {rd.objective:9.5g} {kd:8.1e} | "
                  f"{rt.iterations:4d} {tt:5.1f} {rt.objective:9.5g} {kt:8.1e} | {label:<17} {rc.iterations:4d} "
                  f"{tc:6.1f} {rc.objective:9.5g} {vc:8.1e} {kc:8.1e} | {td / tc:5.2f} {tt / tc:5.2f}  "
                  f"({rd.status}, {rt.status} / {rc.status})")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
