"""A flight's ballistic terms (section 6.1): the COM's parabola, the linear momentum that goes
with it across the take-off and touch-down, constant angular momentum."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ...kinematics.dual import constant
from ...kinematics.momentum import GRAVITY
from .base import Term, constants, f64, long, register, repeat


def flight_times(at, start, fps):
    """A flight term's rows (frames or intervals), their times tau (F, 1) since ``start`` (s;
    an interval's time is its middle) and g tau^2 (F, 3)."""
    f = np.asarray(at)
    tau = f64((f - start) / fps)[:, None]
    return long(f), tau, torch.as_tensor(GRAVITY, dtype=torch.float64) * tau ** 2


@register
@dataclass(frozen=True)
class FlightCOM(Term):
    """COM on a parabola over the flight ``frames``; parameter ``param`` = (c0 (3), v0 (3)) at
    the stage's first frame."""
    name: str
    frames: tuple[int, ...]
    param: str

    @classmethod
    def example(cls, problem, rng):
        return cls("flight_com:ex", (1, 2, 3, 4), problem.add_param("flight:ex:com", 6))

    def layout(self, problem):
        return repeat(self.frames, 3), (self.param,)

    def torch(self, ctx):
        c0, v0 = ctx.param(self.param).reshape(2, 3)
        f, tau, fall = constants(self, lambda: flight_times(self.frames, self.frames[0], ctx.fps), ctx.fps)
        return (ctx.com[f] - (c0 + tau @ v0[None] + constant(0.5 * fall, ctx.q))).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        f = list(self.frames)
        pp = ctx.param(self.param)
        tau = ca.DM(((np.asarray(f) - f[0]) / ctx.fps)[None])
        return ca.vec(ctx.C[:, f] - (pp[0:3] @ ca.DM.ones(1, len(f)) + pp[3:6] @ tau + 0.5 * ca.DM(GRAVITY) @ tau ** 2))


@register
@dataclass(frozen=True)
class FlightMomentum(Term):
    """Linear momentum ``P_t = M (v0 + g (t + 1/2 - first) / fps)`` over the ``intervals`` next
    to the flight that starts at frame ``first`` (interval t: frames t, t + 1; see
    :func:`~sketchmotion.kinematics.interval_momentum`), the ones that span its take-off and
    touch-down; parameter ``param`` as :class:`FlightCOM`'s. The value half of the C1 continuity
    between a flight and its neighbouring ground curves (without it the takeoff impulse could
    hide between two frames)."""
    name: str
    intervals: tuple[int, ...]
    first: int
    param: str
    scale: float = 1.0

    @classmethod
    def example(cls, problem, rng):
        return cls("flight_momentum:ex", (0, 1, 4), 1, problem.add_param("flight:ex:momentum", 6), scale=70.0)

    def layout(self, problem):
        return repeat(self.intervals, 3), (self.param,)

    def torch(self, ctx):
        v0 = ctx.param(self.param)[3:6]
        f, tau, _ = constants(self, lambda: flight_times(self.intervals, self.first - 0.5, ctx.fps), ctx.fps)
        g = torch.as_tensor(GRAVITY, dtype=ctx.q.dtype)
        return (ctx.mom.linear[f] - (v0 + constant(g * tau, ctx.q)) * constant(ctx.total_mass, ctx.q)).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        f = list(self.intervals)
        tau = ca.DM(((np.asarray(f) + 0.5 - self.first) / ctx.fps)[None])
        return ca.vec(ctx.Lin[:, f] - ctx.M * (ctx.param(self.param)[3:6] @ ca.DM.ones(1, len(f)) + ca.DM(GRAVITY) @ tau))


@register
@dataclass(frozen=True)
class FlightAngularMomentum(Term):
    """Constant angular momentum about the COM over ``intervals`` (those of a flight and the two
    that span its ends); parameter ``param`` = L (3). ``scale`` (kg m^2/s) divides the residual
    for solvers."""
    name: str
    intervals: tuple[int, ...]
    param: str
    scale: float = 1.0

    @classmethod
    def example(cls, problem, rng):
        return cls("flight_angmom:ex", (0, 1, 2, 3), problem.add_param("flight:ex:L", 3), scale=7.0)

    def layout(self, problem):
        return repeat(self.intervals, 3), (self.param,)

    def torch(self, ctx):
        f = constants(self, lambda: long(self.intervals))
        return (ctx.mom.angular[f] - ctx.param(self.param)).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        f = list(self.intervals)
        return ca.vec(ctx.Ang[:, f] - ctx.param(self.param) @ ca.DM.ones(1, len(f)))
