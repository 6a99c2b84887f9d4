"""Evaluate a :class:`~sketchmotion.problem.terms.Problem` with torch (float64, differentiable)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..kinematics import forward_kinematics, mass_displacement, motion_momentum
from ..kinematics import tables
from .terms import (GRAVITY, ContactPoint, CurveShape, FlightAngularMomentum, FlightCOM, GroundClearance,
                    GroundMomentum, Keyframe, Problem, QuaternionNorm)


@dataclass
class Evaluation:
    """Residuals of every equality (== 0), values of every inequality (>= 0), objective terms."""
    equalities: dict
    inequalities: dict
    objectives: dict

    @property
    def objective(self) -> torch.Tensor:
        return sum(self.objectives.values(), torch.zeros((), dtype=torch.float64))

    def max_violation(self) -> dict[str, float]:
        """Largest |residual| per equality kind and largest shortfall per inequality kind."""
        out: dict[str, float] = {}
        for terms, f in ((self.equalities, lambda r: r.abs()), (self.inequalities, lambda g: (-g).clamp(min=0))):
            for name, r in terms.items():
                kind = name.split(":")[0]
                v = float(f(r).max()) if r.numel() else 0.0
                out[kind] = max(out.get(kind, 0.0), v)
        return out


def param(problem: Problem, params: torch.Tensor, name: str) -> torch.Tensor:
    off, size = problem.params[name]
    return params[off:off + size]


def curve(t: torch.Tensor, t0: float, t1: float, p: torch.Tensor, m_in: torch.Tensor, m_out: torch.Tensor):
    """Figure 6's curve at times t (F,): C1 piecewise cubic Hermite through p (4, 3) at
    t0 + (0, 1/3, 2/3, 1) (t1 - t0), slopes m_in, 0, 0, m_out."""
    knots = [t0 + k * (t1 - t0) / 3 for k in range(4)]
    slopes = [m_in, torch.zeros_like(m_in), torch.zeros_like(m_in), m_out]
    seg = torch.clamp(((t - t0) / (t1 - t0) * 3).floor().long(), 0, 2)
    out = torch.zeros((len(t), 3), dtype=p.dtype)
    for k in range(3):
        mask = seg == k
        if not mask.any():
            continue
        dt = knots[k + 1] - knots[k]
        s = ((t[mask] - knots[k]) / dt)[:, None]
        h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
        h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
        out[mask] = h00 * p[k] + h10 * dt * slopes[k] + h01 * p[k + 1] + h11 * dt * slopes[k + 1]
    return out


def evaluate(problem: Problem, q: torch.Tensor, params: torch.Tensor) -> Evaluation:
    """All terms of ``problem`` at poses q (T, n) and parameters (n_params,)."""
    ch, fps = problem.character, problem.fps
    fk = forward_kinematics(ch, q)
    mom = motion_momentum(ch, q, fps)
    T = q.shape[0]
    times = torch.arange(T, dtype=q.dtype) / fps
    g = torch.as_tensor(GRAVITY, dtype=q.dtype)
    eq, ineq, obj = {}, {}, {}
    for t in problem.equalities:
        f = torch.as_tensor(t.frames, dtype=torch.long) if hasattr(t, "frames") else None
        if isinstance(t, Keyframe):
            r = q[f, torch.as_tensor(t.dofs)] - torch.as_tensor(t.values, dtype=q.dtype)
        elif isinstance(t, ContactPoint):
            loc = torch.as_tensor(t.local, dtype=q.dtype)
            r = (fk.R[f, t.body] @ loc + fk.p[f, t.body] - torch.as_tensor(t.world, dtype=q.dtype)).reshape(-1)
        elif isinstance(t, FlightCOM):
            c0, v0 = param(problem, params, t.param).reshape(2, 3)
            tau = (times[f] - times[f[0]])[:, None]
            r = (mom.com[f] - (c0 + v0 * tau + 0.5 * g * tau ** 2)).reshape(-1)
        elif isinstance(t, FlightAngularMomentum):
            r = (mom.angular[f] - param(problem, params, t.param)).reshape(-1)
        elif isinstance(t, GroundMomentum):
            p = param(problem, params, t.param).reshape(4, 3)
            S = curve(times[f], float(times[f[0]]), float(times[f[-1]]), p,
                      torch.as_tensor(t.slope_in, dtype=q.dtype), torch.as_tensor(t.slope_out, dtype=q.dtype))
            value = mom.linear if t.quantity == "linear" else mom.angular
            r = (value[f] - S).reshape(-1)
        elif isinstance(t, QuaternionNorm):
            cols = tables(ch).quat_cols
            r = ((q[:, cols] ** 2).sum(-1) - 1.0).reshape(-1) if cols.numel() else q.new_zeros(0)
        else:
            raise NotImplementedError(f"the torch evaluator does not know the equality term {type(t).__name__}")
        eq[t.name] = r
    for t in problem.inequalities:
        if isinstance(t, GroundClearance):
            pts = torch.as_tensor(np.asarray(t.points), dtype=q.dtype)
            y = torch.einsum("tj,kj->tk", fk.R[:, t.body, 1], pts) + fk.p[:, t.body, 1:2]
            ineq[t.name] = (y - t.floor).reshape(-1)
        elif isinstance(t, CurveShape):
            p1, p2, p3, p4 = param(problem, params, t.param).reshape(4, 3)
            ineq[t.name] = torch.cat([p1 - p2, (p1 - p2) - (p3 - p4), -(p2 - p4) * (p3 - p4)])
        else:
            raise NotImplementedError(f"the torch evaluator does not know the inequality term {type(t).__name__}")
    qs = torch.as_tensor(problem.q_sketch, dtype=q.dtype)
    for o in problem.objectives:
        if o.kind == "mass_displacement":
            v = mass_displacement(ch, q[1:], q[:-1]).sum()
        elif o.kind == "dof_velocity":
            d = torch.as_tensor(o.dofs, dtype=torch.long)
            v = ((q[1:, d] - q[:-1, d]) ** 2).sum()
        elif o.kind == "sketch":
            d = torch.as_tensor(o.dofs, dtype=torch.long)
            v = ((q[:, d] - qs[:, d]) ** 2).sum()
        elif o.kind == "static_balance":
            f = torch.as_tensor(o.frames, dtype=torch.long)
            tgt = torch.as_tensor(o.target, dtype=q.dtype)
            v = ((mom.com[f][:, [0, 2]] - tgt[[0, 2]]) ** 2).sum()
        else:
            raise NotImplementedError(f"the torch evaluator does not know the objective {o.kind!r}")
        obj[o.name] = o.weight * v
    return Evaluation(eq, ineq, obj)
