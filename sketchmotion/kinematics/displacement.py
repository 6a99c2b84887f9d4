"""Mass displacement between two poses (Popovic & Witkin 1999; paper section 7).

``D = sum_i  integral over body i of |W_i^a x - W_i^b x|^2 dm``, in closed form from each body's
mass, first moment ``m c`` and second moment ``S = integral x x^T dm`` (body frame):
with ``A = R^a - R^b`` and ``b = p^a - p^b``, ``D_i = tr(A S A^T) + 2 b^T A m c + m |b|^2``.
Here it is the difference of the bodies' equivalent mass points (:mod:`.mass_points`),
``D_i = |Y_i^a - Y_i^b|^2`` with ``Y = X F``, ``F = [sqrt(m) c, L; sqrt(m), 0]`` and
``L L^T = S - m c c^T`` (the covariance of the body's mass about its COM): a sum of squares, the
residual form Gauss-Newton solvers want (the CasADi twin keeps the trace form, so their
agreement checks both).
"""
from __future__ import annotations

import torch

from ..character.model import Character
from .fk import world_states_by_level
from .mass_points import mass_points


def mass_displacement(ch: Character, qa: torch.Tensor, qb: torch.Tensor) -> torch.Tensor:
    """Mass displacement (T,) in kg m^2 between poses qa (T, n) and qb (T, n)."""
    r = displacement_residuals(mass_points(ch, world_states_by_level(ch, qa).X),
                               mass_points(ch, world_states_by_level(ch, qb).X))
    return (r * r).sum(dim=1)


def displacement_residuals(Ya: torch.Tensor, Yb: torch.Tensor) -> torch.Tensor:
    """Residuals (T, 12 B) whose squares sum, per row, to the mass displacement between two
    sets of body states given by their mass points (3, 4, B, T) (:func:`~.mass_points.mass_points`)."""
    return displacement_rows(Ya - Yb)


def displacement_rows(d: torch.Tensor) -> torch.Tensor:
    """Mass-point differences (or tangents) d (..., 3, 4, B, T) in the residuals' layout (..., T, 12 B)."""
    return d.movedim(-1, -4).reshape(*d.shape[:-4], d.shape[-1], -1)
