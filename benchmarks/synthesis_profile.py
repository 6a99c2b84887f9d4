"""Where one synthesis of an example goes (default: the broad jump), by part: the solver's
Jacobians, Gauss-Newton matrices, factorizations, solves, evaluations (single, and a trial with its midpoint), products J^T v, the final
projection, and the transition poses' IK, each as calls, total and mean time. The parts are
timed by wrapping them (a few microseconds a call); the process's first synthesis runs first,
untimed (imports, torch's first forward-mode products).

    .venv/bin/python benchmarks/synthesis_profile.py [EXAMPLE]
"""
from __future__ import annotations

import sys
import time
from collections import Counter, defaultdict

import sketchmotion as sm
import sketchmotion.posing as posing
import sketchmotion.solve.linear as linear
import sketchmotion.solve.linearization as linearization
import sketchmotion.solve.residuals as residuals
import sketchmotion.solve.torch_solver as torch_solver

PARTS = [(residuals.Residuals, "jacobian", "Jacobian"), (linearization.Linearization, "gauss_newton", "Gauss-Newton matrix"),
         (linear.BandedSystem, "__init__", "band storage"), (linear.BandedSystem, "factor", "factorization"),
         (linear.Held, "solve", "solve (held set)"), (residuals.Residuals, "__call__", "evaluation"),
         (residuals.Residuals, "many", "2 evaluations, one FK"),
         (linearization.Linearization, "rmatvec", "J^T v"), (torch_solver._Solver, "restore", "final projection"),
         (posing, "solve_mass_point_ik_batch", "transition poses (IK)")]


def main():
    name = sys.argv[1] if len(sys.argv) > 1 else "broad-jump"
    sm.synthesize(name, progress=False)
    total, calls = defaultdict(float), Counter()

    def wrap(owner, attr, label):
        f = getattr(owner, attr)

        def timed(*a, **k):
            t = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                total[label] += time.perf_counter() - t
                calls[label] += 1
        setattr(owner, attr, timed)
    for owner, attr, label in PARTS:
        wrap(owner, attr, label)
    t = time.perf_counter()
    sol = sm.synthesize(name, progress=False)
    wall = time.perf_counter() - t
    print(f"{name}: {wall:.2f} s, {sol.report.iterations} iterations ({sol.report.status}); the parts overlap "
          f"(the final projection contains Jacobians, factorizations and evaluations of its own)")
    print(f"{'part':<24} {'calls':>6} {'total s':>8} {'mean ms':>8}")
    for _, _, label in PARTS:
        if calls[label]:
            print(f"{label:<24} {calls[label]:6d} {total[label]:8.3f} {1e3 * total[label] / calls[label]:8.2f}")


if __name__ == "__main__":
    main()
