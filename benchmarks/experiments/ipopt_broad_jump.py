"""Experiment (not part of `make bench`: about 10 minutes): IPOPT on the broad-jump problem,
built straight from the sketch, through the CasADi evaluation with SX expansion, limited-memory
Hessian and the Problem's residual scales. Prints the status and the largest violation per term
kind, and the knee flexion at takeoff.

    .venv/bin/python benchmarks/experiments/ipopt_broad_jump.py [MAX_ITER]
"""
import sys
import time

import casadi as ca
import numpy as np
import torch

from sketchmotion import load_sketch
from sketchmotion.examples import example_path
from sketchmotion.problem import build_problem, evaluate
from sketchmotion.problem.casadi_eval import casadi_problem_function


def main(max_iter: int = 1500):
    pb = build_problem(load_sketch(example_path("broad-jump")))
    F = casadi_problem_function(pb)
    T, n, P = pb.n_frames, pb.character.n_dofs, pb.n_params
    X = ca.MX.sym("x", n * T + P)
    eq, ineq, obj = F(ca.reshape(X[:n * T], n, T), X[n * T:])
    ev0 = evaluate(pb, torch.tensor(pb.q_sketch), torch.tensor(pb.initial_params))
    scale = pb.row_scales({k: v.numel() for k, v in ev0.equalities.items()})
    S = ca.nlpsol("S", "ipopt", {"x": X, "f": obj, "g": ca.vertcat(eq / ca.DM(scale), ineq)},
                  {"expand": True, "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": max_iter,
                   "ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-6})
    lbx = np.concatenate([np.nan_to_num(np.tile(pb.lower, T), neginf=-1e20), -1e20 * np.ones(P)])
    ubx = np.concatenate([np.nan_to_num(np.tile(pb.upper, T), posinf=1e20), 1e20 * np.ones(P)])
    x0 = np.concatenate([pb.q_sketch.reshape(-1), pb.initial_params])
    neq, nin = eq.shape[0], ineq.shape[0]
    t = time.perf_counter()
    sol = S(x0=x0, lbx=lbx, ubx=ubx, lbg=np.zeros(neq + nin), ubg=np.r_[np.zeros(neq), 1e20 * np.ones(nin)])
    st = S.stats()
    x = np.asarray(sol["x"]).ravel()
    q, prm = x[:n * T].reshape(T, n), x[n * T:]
    ev = evaluate(pb, torch.tensor(q), torch.tensor(prm))
    print(f"IPOPT: {st['return_status']} after {st['iter_count']} iterations, {time.perf_counter() - t:.0f} s; "
          f"{pb.n_variables} variables, {neq} equalities, {nin} inequalities")
    print(f"objective {float(ev.objective):.4g} (sketch {float(ev0.objective):.4g})")
    for k, v in ev.max_violation().items():
        print(f"  {k:<16} {v:.2e}")
    knee = pb.character.dof_index("l_shank:rx")
    print(f"knee flexion at takeoff (frame 15): {np.degrees(q[15, knee]):.1f} deg")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1500)
