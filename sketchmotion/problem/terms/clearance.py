"""Ground clearance: sole points stay above the floor."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ...kinematics.dual import constant
from ...kinematics.fk import homogeneous
from .base import Term, constants, f64, register, repeat


@register
@dataclass(frozen=True)
class GroundClearance(Term):
    """Sole points (body frame, (K, 3)) stay above the floor y = ``floor`` at every frame, and
    ``margin[t]`` above it where a margin is given (one per frame: the clearance of a foot the
    sketch swings through a ground stage, ``build.SWING_CLEARANCE``)."""
    name: str
    body: int
    points: tuple[tuple[float, float, float], ...]
    floor: float = 0.0
    margin: tuple[float, ...] = ()

    sense = "inequality"
    separable = "unary"

    def lowest(self) -> np.ndarray:
        """The lowest height allowed, broadcasting against heights (T, K): () or (T, 1)."""
        if not self.margin:
            return np.asarray(self.floor, dtype=np.float64)
        return self.floor + np.asarray(self.margin, dtype=np.float64)[:, None]

    @classmethod
    def example(cls, problem, rng):
        pts = tuple(tuple(map(float, p)) for p in rng.normal(scale=0.1, size=(3, 3)))
        return cls("clearance:ex", problem.character.n_bodies // 2, pts, floor=0.05,
                   margin=tuple(rng.uniform(0, 0.05, problem.n_frames)))

    def layout(self, problem):
        return repeat(range(problem.n_frames), len(self.points)), ()

    def torch(self, ctx):
        pts = constants(self, lambda: homogeneous(f64(self.points).reshape(-1, 3)))
        y = (pts @ ctx.X[1, :, int(ctx.pos[self.body])]).T                           # (T, K) heights
        return (y - constant(self.lowest(), ctx.q)).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        ys = ca.vertcat(*[ctx.body_point(self.body, x)[1, :] for x in self.points])   # (K, T)
        low = self.lowest()
        return ca.vec(ys - (float(low) if low.ndim == 0 else ca.repmat(ca.DM(low[:, 0]).T, len(self.points), 1)))

    @classmethod
    def frame_table(cls, terms, where, T, sentinel):
        table, rows, _ = super().frame_table(terms, where, T, sentinel)    # every sole point as one block
        aux = (torch.as_tensor(np.concatenate([[t.body] * len(t.points) for t in terms])),
               f64(np.concatenate([np.c_[np.asarray(t.points, float), np.ones(len(t.points))] for t in terms])))
        return table, rows, aux

    @classmethod
    def frame_jacobian(cls, terms, aux, lin, scale, out):
        """The sole points' heights' derivatives, (T, n_t, K)."""
        bodies, points = aux
        level = lin.level(bodies)
        p = torch.einsum("iakt,ka->itk", lin.X[:, :, level], points)                     # (3, T, K)
        G = lin.point_tangents(p, level, None, axis=1).transpose(0, 1)                  # (T, nt, K)
        torch.mul(G, torch.as_tensor(scale).reshape(lin.T, 1, G.shape[2]), out=out)
