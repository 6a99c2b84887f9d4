"""A constrained stage's momentum curves (section 6.2, figure 6): the curve terms, their fixed
ends and their shape conditions."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from ...kinematics.dual import constant
from .base import Term, f64, group_constants, long, register, repeat, split


def curve_basis(t: np.ndarray, t0: float, t1: float, fractions=(0.0, 1 / 3, 2 / 3, 1.0), derivative: bool = False):
    """Figure 6's curve as a linear map of its knot values and end slopes: at times t (F,),
    ``S(t) = H.T @ knots + h_in slope_in + h_out slope_out`` with H (4, F), h_in, h_out (F,):
    a C1 piecewise cubic Hermite through knots at t0 + fractions (t1 - t0), flat at the two
    inner knots (the extremes p2, p3) and with the given slopes at the ends. With
    ``derivative`` the same map for dS/dt."""
    t = np.asarray(t, dtype=np.float64)
    knots = [t0 + f * (t1 - t0) for f in fractions]
    H = np.zeros((4, len(t)))
    h_in, h_out = np.zeros(len(t)), np.zeros(len(t))
    seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, 2)
    for i, (ti, j) in enumerate(zip(t, seg)):
        dt = knots[j + 1] - knots[j]
        s = (ti - knots[j]) / dt
        if derivative:
            H[j, i] += (6 * s ** 2 - 6 * s) / dt
            H[j + 1, i] += (6 * s - 6 * s ** 2) / dt
            if j == 0:
                h_in[i] = 3 * s ** 2 - 4 * s + 1
            if j == 2:
                h_out[i] = 3 * s ** 2 - 2 * s
            continue
        H[j, i] += 2 * s ** 3 - 3 * s ** 2 + 1
        H[j + 1, i] += -2 * s ** 3 + 3 * s ** 2
        if j == 0:
            h_in[i] = (s ** 3 - 2 * s ** 2 + s) * dt
        if j == 2:
            h_out[i] = (s ** 3 - s ** 2) * dt
    return H, h_in, h_out


@lru_cache(maxsize=256)
def _basis(t: tuple, t0: float, t1: float, fractions: tuple):
    # a solve evaluates every curve at the same times hundreds of times (the basis is a Python loop)
    return tuple(torch.as_tensor(a) for a in curve_basis(np.asarray(t), t0, t1, fractions))


def curve(t, t0: float, t1: float, p: torch.Tensor, m_in: torch.Tensor, m_out: torch.Tensor,
          fractions=(0.0, 1 / 3, 2 / 3, 1.0)) -> torch.Tensor:
    """Figure 6's curve (:func:`curve_basis`) at times t (F,) for knot values p (4, 3) and end
    slopes m_in, m_out (3,): (F, 3)."""
    H, h_in, h_out = _basis(tuple(map(float, t)), float(t0), float(t1), tuple(fractions))
    return H.T @ p + constant(h_in[:, None] * m_in + h_out[:, None] * m_out, p)


def param_index(problem, names) -> torch.Tensor:
    """(n, size) positions in params of each named block (blocks of one size)."""
    return long([problem.params[nm][0] + np.arange(problem.params[nm][1]) for nm in names])


@register
@dataclass(frozen=True)
class GroundMomentum(Term):
    """Linear (``quantity='linear'``) or angular momentum over a constrained stage's ``intervals``
    follows the curve S of figure 6: a C1 piecewise cubic through knots p1..p4 at the fractions
    ``knots`` of the time from the first interval's middle to the last's (the paper's figure:
    start, 1/3, 2/3, end), flat at p2 and p3, with end slopes ``slope_in``/``slope_out`` (M g
    next to flight for linear momentum, 0 for angular, 0 at the ends of the motion). Next to a
    flight the stage's intervals include the one that spans the take-off or touch-down, which
    the flight's terms share (the continuity). ``param`` = (p1..p4) x 3."""
    name: str
    intervals: tuple[int, ...]
    quantity: str
    param: str
    slope_in: tuple[float, float, float]
    slope_out: tuple[float, float, float]
    scale: float = 1.0
    knots: tuple[float, float, float, float] = (0.0, 1 / 3, 2 / 3, 1.0)

    @classmethod
    def example(cls, problem, rng):
        return cls("ground_linear:ex", tuple(range(problem.n_frames - 1)), "linear",
                   problem.add_param("ground:ex:linear", 12), (0.0, -600.0, 0.0), (0.0, 0.0, 0.0), scale=70.0,
                   knots=(0.0, 0.3, 0.8, 1.0))

    def layout(self, problem):
        return repeat(self.intervals, 3), (self.param,)      # interval a: frames a, a + 1

    def basis(self, fps: float):
        """The curve's basis H (4, F) at its intervals' middles and the end slopes' part (F, 3)."""
        mid = (np.asarray(self.intervals) + 0.5) / fps
        H, h_in, h_out = curve_basis(mid, mid[0], mid[-1], self.knots)
        return H, h_in[:, None] * np.asarray(self.slope_in) + h_out[:, None] * np.asarray(self.slope_out)

    @classmethod
    def torch_rows(cls, terms, ctx):
        def make(ts):                      # every curve as one linear map of all the knots
            T1 = len(ctx.mom.linear)
            H = np.zeros((sum(len(t.intervals) for t in ts), 4 * len(ts)))
            rows, ramps, start = [], [], 0
            for i, t in enumerate(ts):
                Hi, ri = t.basis(ctx.fps)
                f = np.asarray(t.intervals)
                H[start:start + len(f), 4 * i:4 * i + 4] = Hi.T
                rows.append(f + (0 if t.quantity == "linear" else T1))
                ramps.append(ri)
                start += len(f)
            return (param_index(ctx.problem, [t.param for t in ts]).reshape(-1, 3), f64(H), f64(np.concatenate(ramps)),
                    long(np.concatenate(rows)), [3 * len(t.intervals) for t in ts])
        idx, H, ramps, f, sizes = group_constants(terms, make, ctx.key)
        p = ctx.params[idx]                                                   # (4 n, 3): the knots
        S = H @ p + constant(ramps, p)
        return split((torch.cat([ctx.mom.linear, ctx.mom.angular])[f] - S).reshape(-1), sizes)

    def casadi(self, ctx):
        import casadi as ca
        f = list(self.intervals)
        knots = ca.reshape(ctx.param(self.param), 3, 4)                      # columns p1..p4
        H, ramp = self.basis(ctx.fps)
        val = ctx.Lin if self.quantity == "linear" else ctx.Ang
        return ca.vec(val[:, f] - (knots @ ca.DM(H) + ca.DM(ramp.T)))


