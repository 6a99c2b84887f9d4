"""How hard a constrained stage pushes: the reaction its linear-momentum curve asks of the
support, bounded (:class:`SupportForce`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...kinematics.dual import constant
from ...kinematics.momentum import GRAVITY
from .base import Term, constants, f64, register
from .ground import GroundMomentum


@register
@dataclass(frozen=True)
class SupportForce(Term):
    """The support's reaction per kilogram, ``(S_{k+1} - S_k) fps / M - g``, between consecutive
    intervals of the linear-momentum curve ``curve`` (a :class:`GroundMomentum`, the touch-down
    and take-off intervals included) is at most ``max_acceleration`` (m/s^2) in size. The
    curve is linear in its knots, so the rows, ``1 - |a_k|^2 / max_acceleration^2 >= 0``, read
    the curve's parameters only. Without it a landing may stop the body in one interval (the
    handspring's hands took 15 g): the motion the frames sample then has a velocity kink
    that no smooth motion between them follows (:mod:`sketchmotion.kinematics.between`).
    ``mass`` is the body's (kg). Listed among the inequalities it is hard; among the objectives
    it is soft: ``weight`` times the squared shortfalls."""
    name: str
    curve: GroundMomentum
    mass: float
    max_acceleration: float
    weight: float = 1.0

    sense = "inequality"

    def __post_init__(self):
        if self.curve.quantity != "linear":
            raise ValueError(f"{self.name}: a support force bounds a linear-momentum curve, got {self.curve.quantity!r}")
        if not self.max_acceleration > 0:
            raise ValueError(f"{self.name}: max_acceleration must be > 0 m/s^2, got {self.max_acceleration!r}")

    @classmethod
    def example(cls, problem, rng):
        curve = GroundMomentum("ground_linear:ex", tuple(range(problem.n_frames - 1)), "linear",
                               problem.add_param("force:ex:linear", 12), (0.0, -600.0, 0.0), (0.0, 0.0, 0.0),
                               scale=70.0, knots=(0.0, 0.3, 0.8, 1.0))
        # below g: at random knots some rows fall short, so the soft form is not trivially zero
        return cls("support_force:ex", curve, 70.0, float(rng.uniform(5.0, 9.0)), weight=2.0)

    def layout(self, problem):
        return np.full(len(self.curve.intervals) - 1, -1, np.int64), (self.curve.param,)

    def differences(self, fps: float) -> tuple[np.ndarray, np.ndarray]:
        """(D (4, K), d (K, 3)): the reactions per kilogram at the K = intervals - 1 steps,
        ``a = D.T @ knots + d``, divided by ``max_acceleration`` (so the rows are 1 - |a|^2)."""
        H, ramp = self.curve.basis(fps)
        u = fps / (self.mass * self.max_acceleration)
        return np.diff(H, axis=1) * u, np.diff(ramp, axis=0) * u - np.asarray(GRAVITY) / self.max_acceleration

    def torch(self, ctx):
        D, d = constants(self, lambda: tuple(map(f64, self.differences(ctx.fps))), ctx.fps)
        a = D.T @ ctx.param(self.curve.param).reshape(4, 3) + constant(d, ctx.q)
        return 1.0 - (a * a).sum(1)

    def casadi(self, ctx):
        import casadi as ca
        D, d = self.differences(ctx.fps)
        a = ca.reshape(ctx.param(self.curve.param), 3, 4) @ ca.DM(D) + ca.DM(d.T)      # (3, K)
        return 1.0 - ca.sum1(a * a).T
