"""Centre of mass, linear momentum and angular momentum about the COM (paper, appendix A).

Per body, ``L = sum_i R_i I_i R_i^T w_i + m_i (c_i - C) x (c_i' - C')``, equal to the paper's
mass-matrix-tensor form. Velocities come either from given joint velocities ``qdot`` (exact,
propagated through the kinematic tree) or, for a sampled motion, from finite differences in time
of the bodies' world COMs and rotations (no quaternion sign issues, O(h^2)).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..character.model import Character
from .fk import BodyStates, forward_kinematics, tables, world_states_by_level
from .rotations import vee


@dataclass
class Momentum:
    """Whole-body quantities per frame, world frame, SI: ``com`` (T, 3) m, ``com_velocity``
    (T, 3) m/s, ``linear`` (T, 3) kg m/s, ``angular`` (T, 3) kg m^2/s about the COM."""

    com: torch.Tensor
    com_velocity: torch.Tensor
    linear: torch.Tensor
    angular: torch.Tensor


def body_coms(ch: Character, fk: BodyStates) -> torch.Tensor:
    """World COM of every body, (T, B, 3)."""
    c = tables(ch).coms.to(fk.p.dtype)
    return fk.p + torch.einsum("tbij,bj->tbi", fk.R, c)


def center_of_mass(ch: Character, q: torch.Tensor) -> torch.Tensor:
    """Whole-body COM (T, 3) for poses q (T, n)."""
    tb = tables(ch)
    cb = body_coms(ch, forward_kinematics(ch, q))
    return torch.einsum("tbi,b->ti", cb, tb.masses.to(q.dtype)) / tb.total_mass


def momentum(ch: Character, q: torch.Tensor, qdot: torch.Tensor) -> Momentum:
    """COM, COM velocity, linear and angular momentum for poses q and exact joint velocities qdot."""
    fk = forward_kinematics(ch, q, qdot)
    c = tables(ch).coms.to(q.dtype)
    cb = fk.p + torch.einsum("tbij,bj->tbi", fk.R, c)
    vb = fk.dp + torch.einsum("tbij,bj->tbi", fk.dR, c)
    tb = tables(ch)
    return _assemble(tb.masses, tb.inertias, fk.R, fk.dR, cb, vb)


def motion_momentum(ch: Character, q: torch.Tensor, fps: float) -> Momentum:
    """Momentum of a sampled motion q (T, n) at ``fps``: body COM velocities and rotation rates
    by finite differences of the world transforms (:func:`time_derivative`, O(h^2))."""
    return momentum_of_states(ch, world_states_by_level(ch, q), fps)


def momentum_of_states(ch: Character, st: BodyStates, fps: float) -> Momentum:
    """:func:`motion_momentum` from body states in level order (:func:`world_states_by_level`),
    for callers that also need the transforms (one forward-kinematics pass for both)."""
    tb = tables(ch)
    R = st.R
    cb = st.p + (R @ tb.coms_by_level.to(R.dtype)[..., None])[..., 0]
    return _assemble(tb.masses_by_level, tb.inertias_by_level, R, time_derivative(R, fps), cb,
                     time_derivative(cb, fps))


def _assemble(m, I, R, dR, cb, vb) -> Momentum:
    """Whole-body quantities from body masses m (B,), inertias I (B, 3, 3), rotations R, their
    rates dR, body COMs cb and their velocities vb (bodies in any order, the same for all)."""
    dt = R.dtype
    m, I = m.to(dt), I.to(dt)
    M = float(m.sum())
    C = torch.einsum("tbi,b->ti", cb, m) / M
    V = torch.einsum("tbi,b->ti", vb, m) / M
    wb = vee(R.transpose(-1, -2) @ dR)                     # body-frame angular velocity (T, B, 3)
    spin = (R @ (I @ wb[..., None]))[..., 0].sum(1)        # sum over bodies of R I w_body
    orbit = torch.einsum("b,tbi->ti", m, torch.cross(cb - C[:, None], vb - V[:, None], dim=-1))
    return Momentum(C, V, M * V, spin + orbit)


def _stencil(x: torch.Tensor, h2: float, transpose: bool) -> torch.Tensor:
    """D x (or D^T x) for the finite-difference matrix D of :func:`time_derivative`."""
    if not transpose:
        out = torch.empty_like(x)
        out[1:-1] = x[2:] - x[:-2]
        out[0] = -3 * x[0] + 4 * x[1] - x[2]
        out[-1] = 3 * x[-1] - 4 * x[-2] + x[-3]
        return out / h2
    g = x / h2
    out = torch.zeros_like(x)
    out[2:] += g[1:-1]
    out[:-2] -= g[1:-1]
    out[:3] += torch.stack([-3 * g[0], 4 * g[0], -g[0]])
    out[-3:] += torch.stack([g[-1], -4 * g[-1], 3 * g[-1]])
    return out


class _TimeDerivative(torch.autograd.Function):
    """The linear map D (or D^T) with a hand-written adjoint: slicing x directly would make
    autograd allocate a full zero tensor per slice in the backward pass."""

    generate_vmap_rule = True

    @staticmethod
    def forward(x, h2, transpose):
        return _stencil(x, h2, transpose)

    @staticmethod
    def setup_context(ctx, inputs, output):
        ctx.h2, ctx.transpose = inputs[1], inputs[2]

    @staticmethod
    def backward(ctx, g):
        return _TimeDerivative.apply(g, ctx.h2, not ctx.transpose), None, None

    @staticmethod
    def jvp(ctx, dx, _h2, _transpose):                 # forward mode: D is linear
        return _TimeDerivative.apply(dx, ctx.h2, ctx.transpose)


def time_derivative(x: torch.Tensor, fps: float) -> torch.Tensor:
    """d/dt along the first axis of samples at ``fps``: central differences inside, second-order
    one-sided differences at both ends (needs at least 3 samples)."""
    if x.shape[0] < 3:
        raise ValueError(f"velocities need at least 3 frames, got {x.shape[0]}")
    return _TimeDerivative.apply(x, 2.0 / float(fps), False)


def finite_difference_qdot(ch: Character, q: torch.Tensor, fps: float) -> torch.Tensor:
    """Joint velocities (T, n) of a sampled motion (:func:`time_derivative`), after making the
    quaternions sign-continuous in time."""
    return time_derivative(continuous_quaternions(ch, q), fps)


def continuous_quaternions(ch: Character, q: torch.Tensor) -> torch.Tensor:
    """q with each quaternion's sign flipped where needed so that consecutive frames agree."""
    cols = tables(ch).quat_cols
    if cols.numel() == 0 or q.shape[0] < 2:
        return q
    with torch.no_grad():
        qq = q[:, cols]                                          # (T, J, 4)
        dots = (qq[1:] * qq[:-1]).sum(-1)
        sign = torch.cumprod(torch.where(dots < 0, -1.0, 1.0).to(q.dtype), dim=0)
        sign = torch.cat([torch.ones_like(sign[:1]), sign], dim=0)  # (T, J)
        mult = torch.ones_like(q)
        mult[:, cols.reshape(-1)] = sign.repeat_interleave(4, dim=1)
    return q * mult