@register
@dataclass(frozen=True)
class CurveEnd(Term):
    """A :class:`GroundMomentum` curve's first (``end='first'``: p1) or last (``'last'``: p4)
    knot equals ``value`` (3,): a motion that begins or ends on the ground begins or ends at rest
    (with the curve's zero end slope, at rest and not yet accelerating). ``scale`` as the curve's."""
    name: str
    param: str
    end: str
    value: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0

    @property
    def entries(self) -> slice:
        """The knot's place in the curve's parameter block (p1..p4, 3 each)."""
        return slice(0, 3) if self.end == "first" else slice(9, 12)

    @classmethod
    def example(cls, problem, rng):
        return cls("at_rest:ex", problem.add_param("ground:ex:curve", 12), "last", (0.5, -1.0, 2.0), scale=70.0)

    def layout(self, problem):
        return np.full(3, -1, np.int64), (self.param,)           # parameters only: no frame

    @classmethod
    def torch_rows(cls, terms, ctx):
        idx, value = group_constants(terms, lambda ts: (
            long(np.concatenate([(ctx.problem.params[t.param][0] + np.arange(12))[t.entries] for t in ts])),
            f64(np.concatenate([t.value for t in ts]))), ctx.key)
        return split(ctx.params[idx] - constant(value, ctx.q), [3] * len(terms))

    def casadi(self, ctx):
        import casadi as ca
        return ctx.param(self.param)[self.entries] - ca.DM(self.value)


def curve_shape(knots):
    """The shape conditions (>= 0) of a curve's knot values (..., 12) (torch) or a CasADi column
    (12): p1 - p2, d1 - d2 and -(p2 - p4)(p3 - p4) per component, (..., 9)."""
    if isinstance(knots, torch.Tensor):
        p1, p2, p3, p4 = knots.reshape(*knots.shape[:-1], 4, 3).unbind(-2)
        return torch.cat([p1 - p2, (p1 - p2) - (p3 - p4), -(p2 - p4) * (p3 - p4)], dim=-1)
    import casadi as ca
    p1, p2, p3, p4 = knots[0:3], knots[3:6], knots[6:9], knots[9:12]
    return ca.vertcat(p1 - p2, (p1 - p2) - (p3 - p4), -(p2 - p4) * (p3 - p4))


@register
@dataclass(frozen=True)
class CurveShape(Term):
    """The shape inequalities of a :class:`GroundMomentum` curve, per component: p2 < p1,
    d1 = p1 - p2 > d2 = p3 - p4, and p2, p3 on opposite sides of p4. ``scale`` is the curve's
    momentum unit (the first six rows are divided by it for solvers, the products by its square).
    Listed among the inequalities it is hard; among the objectives it is soft: ``weight`` times
    the squared shortfalls in those units."""
    name: str
    param: str
    scale: float = 1.0
    weight: float = 1.0

    sense = "inequality"

    def units(self) -> np.ndarray:
        return np.repeat([self.scale, self.scale, self.scale ** 2], 3)

    @classmethod
    def example(cls, problem, rng):
        return cls("curve_shape:ex", problem.add_param("ground:ex:shape", 12), scale=7.0, weight=3.0)

    def layout(self, problem):
        return np.full(9, -1, np.int64), (self.param,)

    @classmethod
    def torch_rows(cls, terms, ctx):
        idx = group_constants(terms, lambda ts: param_index(ctx.problem, [t.param for t in ts]), ctx.key)
        return list(curve_shape(ctx.params[idx]).unbind(0))

    def casadi(self, ctx):
        return curve_shape(ctx.param(self.param))
