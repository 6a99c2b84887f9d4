"""Sliding contacts (section 4.2): a body point held to a line or a plane in world space and
free to move along it."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ...kinematics.dual import constant
from .base import Term, constants, f64, long, register, repeat


def across(axis, shape: str) -> tuple[tuple[float, float, float], ...]:
    """The unit normals across a line of direction ``axis`` (two, the first as near the world's
    vertical as the line allows) or of a plane of normal ``axis`` (one); ValueError for a
    direction that is not a finite, nonzero vector."""
    a = np.asarray(axis, dtype=np.float64)
    norm = float(np.linalg.norm(a)) if a.shape == (3,) and np.all(np.isfinite(a)) else 0.0
    if norm < 1e-9:
        raise ValueError(f"a sliding {shape} needs a finite, nonzero {'direction' if shape == 'line' else 'normal'}, "
                         f"got {axis!r}")
    a = a / norm
    if shape == "plane":
        return (tuple(map(float, a)),)
    up = np.array([0.0, 1.0, 0.0]) - a[1] * a          # the vertical's part across the line
    if np.linalg.norm(up) < 1e-6:                       # a vertical line: any horizontal pair
        up = np.array([1.0, 0.0, 0.0]) - a[0] * a
    n1 = up / np.linalg.norm(up)
    n2 = np.cross(a, n1)
    return tuple(map(float, n1)), tuple(map(float, n2))


@register
@dataclass(frozen=True)
class SlidingPoint(Term):
    """The body point ``local`` (body frame) stays on the line or plane through ``origin``
    (world) over ``frames``, free to move along it: per frame the rows ``n . (X_t [local; 1] -
    origin)`` for each unit vector n of ``normals`` (two across a line, one along a plane's
    normal: :func:`across`), metres."""
    name: str
    body: int
    local: tuple[float, float, float]
    origin: tuple[float, float, float]
    normals: tuple[tuple[float, float, float], ...]
    frames: tuple[int, ...]

    separable = "unary"

    @classmethod
    def example(cls, problem, rng):
        return cls("sliding:ex", problem.character.n_bodies - 2, tuple(rng.normal(scale=0.1, size=3)),
                   tuple(rng.normal(size=3)), across(rng.normal(size=3), "line"), (1, 2, 3, 5))

    def layout(self, problem):
        return repeat(self.frames, len(self.normals)), ()

    def _constants(self):
        return constants(self, lambda: (long(self.frames), f64((*self.local, 1.0)), f64(self.origin),
                                        f64(self.normals)))

    def torch(self, ctx):
        f, local, origin, N = self._constants()
        p = torch.einsum("iaf,a->fi", ctx.X[:, :, int(ctx.pos[self.body])][..., f], local)      # (F, 3)
        return ((p - constant(origin, ctx.q)) @ constant(N, ctx.q).T).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        p = ctx.body_point(self.body, self.local)[:, list(self.frames)]                          # (3, F)
        return ca.vec(ca.DM(np.asarray(self.normals)) @ (p - ca.DM(self.origin) @ ca.DM.ones(1, len(self.frames))))

    @classmethod
    def frame_table(cls, terms, where, T, sentinel):
        """Each term's rows on its frames, a block of its normals' width (the sentinel elsewhere)."""
        blocks = []
        for t in terms:
            K = len(t.normals)
            block = np.full((T, K), sentinel, np.int64)
            block[list(t.frames)] = where[id(t)].reshape(-1, K)
            blocks.append(block)
        table = np.concatenate(blocks, axis=1)
        return table, np.concatenate([where[id(t)] for t in terms]), None

    @classmethod
    def frame_jacobian(cls, terms, aux, lin, scale, out):
        out.zero_()
        col, at = 0, 0
        for t in terms:
            f, local, _, N = t._constants()
            K = len(t.normals)
            level = lin.level(torch.as_tensor([t.body]))
            p = torch.einsum("iaf,a->if", lin.X[:, :, level[0]][..., f], local)                  # (3, F)
            D = lin.point_tangents(p, level.expand(len(f)), f)                                  # (nt, 3, F)
            G = torch.einsum("kif,ji->fkj", D, N)                                               # (F, nt, K)
            s = torch.as_tensor(scale[at:at + len(f) * K]).reshape(len(f), 1, K)
            out[f, :, col:col + K] = G * s
            col, at = col + K, at + len(f) * K
