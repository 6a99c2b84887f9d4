"""The centre of pressure that a ground stage's momentum curves imply, kept over its support."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ...kinematics.dual import constant
from ...kinematics.momentum import GRAVITY
from .base import Term, constants, f64, long, register, repeat
from .ground import curve_basis


def pressure_rows(c, dlin, tau, bounds, floor: float, Mg: float) -> list:
    """:class:`CenterOfPressure`'s five rows from components (x, y, z) of the COM ``c``, of the
    linear curve's derivative ``dlin`` (gravity not in it) and of the torque ``tau``, and the
    box sides ``bounds`` (x_lo, x_hi, z_lo, z_hi); ``Mg`` = M ``|g|``. Plain arithmetic, so torch
    tensors and CasADi expressions give the same rows. With d = (centre of pressure - c), on the
    floor: d x F = tau, so d_z = (d_y F_z - tau_x) / F_y and d_x = (tau_z + d_y F_x) / F_y."""
    (cx, cy, cz), (tx, _, tz), (xlo, xhi, zlo, zhi) = c, tau, bounds
    Fx, Fy, Fz = dlin[0], dlin[1] + Mg, dlin[2]
    dy = floor - cy
    ux, uz = tz + dy * Fx, dy * Fz - tx          # F_y times the centre of pressure's offset from c
    return [(Fy * (cx - xlo) + ux) / Mg, (Fy * (xhi - cx) - ux) / Mg,
            (Fy * (cz - zlo) + uz) / Mg, (Fy * (zhi - cz) - uz) / Mg, Fy / Mg]


@register
@dataclass(frozen=True)
class CenterOfPressure(Term):
    """The centre of pressure that a ground stage's momentum curves imply lies over its support
    on each of the ``intervals`` (interval t: frames t, t + 1): with the ground force
    ``F = dS_linear/dt - M g`` and the torque about the COM ``dS_angular/dt`` at the interval's
    middle (the curves :class:`~.ground.GroundMomentum` gives, parameters ``linear`` and
    ``angular``, neighbours in the parameter vector), the point of the floor (height ``floor``)
    through which F gives that torque lies in the box ``bounds`` (x_lo, x_hi, z_lo, z_hi per
    interval, world), and F pushes (F_y >= 0). Rows per interval (>= 0, metres: multiplied by
    ``F_y / (M |g|)``): the four box sides, then ``F_y / (M |g|)``. Listed among the inequalities it is
    hard; among the objectives it is soft: ``weight`` times the squared shortfalls."""
    name: str
    intervals: tuple[int, ...]
    linear: str
    angular: str
    bounds: tuple[tuple[float, float, float, float], ...]
    span: tuple[float, float]            # the curves' first and last interval middles (s)
    knots: tuple[float, float, float, float]
    slope_in: tuple[float, float, float]  # the linear curve's end slopes (the angular one's are 0)
    slope_out: tuple[float, float, float]
    floor: float = 0.0
    weight: float = 1.0

    sense = "inequality"

    @classmethod
    def example(cls, problem, rng):
        lin, ang = problem.add_param("ground:ex:lin", 12), problem.add_param("ground:ex:ang", 12)
        iv = tuple(range(1, problem.n_frames - 2))
        box = tuple((-0.2 + 0.01 * i, 0.15, -0.1, 0.25) for i in range(len(iv)))
        return cls("pressure:ex", iv, lin, ang, box, ((iv[0] + 0.5) / problem.fps, (iv[-1] + 1.5) / problem.fps),
                   (0.0, 0.6, 0.93, 1.0), (0.0, -500.0, 0.0), (10.0, 20.0, 0.0), floor=0.02, weight=2.0)

    def layout(self, problem):
        return repeat(self.intervals, 5), (self.linear, self.angular)

    def tables(self, fps: float):
        """The curves' derivative map at the intervals' middles: Hd (4, F), and the linear
        curve's slope part (F, 3)."""
        mid = (np.asarray(self.intervals) + 0.5) / fps
        Hd, h_in, h_out = curve_basis(mid, *self.span, self.knots, derivative=True)
        return Hd, h_in[:, None] * np.asarray(self.slope_in) + h_out[:, None] * np.asarray(self.slope_out)

    def torch(self, ctx):
        f, Hd, ramp, box = constants(self, lambda: (long(self.intervals), *map(f64, self.tables(ctx.fps)),
                                                    f64(self.bounds)), ctx.fps)
        dlin = Hd.T @ ctx.param(self.linear).reshape(4, 3) + constant(ramp, ctx.q)
        tau = Hd.T @ ctx.param(self.angular).reshape(4, 3)
        c = 0.5 * (ctx.com[f] + ctx.com[f + 1])
        rows = pressure_rows(c.unbind(1), dlin.unbind(1), tau.unbind(1), constant(box, ctx.q).unbind(1), self.floor,
                             -GRAVITY[1] * ctx.total_mass)
        return torch.stack(rows, dim=1).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        f = list(self.intervals)
        Hd, ramp = self.tables(ctx.fps)
        dlin = ca.reshape(ctx.param(self.linear), 3, 4) @ ca.DM(Hd) + ca.DM(ramp.T)          # (3, F)
        tau = ca.reshape(ctx.param(self.angular), 3, 4) @ ca.DM(Hd)
        c = 0.5 * (ctx.C[:, f] + ctx.C[:, [k + 1 for k in f]])
        box = ca.DM(np.asarray(self.bounds, dtype=np.float64).T)                          # (4, F)
        rows = pressure_rows([c[k, :] for k in range(3)], [dlin[k, :] for k in range(3)], [tau[k, :] for k in range(3)],
                             [box[k, :] for k in range(4)], self.floor, -GRAVITY[1] * ctx.M)
        return ca.vec(ca.vertcat(*rows))
