"""Torch solver against IPOPT (CasADi, MUMPS) on the same problems, same machine, one run.

For each problem: iterations, wall seconds, objective and the largest violation of both, and the
time ratio torch / IPOPT. IPOPT runs with a limited-memory Hessian and an iteration cap on every
problem, and with the exact Hessian on the small one (on the broad jump, building the exact
Hessian's expression takes minutes: set IPOPT_EXACT_ALL=1); a capped run is marked
max_iterations, so compare objectives only where both converged. IPOPT's seconds include
building the CasADi functions. For the broad jump a last row starts IPOPT from the torch solution
(IpoptOptions(warm=True)): if torch's point were a KKT point, IPOPT would stop there at once;
how far its objective still falls says how far from stationary the torch solver stopped. The KKT
columns are :func:`~sketchmotion.solve.casadi_solver.kkt_residual` of each end point (relative to
the objective gradient; least-squares multipliers, so a lower bound)."""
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


def problems():
    """(name, problem, IPOPT Hessians to run)."""
    sk = load_sketch(example_path("broad-jump"))
    yield "standing 12 frames", build_problem(Sketch(sk.character, 12, sk.fps, (Keyframe(5, {"pelvis:ty": 0.85}),),
                                                     parts=sk.parts)), ("limited-memory", "exact")
    if not os.environ.get("QUICK"):
        hess = ("limited-memory", "exact") if os.environ.get("IPOPT_EXACT_ALL") else ("limited-memory",)
        for name in ("broad-jump", "twist-jumps"):
            yield f"{name} (no prior)", build_problem(load_sketch(example_path(name))), hess


def main():
    print(f"{os.cpu_count()} cores; IPOPT at most {CAP} iterations")
    print(f"{'problem':<24} {'vars':>6} | {'torch it':>8} {'s':>6} {'objective':>10} {'viol':>8} {'KKT':>8} | "
          f"{'IPOPT Hessian':<14} {'it':>4} {'s':>6} {'objective':>10} {'viol':>8} {'KKT':>8} | {'ratio':>5}")
    for name, pb, hessians in problems():
        t = time.perf_counter()
        qt, pt, rt, _ = solve_torch(pb, crouch_start(pb), options=SolveOptions(progress=False))
        tt = time.perf_counter() - t
        vt = max(rt.violations.values())
        kt = kkt_residual(pb, qt, pt)["relative"]
        runs = [(hess, crouch_start(pb), None, IpoptOptions(max_iterations=CAP, hessian=hess)) for hess in hessians]
        if name.startswith("broad-jump"):
            runs.append(("l-m from torch", qt, pt, IpoptOptions(max_iterations=CAP, warm=True)))
        for label, q0, p0, iopt in runs:
            t = time.perf_counter()
            qc, pc, rc = solve_casadi(pb, q0, p0, options=iopt)
            tc = time.perf_counter() - t
            vc = max(rc.violations.values())
            kc = kkt_residual(pb, qc, pc)["relative"]
            print(f"{name:<24} {pb.n_variables:6d} | {rt.iterations:8d} {tt:6.1f} {rt.objective:10.4g} {vt:8.1e} {kt:8.1e} | "
                  f"{label:<14} {rc.iterations:4d} {tc:6.1f} {rc.objective:10.4g} {vc:8.1e} {kc:8.1e} | {tt / tc:5.2f}  "
                  f"({rt.status} / {rc.status})")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
