"""Solvers of the spacetime problem: torch (augmented Lagrangian + sparse Gauss-Newton), CasADi/IPOPT."""
from .report import STATUSES, Solution, SolveReport, quality
from .residuals import Residuals
from .torch_solver import DEFAULT_TOLERANCES, SolveOptions, solve_torch

__all__ = ["DEFAULT_TOLERANCES", "STATUSES", "Residuals", "Solution", "SolveOptions", "SolveReport",
           "quality", "solve_torch"]
