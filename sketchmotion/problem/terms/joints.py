"""Joint terms of every frame: unit quaternions and ball-joint rotation limits."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ...kinematics.dual import constant
from ...kinematics.fk import tables
from .base import Term, constants, f64, long, register, repeat


@register
@dataclass(frozen=True)
class QuaternionNorm(Term):
    """Every quaternion joint stays unit length at every frame (its scale is otherwise a free
    direction of the problem: the kinematics normalize)."""
    name: str

    separable = "unary"

    @classmethod
    def example(cls, problem, rng):
        return cls("quaternion_norm")

    def layout(self, problem):
        return repeat(range(problem.n_frames), len(tables(problem.character).quat_cols)), ()

    def torch(self, ctx):
        cols = tables(ctx.character).quat_cols
        q = ctx.q
        return ((q[:, cols] ** 2).sum(-1) - constant(1.0, q)).reshape(-1) if cols.numel() else q.new_zeros(0)

    def casadi(self, ctx):
        import casadi as ca
        cols = tables(ctx.character).quat_cols.numpy()
        sq = ctx.Q[cols.reshape(-1).tolist(), :] ** 2                    # (4J, T)
        return ca.vec(ca.DM(np.kron(np.eye(len(cols)), np.ones((1, 4)))) @ sq - 1)

    @classmethod
    def frame_jacobian(cls, terms, aux, lin, scale, out):
        cols = tables(lin.character).quat_cols                # d |q_j|^2 = 2 q_j . dq_j
        G = 2.0 * torch.einsum("tjc,ktjc->tkj", lin.q[:, cols], lin.dirs[:, :, cols])
        torch.mul(G, torch.as_tensor(scale).reshape(lin.T, 1, G.shape[2]), out=out)


@register
@dataclass(frozen=True)
class BallLimit(Term):
    """Each ball joint whose quaternion's w sits in column ``cols[j]`` rotates at most
    ``max_angles[j]`` (rad) from its zero pose at every frame: ``(cos th - cos m) / sin m >= 0``
    with ``cos th = 2 w^2 - 1`` on the unit quaternion, smooth everywhere (the angle itself is not
    at th = 0) and about ``m - th`` radians near the bound."""
    name: str
    cols: tuple[int, ...]
    max_angles: tuple[float, ...]

    sense = "inequality"
    separable = "unary"

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(a, b) (J,): the rows are ``a w^2 - b``."""
        m = np.asarray(self.max_angles, dtype=np.float64)
        return 2.0 / np.sin(m), (1.0 + np.cos(m)) / np.sin(m)

    @classmethod
    def example(cls, problem, rng):
        cols = tables(problem.character).quat_cols.numpy()[1:, 0]           # the ball joints (not the root)
        return cls("ball_limit", tuple(int(c) for c in cols[:3]), tuple(rng.uniform(0.2, 1.5, min(3, len(cols)))))

    def layout(self, problem):
        return repeat(range(problem.n_frames), len(self.cols)), ()

    def torch(self, ctx):
        cols, a, b = constants(self, lambda: (long(self.cols), *map(f64, self.coefficients())))
        return (constant(a, ctx.q) * ctx.q[:, cols] ** 2 - constant(b, ctx.q)).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        a, b = self.coefficients()
        w = ctx.Q[list(self.cols), :]                                         # (J, T)
        T = ctx.T
        return ca.vec(ca.DM(np.repeat(a[:, None], T, 1)) * w ** 2 - ca.DM(np.repeat(b[:, None], T, 1)))

    @classmethod
    def frame_jacobian(cls, terms, aux, lin, scale, out):
        Gs = []                                               # d (a w^2 - b) = 2 a w dw
        for t in terms:
            cols, a = list(t.cols), torch.as_tensor(t.coefficients()[0])
            Gs.append(torch.einsum("tj,ktj->tkj", 2.0 * a * lin.q[:, cols], lin.dirs[:, :, cols]))
        G = Gs[0] if len(Gs) == 1 else torch.cat(Gs, dim=2)
        torch.mul(G, torch.as_tensor(scale).reshape(lin.T, 1, G.shape[2]), out=out)

    def curvature(self, problem, q: np.ndarray, coef: np.ndarray, first_quat_step: int, nt: int) -> np.ndarray | None:
        """The positive semidefinite part of the rows' Hessians in the quaternions' rotation-vector
        steps, summed with the factors ``coef`` (T, J) (weight times residual; only the negative,
        active ones count), as diagonal frame blocks (T, n_t, n_t); None where no row is active.
        ``first_quat_step``: the first quaternion's step coordinate in a frame (3 per quaternion
        after it). A limit a w^2 - b of the quaternion (w, v) moved by q exp(d / 2) has the
        Hessian (a / 2)(v v^T - w^2 I) in d: a cone is round, and a step that slides along its
        boundary leaves it at second order (straight steps zigzag along an active limit). Kept:
        (a / 2) ``|coef|`` (w^2 across the rotation axis, max(cos th, 0) along it)."""
        c = np.minimum(coef, 0.0)
        if not c.any():
            return None
        a = self.coefficients()[0]
        qc = tables(problem.character).quat_cols.numpy()
        j = np.array([int(np.flatnonzero(qc[:, 0] == col)[0]) for col in self.cols])
        u = q[:, qc[j]]                                                      # (T, J, 4)
        u = u / np.linalg.norm(u, axis=-1, keepdims=True)
        w2, v = u[..., 0] ** 2, u[..., 1:]
        s2 = np.maximum((v * v).sum(-1), 1e-300)
        vv = v[..., :, None] * v[..., None, :] / s2[..., None, None]        # the axis' projector
        blk = (-0.5 * c * a)[..., None, None] * (w2[..., None, None] * (np.eye(3) - vv)
                                                   + np.maximum(w2 - s2, 0.0)[..., None, None] * vv)
        out = np.zeros((len(q), nt, nt))
        idx = first_quat_step + 3 * j[:, None] + np.arange(3)               # (J, 3) step coordinates
        out[:, idx[:, :, None], idx[:, None, :]] += blk
        return out
