"""Mass displacement between two poses (Popovic & Witkin 1999; paper section 7).

``D = sum_i  integral over body i of |W_i^a x - W_i^b x|^2 dm``, in closed form from each body's
mass, first moment ``m c`` and second moment ``S = integral x x^T dm`` (body frame):
with ``A = R^a - R^b`` and ``b = p^a - p^b``, ``D_i = tr(A S A^T) + 2 b^T A m c + m |b|^2``.
Here it is computed as ``D_i = m |A c + b|^2 + |A L|_F^2`` with ``L L^T = S - m c c^T`` (the
covariance of the body's mass about its COM): a sum of squares, the residual form Gauss-Newton
solvers want (the CasADi twin keeps the trace form, so their agreement checks both).
"""
from __future__ import annotations

import weakref

import numpy as np
import torch

from ..character.model import Character
from .fk import BodyStates, forward_kinematics, tables


def mass_displacement(ch: Character, qa: torch.Tensor, qb: torch.Tensor) -> torch.Tensor:
    """Mass displacement (T,) in kg m^2 between poses qa (T, n) and qb (T, n)."""
    r = displacement_residuals(ch, forward_kinematics(ch, qa), forward_kinematics(ch, qb))
    return (r * r).sum(dim=1)


_factors: "weakref.WeakKeyDictionary[Character, tuple]" = weakref.WeakKeyDictionary()


def _displacement_factors(ch: Character):
    """sqrt(m) (B,) and L (B, 3, 3) with L L^T the mass covariance of each body about its COM."""
    f = _factors.get(ch)
    if f is None:
        tb = tables(ch)
        m, c = tb.masses.numpy(), tb.coms.numpy()
        cov = tb.second_moments.numpy() - m[:, None, None] * np.einsum("bi,bj->bij", c, c)
        w, V = np.linalg.eigh(0.5 * (cov + cov.transpose(0, 2, 1)))
        L = V * np.sqrt(np.clip(w, 0.0, None))[:, None, :]
        f = _factors[ch] = (torch.as_tensor(np.sqrt(m)), torch.as_tensor(L))
    return f


def displacement_residuals(ch: Character, fa: BodyStates, fb: BodyStates) -> torch.Tensor:
    """Residuals (T, 12 B) whose squares sum, per row, to the mass displacement between the
    body states fa and fb (T frames each)."""
    tb = tables(ch)
    dt = fa.p.dtype
    sm, L = (x.to(dt) for x in _displacement_factors(ch))
    A = fa.R - fb.R
    lin = sm[:, None] * ((A @ tb.coms.to(dt)[..., None])[..., 0] + fa.p - fb.p)    # (T, B, 3)
    return torch.cat([lin.flatten(1), (A @ L).flatten(1)], dim=1)
