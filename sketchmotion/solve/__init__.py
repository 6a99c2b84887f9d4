"""Solvers of the spacetime problem behind one entry, :func:`solve`: torch (augmented Lagrangian
+ sparse Gauss-Newton) and CasADi/IPOPT."""
from .backend import BACKENDS, options_type, solve
from .report import STATUSES, Solution, SolveReport, SolveResult, quality
from .residuals import Residuals
from .torch_solver import DEFAULT_TOLERANCES, SolveOptions, solve_torch

__all__ = ["BACKENDS", "DEFAULT_TOLERANCES", "STATUSES", "Residuals", "Solution", "SolveOptions", "SolveReport",
           "SolveResult", "options_type", "quality", "solve", "solve_torch"]
