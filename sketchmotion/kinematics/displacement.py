"""Mass displacement between two poses (Popovic & Witkin 1999; paper section 7).

``D = sum_i  integral over body i of |W_i^a x - W_i^b x|^2 dm``, in closed form from each body's
mass, first moment ``m c`` and second moment ``S = integral x x^T dm`` (body frame):
with ``A = R^a - R^b`` and ``b = p^a - p^b``, ``D_i = tr(A S A^T) + 2 b^T A m c + m |b|^2``.
"""
from __future__ import annotations

import torch

from ..character.model import Character
from .fk import forward_kinematics, tables


def mass_displacement(ch: Character, qa: torch.Tensor, qb: torch.Tensor) -> torch.Tensor:
    """Mass displacement (T,) in kg m^2 between poses qa (T, n) and qb (T, n)."""
    tb = tables(ch)
    dt = qa.dtype
    fa, fb = forward_kinematics(ch, qa), forward_kinematics(ch, qb)
    A = fa.R - fb.R
    b = fa.p - fb.p
    S = tb.second_moments.to(dt)
    mc = tb.masses.to(dt)[:, None] * tb.coms.to(dt)
    quad = torch.einsum("tbij,bjk,tbik->t", A, S, A)
    cross = 2 * torch.einsum("tbi,tbij,bj->t", b, A, mc)
    trans = torch.einsum("b,tbi->t", tb.masses.to(dt), b * b)
    return quad + cross + trans
