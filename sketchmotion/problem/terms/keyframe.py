"""Keyframes: q[frame, dof] = value, hard (a sketch's hard keys) or soft (transition poses,
rest poses, soft keys)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...kinematics.dual import constant
from .base import Term, f64, group_constants, long, register, split


@register
@dataclass(frozen=True)
class Keyframe(Term):
    """q[frame, dof] = value for each (frame, dof, value). Listed among the equalities it is hard;
    listed among the objectives it is soft: ``weight`` times the squared differences."""
    name: str
    frames: tuple[int, ...]
    dofs: tuple[int, ...]
    values: tuple[float, ...]
    hard: bool = True
    weight: float = 1.0

    @classmethod
    def example(cls, problem, rng):
        return cls("keyframe:ex", (1, 3, 3), (0, 1, problem.q_sketch.shape[1] - 1), tuple(rng.normal(size=3)))

    def layout(self, problem):
        return np.asarray(self.frames, dtype=np.int64), ()

    @classmethod
    def torch_rows(cls, terms, ctx):
        f, d, v, sizes = group_constants(terms, lambda ts: (
            long(np.concatenate([t.frames for t in ts])), long(np.concatenate([t.dofs for t in ts])),
            f64(np.concatenate([t.values for t in ts])), [len(t.dofs) for t in ts]))
        return split(ctx.q[f, d] - constant(v, ctx.q), sizes)

    def casadi(self, ctx):
        import casadi as ca
        return ca.vertcat(*[ctx.Q[d, fr] - v for fr, d, v in zip(self.frames, self.dofs, self.values)])
