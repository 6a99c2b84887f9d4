"""The CasADi backend's solve: IPOPT (MUMPS) on the same :class:`~sketchmotion.problem.Problem`
that the torch solver sees, through :func:`~sketchmotion.problem.casadi_eval.casadi_problem_function`
(exact constraints: equalities as g = 0, inequalities as g >= 0, joint limits as bounds on x;
the momentum parameters are NLP variables). Exact first derivatives; the Hessian exact or
limited-memory (L-BFGS). The residual scales of the torch solver scale IPOPT's rows too.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
import torch
from scipy.sparse.linalg import lsmr

from ..problem import Problem, evaluate
from ..problem.casadi_eval import casadi_problem_function
from .report import SolveReport, SolveResult, violated
from .torch_solver import DEFAULT_TOLERANCES

_STATUS = {"Solve_Succeeded": "converged", "Solved_To_Acceptable_Level": "converged",
           "Maximum_Iterations_Exceeded": "max_iterations", "Maximum_CpuTime_Exceeded": "max_iterations",
           "Infeasible_Problem_Detected": "infeasible", "User_Requested_Stop": "stopped"}


@dataclass
class IpoptOptions:
    """``hessian``: 'limited-memory' or 'exact'; ``tol``: IPOPT's overall tolerance;
    ``max_seconds``: IPOPT's CPU-time limit; ``warm``: the start is a solution (of the torch
    solver, say): begin with a small barrier parameter (1e-6) and leave the start's bounds where
    they are (bound_push 1e-9) instead of pushing the point into the interior."""
    max_iterations: int = 500
    hessian: str = "limited-memory"
    tol: float = 1e-8
    max_seconds: float = 600.0
    print_level: int = 0
    warm: bool = False


def _nlp(pb: Problem):
    """The problem as IPOPT sees it: variables x = [q.flatten(), params], objective, constraint
    rows g (equalities first, then the inequalities, both divided by the torch solver's row
    scales), the number of equality rows, and the bounds on x (+-1e20 for none)."""
    F = casadi_problem_function(pb)
    T, n, P = pb.n_frames, pb.character.n_dofs, pb.n_params
    X = ca.MX.sym("x", n * T + P)
    eq, ineq, obj = F(ca.reshape(X[:n * T], n, T), X[n * T:])
    scale, iscale = pb.units(pb.equalities), pb.units(pb.inequalities)
    g = ca.vertcat(eq / ca.DM(scale), ineq / ca.DM(iscale)) if iscale.size else eq / ca.DM(scale)
    lbx = np.concatenate([np.nan_to_num(np.tile(pb.lower, T), neginf=-1e20), np.full(P, -1e20)])
    ubx = np.concatenate([np.nan_to_num(np.tile(pb.upper, T), posinf=1e20), np.full(P, 1e20)])
    return X, obj, g, int(eq.shape[0]), lbx, ubx


def kkt_residual(pb: Problem, q, params, active: float = 1e-5) -> dict:
    """How far (q, params) is from a KKT point of ``pb``, with CasADi's exact derivatives: the
    smallest ``|grad f + J' y + z|`` (max norm) over multipliers y of the equalities and of the
    inequalities within ``active`` of their bound, and z of the variables within ``active`` of
    theirs, the multipliers' signs left free, so a lower bound on any KKT residual (a point
    where contacts and ground clearance coincide has many multiplier splits, so a sign test
    would say nothing). Returns the residual, the objective gradient's max norm, their ratio
    ('relative'), the largest violation and the active counts. ``active`` = 1e-5 (m for the
    clearances) is within IPOPT's own complementarity tolerance (1e-4); the augmented Lagrangian
    can leave a few active constraints that far off their bound (a tight torch solution of the
    broad jump, before its motion had to start at rest: 7.9e-6 relative, 8.9e-3 with 1e-6).
    IPOPT's converged point of the tests' small problem measures 1.0e-6 relative."""
    q, params = pb.start_point(q, params)                   # checked against the problem's shapes
    X, obj, g, neq, lbx, ubx = _nlp(pb)
    f = ca.Function("kkt", [X], [g, ca.jacobian(g, X), ca.gradient(obj, X)])
    x = np.concatenate([q.reshape(-1), params])
    gv, J, grad = f(x)
    gv, grad, J = np.asarray(gv).ravel(), np.asarray(grad).ravel(), J.sparse()
    rows = np.r_[np.ones(neq, bool), gv[neq:] < active]
    at_bound = np.flatnonzero((x <= lbx + active) | (x >= ubx - active))
    A = sp.hstack([J[rows].T, sp.identity(len(x), format="csc")[:, at_bound]]).tocsc()
    y = lsmr(A, -grad, atol=1e-14, btol=1e-14, maxiter=20 * A.shape[1])[0]
    r = float(np.abs(A @ y + grad).max(initial=0.0))
    gmax = float(np.abs(grad).max(initial=0.0))
    return {"residual": r, "gradient": gmax, "relative": r / max(gmax, 1e-300),
            "violation": float(max(np.abs(gv[:neq]).max(initial=0.0), (-gv[neq:]).max(initial=0.0))),
            "active_inequalities": int(rows[neq:].sum()), "active_bounds": int(len(at_bound))}


def solve_casadi(pb: Problem, q0=None, params0=None, options: IpoptOptions | None = None) -> SolveResult:
    """IPOPT from q0 (default: the sketch) and params0 (default: fitted to the sketch), its report
    in the torch solver's shape (no continuation state)."""
    opt = options or IpoptOptions()
    if opt.hessian not in ("limited-memory", "exact"):
        raise ValueError(f"hessian must be 'limited-memory' or 'exact', got {opt.hessian!r}")
    t_start = time.perf_counter()
    X, obj, g, neq, lbx, ubx = _nlp(pb)
    T, n = pb.n_frames, pb.character.n_dofs
    solver = ca.nlpsol("ipopt", "ipopt", {"x": X, "f": obj, "g": g},
                       {"expand": True, "print_time": False, "ipopt.print_level": opt.print_level,
                        "ipopt.max_iter": opt.max_iterations, "ipopt.tol": opt.tol,
                        "ipopt.max_cpu_time": opt.max_seconds, "ipopt.hessian_approximation": opt.hessian,
                        "ipopt.linear_solver": "mumps", "ipopt.sb": "yes",
                        **({"ipopt.mu_init": 1e-6, "ipopt.bound_push": 1e-9, "ipopt.bound_frac": 1e-9}
                           if opt.warm else {})})
    q, p = pb.start_point(q0, params0)
    x0 = np.clip(np.concatenate([q.reshape(-1), p]), lbx, ubx)
    nin = g.shape[0] - neq
    t_solve = time.perf_counter()
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=np.zeros(neq + nin), ubg=np.r_[np.zeros(neq), np.full(nin, 1e20)])
    st = solver.stats()
    x = np.asarray(sol["x"]).ravel()
    q, params = x[:n * T].reshape(T, n).copy(), x[n * T:].copy()
    ev = evaluate(pb, torch.as_tensor(q), torch.as_tensor(params))
    kinds = ev.max_violation()
    bad = violated(kinds, DEFAULT_TOLERANCES)
    status = _STATUS.get(st["return_status"], "infeasible" if bad else "max_iterations")
    if status == "converged" and bad:
        status = "infeasible"
    report = SolveReport(backend="casadi", status=status, iterations=int(st["iter_count"]),
                         seconds=time.perf_counter() - t_start, objective=float(ev.objective),
                         objective_terms={k: float(v) for k, v in ev.objectives.items()}, violations=kinds,
                         violated=bad, tolerances=dict(DEFAULT_TOLERANCES),
                         rows={"equality_rows": int(neq), "inequality_rows": int(nin), "objective_rows": 0},
                         message=f"IPOPT {st['return_status']} ({opt.hessian} Hessian; "
                                 f"{time.perf_counter() - t_solve:.1f} s in IPOPT, the rest building)")
    return SolveResult(q, params, report)
