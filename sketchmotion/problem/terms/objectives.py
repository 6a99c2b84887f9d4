"""The objective's own terms (section 7): mass displacement from the sketch, DOF velocity,
closeness to the sketch's DOFs, static balance over the feet."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ...kinematics import displacement_residuals, mass_points, world_states_by_level
from ...kinematics.dual import constant
from .base import Term, constants, f64, long, register, repeat


class _Objective(Term):
    sense = "objective"
    kind = ""                     # the name :func:`Objective` and the weights dictionary use


@register
@dataclass(frozen=True)
class MassDisplacement(_Objective):
    """The mass displacement (kg m^2) of each frame's pose from the sketch's pose there: the
    squared distance every bit of mass moves (section 7, after Popovic and Witkin's metric,
    "instead of comparing DOFs directly"); ``weight`` per kg m^2 per frame."""
    name: str
    weight: float
    kind = "mass_displacement"
    separable = "unary"

    @classmethod
    def example(cls, problem, rng):
        return cls("mass_displacement", 0.3)

    def layout(self, problem):
        return repeat(range(problem.n_frames), 12 * problem.character.n_bodies), ()

    def torch(self, ctx):
        return displacement_residuals(ctx.points(), constant(sketch_points(ctx.problem), ctx.q)).reshape(-1)

    def casadi_value(self, ctx):
        import casadi as ca
        return ca.sum2(ctx.kinematics["mass_displacement"].map(ctx.T)(ctx.Q, ctx.qs))

    @classmethod
    def frame_jacobian(cls, terms, aux, lin, scale, out):
        """The mass points' derivatives in the residuals' layout (3, 4, B per frame), on the moving
        (coordinate, body) pairs only."""
        (t,) = terms
        pk, pb, _ = lin.moved
        out.zero_()
        out.unflatten(2, (3, 4, lin.Y.shape[2]))[:, pk, :, :, pb] = (float(np.sqrt(t.weight)) * lin.dYp).permute(2, 3, 0, 1)


def sketch_points(problem) -> torch.Tensor:
    """The mass points (3, 4, B, T) of the sketch's poses, against which the mass displacement
    measures the motion (kept per sketch array)."""
    def make():
        with torch.no_grad():
            qs = torch.as_tensor(problem.q_sketch, dtype=torch.float64)
            return mass_points(problem.character, world_states_by_level(problem.character, qs).X)
    return constants(problem.q_sketch, make)


class _DofTerm(_Objective):
    @classmethod
    def frame_jacobian(cls, terms, aux, lin, scale, out):
        (t,) = terms
        w, dofs = float(np.sqrt(t.weight)), list(t.dofs)
        G = (lin.dirs if dofs == list(range(lin.n)) else lin.dirs[:, :, dofs]).transpose(0, 1)
        if w == 1.0:
            out.copy_(G)
        else:
            torch.mul(G, w, out=out)


@register
@dataclass(frozen=True)
class DofVelocity(_DofTerm):
    """The squared change of the DOFs ``dofs`` between consecutive frames (rad^2 or m^2 per frame
    pair), times ``weight``."""
    name: str
    weight: float
    dofs: tuple[int, ...]
    kind = "dof_velocity"
    separable = "pair"

    @classmethod
    def example(cls, problem, rng):
        return cls("dof_velocity", 0.5, tuple(range(problem.q_sketch.shape[1])))

    def layout(self, problem):
        return repeat(range(problem.n_frames - 1), len(self.dofs)), ()

    def torch(self, ctx):
        d = constants(self, lambda: long(self.dofs))
        return (ctx.q[1:, d] - ctx.q[:-1, d]).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        d = list(self.dofs)
        return ca.vec(ctx.Q[d, 1:] - ctx.Q[d, :-1])


@register
@dataclass(frozen=True)
class CorrectionVelocity(DofVelocity):
    """The squared change between consecutive frames of the DOFs' difference from the sketch's
    (rad^2 or m^2 per frame pair), times ``weight``: a correction that eases in and out instead
    of jumping at a constraint's first frame, while the sketch's own speed costs nothing (a
    capture cleaned: :mod:`sketchmotion.capture.clean`)."""
    kind = "correction_velocity"

    @classmethod
    def example(cls, problem, rng):
        return cls("correction_velocity", 0.7, tuple(range(problem.q_sketch.shape[1])))

    def torch(self, ctx):
        d = constants(self, lambda: long(self.dofs))
        e = ctx.q[:, d] - constant(ctx.q_sketch[:, d], ctx.q)
        return (e[1:] - e[:-1]).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        d = list(self.dofs)
        e = ctx.Q[d, :] - ctx.qs[d, :]
        return ca.vec(e[:, 1:] - e[:, :-1])


@register
@dataclass(frozen=True)
class SketchCloseness(_DofTerm):
    """The squared difference of the DOFs ``dofs`` from the sketch's at every frame, times
    ``weight``."""
    name: str
    weight: float
    dofs: tuple[int, ...]
    kind = "sketch"
    separable = "unary"

    @classmethod
    def example(cls, problem, rng):
        return cls("sketch", 2.0, (0, 2, 5))

    def layout(self, problem):
        return repeat(range(problem.n_frames), len(self.dofs)), ()

    def torch(self, ctx):
        d = constants(self, lambda: long(self.dofs))
        return (ctx.q[:, d] - constant(ctx.q_sketch[:, d], ctx.q)).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        d = list(self.dofs)
        return ca.vec(ctx.Q[d, :] - ctx.qs[d, :])


@register
@dataclass(frozen=True)
class StaticBalance(_Objective):
    """The squared horizontal distance (m^2) of the COM from ``target`` over ``frames`` (a
    motion's standing ends), times ``weight``."""
    name: str
    weight: float
    frames: tuple[int, ...]
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind = "static_balance"

    @classmethod
    def example(cls, problem, rng):
        return cls("static_balance:ex", 10.0, (0, 1, 2), (0.1, 0.0, -0.2))

    def layout(self, problem):
        return repeat(self.frames, 2), ()

    def torch(self, ctx):
        f, tgt = constants(self, lambda: (long(self.frames), f64(self.target)[[0, 2]]))
        return (ctx.com[f][:, [0, 2]] - constant(tgt, ctx.q)).reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        fr = list(self.frames)
        return ca.vec(ca.vertcat(ctx.C[0, fr] - self.target[0], ctx.C[2, fr] - self.target[2]))


OBJECTIVES = {cls.kind: cls for cls in (MassDisplacement, DofVelocity, SketchCloseness, StaticBalance)}


def Objective(name: str, kind: str, weight: float, frames=(), dofs=(), target=(0.0, 0.0, 0.0)):  # noqa: N802
    """The objective term of ``kind`` ('mass_displacement', 'dof_velocity', 'sketch',
    'static_balance') by its name in the weights dictionary."""
    cls = OBJECTIVES.get(kind)
    if cls is None:
        raise NotImplementedError(f"no objective kind {kind!r} (known: {', '.join(OBJECTIVES)})")
    if cls is MassDisplacement:
        return cls(name, weight)
    if cls is StaticBalance:
        return cls(name, weight, tuple(frames), tuple(target))
    return cls(name, weight, tuple(dofs))
