"""How far each body turns between two frames (:class:`SegmentRotation`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...kinematics.dual import constant
from ...kinematics.fk import tables
from .base import Term, constants, f64, long, register, repeat


@register
@dataclass(frozen=True)
class SegmentRotation(Term):
    """Each body ``bodies[j]`` turns at most ``max_angles[j]`` (rad, its world orientation) between
    the two frames of every interval in ``intervals`` (interval t: frames t, t + 1). The rows,
    interval by interval and body by body, are ``(cos th - cos m) / sin m >= 0`` with
    ``cos th = (tr(R_t^T R_{t+1}) - 1) / 2``: smooth everywhere and about ``m - th`` radians near
    the bound. It keeps the frames a fine enough sampling of the motion for the interval momentum
    to mean what it says (:mod:`sketchmotion.kinematics.between`). Listed among the inequalities
    it is hard; among the objectives it is soft: ``weight`` times the squared shortfalls."""
    name: str
    intervals: tuple[int, ...]
    bodies: tuple[int, ...]
    max_angles: tuple[float, ...]
    weight: float = 1.0

    sense = "inequality"

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(a, b) (J,): the rows are ``a tr(R_t^T R_{t+1}) - b``."""
        m = np.asarray(self.max_angles, dtype=np.float64)
        return 0.5 / np.sin(m), (0.5 + np.cos(m)) / np.sin(m)

    @classmethod
    def example(cls, problem, rng):
        B = problem.character.n_bodies
        return cls("segment_rotation:ex", tuple(range(problem.n_frames - 1)), (0, B // 2, B - 1),
                   tuple(rng.uniform(0.05, 0.3, 3)), weight=4.0)

    def layout(self, problem):
        return repeat(self.intervals, len(self.bodies)), ()        # interval a: frames a, a + 1

    def turn_frames(self):
        at = np.asarray(self.intervals)
        return np.unique(np.concatenate([at, at + 1]))

    def torch(self, ctx):
        f, lvl, a, b = constants(self, lambda: (long(self.intervals), tables(ctx.character).perm[list(self.bodies)],
                                                *map(f64, self.coefficients())))
        rot = ctx.rotations()
        R0, R1 = rot(f)[:, :, lvl], rot(f + 1)[:, :, lvl]
        tr = (R0 * R1).sum((0, 1))                                           # (J, F): tr(R_t^T R_t+1)
        return (constant(a[:, None], ctx.q) * tr - constant(b[:, None], ctx.q)).T.reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        a, b = self.coefficients()
        f = list(self.intervals)
        R9 = ctx.R9
        tr = ca.vertcat(*[ca.sum1(R9[9 * k:9 * k + 9, f] * R9[9 * k:9 * k + 9, [i + 1 for i in f]])
                          for k in self.bodies])                                # (J, F)
        return ca.vec(ca.DM(np.repeat(a[:, None], len(f), 1)) * tr - ca.DM(np.repeat(b[:, None], len(f), 1)))
