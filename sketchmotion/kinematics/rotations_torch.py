"""Differentiable rotation primitives (torch) that also return time derivatives.

Each function takes coordinates and, optionally, their time derivatives, and returns the
rotation matrices and their time derivatives (the product rule done by hand: forward-mode
velocities without a second pass, reverse-mode gradients through both). Layouts are
component-major: matrix indices first, then bodies and frames (see :func:`matmul_cm`).
"""
from __future__ import annotations

import torch

from .dual import constant


def _quat_tensor() -> torch.Tensor:
    """C (16, 9) with R(u) = (u u^T).flatten() @ C for unit quaternions u = (w, x, y, z)."""
    C = torch.zeros(4, 4, 3, 3, dtype=torch.float64)
    w, x, y, z = range(4)
    diag = {0: (w, x), 1: (w, y), 2: (w, z)}
    for i in range(3):                           # R_ii = w^2 + a_i^2 - (others)^2
        for a in range(4):
            C[a, a, i, i] = 1.0 if a in diag[i] else -1.0
    pairs = {(0, 1): [(x, y, 1), (w, z, -1)], (0, 2): [(x, z, 1), (w, y, 1)],
             (1, 0): [(x, y, 1), (w, z, 1)], (1, 2): [(y, z, 1), (w, x, -1)],
             (2, 0): [(x, z, 1), (w, y, -1)], (2, 1): [(y, z, 1), (w, x, 1)]}
    for (i, j), terms in pairs.items():          # 2ab = ab + ba keeps C symmetric in (a, b)
        for a, b, sgn in terms:
            C[a, b, i, j] = C[b, a, i, j] = float(sgn)
    return C.reshape(16, 9)


_QUAT_C = _quat_tensor()


def quat_matrix(q: torch.Tensor, dq: torch.Tensor | None = None):
    """Component-major: q (4, ...) (w, x, y, z), normalized here -> R (3, 3, ...), and dR if dq
    is given.

    R is linear in the outer product u u^T (one matmul for all quaternions); since the map is
    symmetric, dR = 2 C(du u^T)."""
    n = (q * q).sum(0, keepdim=True).sqrt()             # vector_norm over dim 0 is 10x slower
    u = q / n
    Ct = _QUAT_C.T.to(q.dtype)                                    # (9, 16)
    shape = (3, 3) + q.shape[1:]
    R = (Ct @ (u[:, None] * u[None]).reshape(16, -1)).reshape(shape)
    if dq is None:
        return R, None
    du = (dq - u * (u * dq).sum(0, keepdim=True)) / n
    dR = (Ct @ (2 * du[:, None] * u[None]).reshape(16, -1)).reshape(shape)
    return R, dR


def axis_matrix(theta: torch.Tensor, K: torch.Tensor, K2: torch.Tensor, dtheta: torch.Tensor | None = None):
    """Component-major rotations (3, 3, k, T) by theta (k, T) about fixed unit axes with skew
    matrices K (3, 3, k), K2 = K @ K."""
    s, c = torch.sin(theta), torch.cos(theta)
    # constants at theta's AD level: under the solver's forward mode a plain operand costs a
    # Python-level op (and imports torch._dynamo, 1.5 s, on first use)
    K, K2 = constant(K, theta)[..., None], constant(K2, theta)[..., None]
    R = constant(torch.eye(3, dtype=theta.dtype)[:, :, None, None], theta) + s * K + (1 - c) * K2
    if dtheta is None:
        return R, None
    return R, dtheta * (c * K + s * K2)


def matmul_cm(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Component-major batched product: A (i, j, ...) @ B (j, k, ...) -> (i, k, ...). For tiny
    matrices over many frames this broadcast multiply-and-sum over contiguous planes is several
    times faster than ``bmm`` on (..., i, j) stacks, forward and backward."""
    return (A.unsqueeze(2) * B.unsqueeze(0)).sum(1)


def cross(a: torch.Tensor, b: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """a x b along ``dim`` (size 3), by components. Under functorch's vmap and jvp (the solver's
    Jacobian) torch.linalg.cross runs a Python decomposition whose first call imports
    torch._dynamo: 800 modules, about a second of every process's first synthesis."""
    a0, a1, a2 = a.unbind(dim)
    b0, b1, b2 = b.unbind(dim)
    return torch.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], dim=dim)
