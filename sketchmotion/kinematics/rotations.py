"""Differentiable rotation primitives (torch) that also return time derivatives.

Each function takes coordinates and, optionally, their time derivatives, and returns the
rotation matrices and their time derivatives (the product rule done by hand: forward-mode
velocities without a second pass, reverse-mode gradients through both).
"""
from __future__ import annotations

import torch


def quat_matrix(q: torch.Tensor, dq: torch.Tensor | None = None):
    """q: (..., 4) (w, x, y, z), normalized here -> R (..., 3, 3), and dR if dq is given."""
    n = torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    u = q / n
    w, x, y, z = u.unbind(-1)
    R = torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(q.shape[:-1] + (3, 3))
    if dq is None:
        return R, None
    du = (dq - u * (u * dq).sum(-1, keepdim=True)) / n
    dw, dx, dy, dz = du.unbind(-1)
    dR = torch.stack([
        -4 * (y * dy + z * dz), 2 * (dx * y + x * dy - dw * z - w * dz), 2 * (dx * z + x * dz + dw * y + w * dy),
        2 * (dx * y + x * dy + dw * z + w * dz), -4 * (x * dx + z * dz), 2 * (dy * z + y * dz - dw * x - w * dx),
        2 * (dx * z + x * dz - dw * y - w * dy), 2 * (dy * z + y * dz + dw * x + w * dx), -4 * (x * dx + y * dy),
    ], dim=-1).reshape(q.shape[:-1] + (3, 3))
    return R, dR


def axis_matrix(theta: torch.Tensor, K: torch.Tensor, dtheta: torch.Tensor | None = None):
    """Rotations by theta (..., k) about fixed unit axes whose skew matrices are K (k, 3, 3)."""
    s = torch.sin(theta)[..., None, None]
    c = torch.cos(theta)[..., None, None]
    K2 = K @ K
    eye = torch.eye(3, dtype=theta.dtype)
    R = eye + s * K + (1 - c) * K2
    if dtheta is None:
        return R, None
    return R, dtheta[..., None, None] * (c * K + s * K2)


def vee(A: torch.Tensor) -> torch.Tensor:
    """The vector w of the skew part of A (..., 3, 3): A - A^T = 2 [w]x."""
    return 0.5 * torch.stack([A[..., 2, 1] - A[..., 1, 2], A[..., 0, 2] - A[..., 2, 0],
                              A[..., 1, 0] - A[..., 0, 1]], dim=-1)
