"""Centre of mass, linear momentum and angular momentum about the COM (paper, appendix A).

Per body, ``L = sum_i R_i I_i R_i^T w_i + m_i (c_i - C) x (c_i' - C')``, equal to the paper's
mass-matrix-tensor form. Velocities come either from given joint velocities ``qdot`` (exact) or,
for a sampled motion, from central differences of q (second-order one-sided at the ends).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..character.model import Character
from .fk import BodyStates, forward_kinematics, tables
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
    """COM, COM velocity, linear and angular momentum for poses q and joint velocities qdot."""
    tb = tables(ch)
    dt = q.dtype
    m, c, I = tb.masses.to(dt), tb.coms.to(dt), tb.inertias.to(dt)
    fk = forward_kinematics(ch, q, qdot)
    cb = fk.p + torch.einsum("tbij,bj->tbi", fk.R, c)
    vb = fk.dp + torch.einsum("tbij,bj->tbi", fk.dR, c)
    M = tb.total_mass
    C = torch.einsum("tbi,b->ti", cb, m) / M
    V = torch.einsum("tbi,b->ti", vb, m) / M
    w = vee(fk.dR @ fk.R.transpose(-1, -2))                  # world angular velocity (T, B, 3)
    Iw = fk.R @ I @ fk.R.transpose(-1, -2)
    spin = torch.einsum("tbij,tbj->ti", Iw, w)
    orbit = torch.einsum("b,tbi->ti", m, torch.cross(cb - C[:, None], vb - V[:, None], dim=-1))
    return Momentum(C, V, M * V, spin + orbit)


def quaternion_columns(ch: Character) -> torch.Tensor:
    return tables(ch).quat_cols


def finite_difference_qdot(ch: Character, q: torch.Tensor, fps: float) -> torch.Tensor:
    """Joint velocities (T, n) of a sampled motion: central differences inside, second-order
    one-sided differences at both ends. Quaternions are first made sign-continuous in time."""
    T = q.shape[0]
    if T < 3:
        raise ValueError(f"velocities need at least 3 frames, got {T}")
    q = continuous_quaternions(ch, q)
    h = 1.0 / float(fps)
    mid = (q[2:] - q[:-2]) / (2 * h)
    first = (-3 * q[0] + 4 * q[1] - q[2]) / (2 * h)
    last = (3 * q[-1] - 4 * q[-2] + q[-3]) / (2 * h)
    return torch.cat([first[None], mid, last[None]], dim=0)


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


def motion_momentum(ch: Character, q: torch.Tensor, fps: float) -> Momentum:
    """Momentum of a sampled motion q (T, n) at ``fps`` (velocities by finite differences)."""
    q = continuous_quaternions(ch, q)
    return momentum(ch, q, finite_difference_qdot(ch, q, fps))
