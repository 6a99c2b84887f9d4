"""One entry to both solvers: :func:`solve` picks the backend by name."""
from __future__ import annotations

from ..problem import Problem
from .report import SolveResult
from .torch_solver import SolveOptions, solve_torch

BACKENDS = ("torch", "casadi")


def options_type(backend: str) -> type:
    """The options class of ``backend``: :class:`SolveOptions` (torch) or
    :class:`~sketchmotion.solve.casadi_solver.IpoptOptions` (casadi)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {backend!r}")
    if backend == "torch":
        return SolveOptions
    from .casadi_solver import IpoptOptions
    return IpoptOptions


def solve(problem: Problem, backend: str = "torch", q0=None, params0=None, options=None,
          multipliers=None) -> SolveResult:
    """Solve ``problem`` with ``backend`` ('torch': augmented Lagrangian with sparse Gauss-Newton
    steps; 'casadi': IPOPT on the exact constraints) from q0 (default: the sketch) and params0
    (default: fitted to the sketch). ``options`` are the backend's (:func:`options_type`);
    ``multipliers``, a previous torch result's ``state``, resume its continuation (torch only).
    Each backend's fallbacks happen inside it; the result has the same fields from both."""
    kind = options_type(backend)
    if options is not None and not isinstance(options, kind):
        raise TypeError(f"options for the {backend} backend must be {kind.__name__}, got {type(options).__name__}")
    if backend == "torch":
        return solve_torch(problem, q0, params0, options, multipliers=multipliers)
    if multipliers is not None:
        raise ValueError("multipliers resume the torch solver's continuation; the casadi backend takes none")
    from .casadi_solver import solve_casadi
    return solve_casadi(problem, q0, params0, options)
