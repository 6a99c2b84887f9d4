"""Positional contacts: a body point held at a world point over a stage (section 4.1)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ...kinematics.dual import constant
from .base import Term, f64, group_constants, long, register, repeat, split


@register
@dataclass(frozen=True)
class ContactPoint(Term):
    """The body point ``local`` (body frame) stays at ``world`` over ``frames`` (positional)."""
    name: str
    body: int
    local: tuple[float, float, float]
    world: tuple[float, float, float]
    frames: tuple[int, ...]

    separable = "unary"

    @classmethod
    def example(cls, problem, rng):
        return cls("contact:ex", problem.character.n_bodies - 1, tuple(rng.normal(scale=0.1, size=3)),
                   tuple(rng.normal(size=3)), (0, 1, 2, 4))

    def layout(self, problem):
        return repeat(self.frames, 3), ()

    @classmethod
    def torch_rows(cls, terms, ctx):
        # one gather over all contacts: a problem has dozens of them
        def make(ts):
            sizes = [len(t.frames) for t in ts]
            return (sizes, long(np.repeat([t.body for t in ts], sizes)), long(np.concatenate([t.frames for t in ts])),
                    f64(np.repeat([(*t.local, 1.0) for t in ts], sizes, axis=0)),
                    f64(np.repeat([t.world for t in ts], sizes, axis=0)))
        sizes, bodies, frame, loc, world = group_constants(terms, make)
        body = torch.as_tensor(ctx.pos)[bodies]
        r = (ctx.X[:, :, body, frame].permute(2, 0, 1) @ loc[:, :, None])[..., 0] - constant(world, ctx.q)   # (R, 3)
        return [p.reshape(-1) for p in split(r, sizes)]

    def casadi(self, ctx):
        import casadi as ca
        return ca.vec(ctx.body_point(self.body, self.local)[:, list(self.frames)] - ca.DM(self.world))

    @classmethod
    def frame_table(cls, terms, where, T, sentinel):
        """Every contact's row triples on their frames, padded to the busiest frame's count."""
        sizes = [len(t.frames) for t in terms]
        frames = np.concatenate([t.frames for t in terms]).astype(np.int64)
        rows = np.concatenate([where[id(t)] for t in terms])
        order = np.argsort(frames, kind="stable")
        rank = np.empty(len(frames), np.int64)
        rank[order] = np.arange(len(frames)) - np.searchsorted(frames[order], frames[order])
        per = int(rank.max()) + 1
        table = np.full((T * per, 3), sentinel, np.int64)
        table[frames * per + rank] = rows.reshape(-1, 3)
        aux = (torch.as_tensor(np.repeat([t.body for t in terms], sizes)), f64(np.repeat([(*t.local, 1.0) for t in terms],
               sizes, axis=0)), torch.as_tensor(frames), torch.as_tensor(rank), per)
        return table.reshape(T, 3 * per), rows, aux

    @classmethod
    def frame_jacobian(cls, terms, aux, lin, scale, out):
        """d(X_body(t) [local; 1]) per row triple, on its frame's slot."""
        bodies, local, f, rank, per = aux
        level = lin.level(bodies)
        p = torch.einsum("iar,ra->ir", lin.X[:, :, level, f], local)
        G = lin.point_tangents(p, level, f).permute(2, 0, 1) * torch.as_tensor(scale).reshape(-1, 1, 3)
        out.zero_()
        out.unflatten(2, (per, 3))[f, :, rank] = G
