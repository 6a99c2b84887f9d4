"""Each body's mass as four equivalent points (the quadratic moments of the mass, exactly).

With ``F F^T`` the homogeneous second moment of a body (the integral of ``[s; 1][s; 1]^T dm``
over its body-frame points s; :attr:`~.fk.Tables.mass_factors`), any quantity quadratic in the
world positions ``x = X [s; 1]`` of its points integrates to a sum over the four columns of
``Y = X F``: the integral of ``x_a x x_b`` is ``sum_j Y_a[:, j] x Y_b[:, j]``, the mass
displacement between two states is ``|Y_a - Y_b|^2``, and ``Y[:, 0] = sqrt(m) c`` (world COM
times root mass). So COM, angular momentum and mass displacement need one product with a
constant per body, and the rest is elementwise (cheap under the solver's forward-mode vmap).
"""
from __future__ import annotations

import torch

from ..character.model import Character
from .dual import constant, is_transformed
from .fk import tables
from .rotations_torch import matmul_cm


def mass_points(ch: Character, X: torch.Tensor, bodies: torch.Tensor | None = None) -> torch.Tensor:
    """Y = X F (3, 4, B, T) from body transforms X (3, 4, B, T) of :func:`~.fk.world_states_by_level`;
    with ``bodies`` (level positions), X's third axis holds those bodies (repeats allowed)."""
    F = tables(ch).mass_factors.to(X.dtype)                               # (4, 4, B, 1)
    if bodies is not None:
        F = F[:, :, bodies]
    if not is_transformed(X):
        return matmul_cm(X, F)                                            # fewest ops: one pass
    # vmapped over hundreds of tangents in the solver's Jacobian: four broadcast products, not
    # one (3, 4, 4, B, T) intermediate per tangent
    F = constant(F, X)
    Y = X[:, 0:1] * F[0:1]
    for j in range(1, 4):
        Y = Y + X[:, j:j + 1] * F[j:j + 1]
    return Y


def cross_sum(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """sum over all axes but the first and last of ``a x b`` (cross product along the first
    axis, size 3): (3, T)."""
    a0, a1, a2 = a.unbind(0)
    b0, b1, b2 = b.unbind(0)
    dims = tuple(range(a0.ndim - 1))
    return torch.stack([(a1 * b2 - a2 * b1).sum(dims), (a2 * b0 - a0 * b2).sum(dims), (a0 * b1 - a1 * b0).sum(dims)])
