"""Experiment (not part of `make bench`: minutes): IPOPT alone on the broad-jump problem from the
crouched start, through the CasADi backend (limited-memory or exact Hessian). Prints the status,
the largest violation per term kind and the knee flexion before takeoff.

    .venv/bin/python benchmarks/experiments/ipopt_broad_jump.py [MAX_ITER] [limited-memory|exact]
"""
import sys

import numpy as np

from sketchmotion import load_sketch
from sketchmotion.examples import example_path
from sketchmotion.problem import build_problem
from sketchmotion.problem.initial import crouch_start
from sketchmotion.solve.casadi_solver import IpoptOptions, solve_casadi


def main(max_iter: int = 1500, hessian: str = "limited-memory"):
    pb = build_problem(load_sketch(example_path("broad-jump")))
    q, _, rep, _ = solve_casadi(pb, crouch_start(pb), options=IpoptOptions(max_iterations=max_iter, hessian=hessian))
    print(f"{rep.status}: {rep.iterations} iterations, {rep.seconds:.0f} s, objective {rep.objective:.4g}; "
          f"{pb.n_variables} variables; {rep.message}")
    for k, v in rep.violations.items():
        print(f"  {k:<16} {v:.2e}")
    knee = pb.character.dof_index("l_shank:rx")
    print(f"deepest knee flexion before takeoff: {np.degrees(q[:26, knee].max()):.1f} deg")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1500, sys.argv[2] if len(sys.argv) > 2 else "limited-memory")
