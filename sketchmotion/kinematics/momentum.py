"""Centre of mass, linear momentum and angular momentum about the COM (paper, appendix A).

``L`` is the integral over the whole mass of ``(x - C) x (x' - C')``, from each body's
equivalent mass points (:mod:`.mass_points`); per body it equals ``R I R^T w + m (c - C) x (c' - C')``
and the paper's mass-matrix-tensor form. Velocities come either from given joint velocities
``qdot`` (exact, propagated through the kinematic tree) or, for a sampled motion, from finite
differences in time of the bodies' world transforms (no quaternion sign issues, O(h^2)): per
frame from central differences (:func:`motion_momentum`, for reports and plots) or per interval
between two frames (:func:`interval_momentum`, what the spacetime problem constrains).
"""
from __future__ import annotations

import numbers

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from ..character.model import Character
from .dual import constant
from .fk import BodyStates, homogeneous, tables, world_states_by_level
from .mass_points import cross_sum, mass_points
from .rotations_torch import cross

GRAVITY = np.array([0.0, -9.81, 0.0])     # m/s^2, Y up (the problem's terms and the centre of pressure)


@dataclass
class Momentum:
    """Whole-body quantities per frame (or per interval between frames, T - 1 rows:
    :func:`interval_momentum`), world frame, SI: ``com`` (T, 3) m, ``com_velocity`` (T, 3) m/s,
    ``linear`` (T, 3) kg m/s, ``angular`` (T, 3) kg m^2/s about the COM."""

    com: torch.Tensor
    com_velocity: torch.Tensor
    linear: torch.Tensor
    angular: torch.Tensor


def body_coms(ch: Character, fk: BodyStates) -> torch.Tensor:
    """World COM of every body (bodies in character order, as :func:`forward_kinematics`), (T, B, 3)."""
    return torch.einsum("tbij,bj->tbi", fk.X, homogeneous(tables(ch).coms.to(fk.X.dtype)))


def center_of_mass(ch: Character, q: torch.Tensor) -> torch.Tensor:
    """Whole-body COM (T, 3) for poses q (T, n)."""
    return _com(ch, mass_points(ch, world_states_by_level(ch, q).X)).T


def momentum(ch: Character, q: torch.Tensor, qdot: torch.Tensor) -> Momentum:
    """COM, COM velocity, linear and angular momentum for poses q and exact joint velocities qdot."""
    st = world_states_by_level(ch, q, qdot)
    Y, dY = mass_points(ch, st.X), mass_points(ch, st.dX)
    return _about_com(ch, _com(ch, Y), _com(ch, dY), cross_sum(Y, dY))


def motion_momentum(ch: Character, q: torch.Tensor, fps: float) -> Momentum:
    """Momentum of a sampled motion q (T, n) at ``fps``: that of the mass moving at the
    finite-difference velocities of its points (the stencil of :func:`time_derivative`, O(h^2);
    :func:`momentum_of_mass_points`)."""
    _check_fps(fps)
    return momentum_of_mass_points(ch, mass_points(ch, world_states_by_level(ch, q).X), fps)


def _check_fps(fps) -> None:
    if isinstance(fps, bool) or not isinstance(fps, numbers.Real) or not 0 < fps < float("inf"):
        raise ValueError(f"fps must be a positive number of frames per second, got {fps!r}")


class Moments(NamedTuple):
    """What the momentum of a sampled motion needs of its mass points (:func:`mass_moments`):
    the COM ``C`` (3, T) of each frame and ``Q`` (3, T - 1), the integral of ``x_t x x_{t+1}``
    over the mass for each pair of neighbouring frames; optionally ``R`` (3, 3, B, K), every
    body's world rotation (level order) at the frames ``R_frames`` (K,; None: every frame), for
    the terms that read how bodies turn between frames. Each depends on one frame or one pair:
    the solver differentiates them per frame, not per colour."""
    C: torch.Tensor
    Q: torch.Tensor
    R: torch.Tensor | None = None
    R_frames: torch.Tensor | None = None


def mass_moments(ch: Character, Y: torch.Tensor) -> Moments:
    """:class:`Moments` of the mass points Y (3, 4, B, T) (needs at least 2 frames)."""
    if Y.shape[-1] < 2:
        raise ValueError(f"momentum needs at least 2 frames, got {Y.shape[-1]}")
    # from views of Y: concatenating the pairs into one pass copied Y twice (Jacobian 84-111 ->
    # 80-89 ms on the broad jump when the solver still pushed Y's 141 tangents through here)
    return Moments(_com(ch, Y), cross_sum(Y[..., :-1], Y[..., 1:]))


def moment_tangents(ch: Character, Y: torch.Tensor, dY: torch.Tensor, bodies: torch.Tensor):
    """Each body's share of the derivative of :func:`mass_moments`, split by the frame that
    moves: dY (3, 4, P, T) holds tangents of the mass points of the bodies ``bodies`` (level
    positions, repeats allowed: one per tangent and body it moves); returns (dC (3, P, T); dQ
    (3, P, T - 1) through the first frame of each pair, through the second). Summed over the
    bodies that one tangent moves, they are the moments' derivative along it: the solver sums
    them per step coordinate (only the bodies below a joint move, 30% of all for the human)."""
    tb = tables(ch)
    Yb = Y[:, :, bodies]
    dC = dY[:, 0] * constant((tb.mass_factors[3, 0] / tb.total_mass)[bodies], dY)
    dQ1 = cross(dY[..., :-1], Yb[..., 1:], 0).sum(1)
    dQ2 = cross(Yb[..., :-1], dY[..., 1:], 0).sum(1)
    return dC, dQ1, dQ2


def interval_momentum(ch: Character, mo: Moments, fps: float) -> Momentum:
    """Momentum over each of the T - 1 intervals between neighbouring frames (interval t: frames
    t, t + 1, time (t + 1/2) / fps), from the mass points' :class:`Moments`: that of the mass
    moving in a straight line at constant speed from each point's place at frame t to its place
    at t + 1. It is exact for that motion and constant over the interval: the angular momentum
    about the origin is the integral of ``x_t x (x_{t+1} - x_t) fps`` = ``fps Q(t, t + 1)``, and
    about the COM ``fps (Q(t, t + 1) - M C_t x C_{t+1})``. ``com`` is the interval's midpoint.

    The spacetime problem's momentum terms use it: one difference per interval leaves no motion
    that the momentum cannot see. Central differences per frame (:func:`motion_momentum`, the
    average of the two intervals around the frame) do: shifting every other frame's COM leaves
    them all unchanged, and a solve used that freedom to put a 4.6 cm zigzag (86 m/s^2) into the
    broad jump's touch-down."""
    C, Q = mo[:2]
    rate, M = constant(float(fps), C), constant(tables(ch).total_mass, C)
    V = (C[:, 1:] - C[:, :-1]) * rate
    L = (Q - M * cross(C[:, :-1], C[:, 1:])) * rate
    return Momentum(((C[:, 1:] + C[:, :-1]) * constant(0.5, C)).T, V.T, (M * V).T, L.T)


def motion_interval_momentum(ch: Character, q: torch.Tensor, fps: float) -> Momentum:
    """:func:`interval_momentum` of a sampled motion q (T, n)."""
    _check_fps(fps)
    return interval_momentum(ch, mass_moments(ch, mass_points(ch, world_states_by_level(ch, q).X)), fps)


def momentum_of_mass_points(ch: Character, Y: torch.Tensor, fps: float) -> Momentum:
    """:func:`motion_momentum` from the bodies' :func:`~.mass_points.mass_points` (3, 4, B, T).

    It is the momentum of the mass moving at the finite-difference velocities of its points:
    with the stencil D of :func:`time_derivative`, the momentum about the origin at frame t is
    the integral of ``x_t x sum_s D_ts x_s`` = ``sum_s D_ts Q(t, s)``, where ``Q(t, s)``, the
    integral of ``x_t x x_s``, is needed for neighbouring frames only (and two pairs two apart
    at the ends): no time derivative of the transforms themselves. Inside, it is the average of
    the :func:`interval_momentum` of the two intervals around the frame."""
    if Y.shape[-1] < 3:
        raise ValueError(f"velocities need at least 3 frames, got {Y.shape[-1]}")
    C, q = mass_moments(ch, Y)[:2]
    q02, qend = cross_sum(Y[..., :1], Y[..., 2:3]), cross_sum(Y[..., -3:-2], Y[..., -1:])
    rate, four = constant(0.5 * float(fps), C), constant(4.0, C)     # (dual.py: fast under jvp)
    V = _stencil(C, 1.0, False, 1) * rate                 # (3, T): plain autograd is cheap here
    # D_t,t+1 = 1, D_t,t-1 = -1 inside; -3 4 -1 / 1 -4 3 at the ends; Q(t, t) = 0, Q(s, t) = -Q(t, s)
    L0 = torch.cat([four * q[:, :1] - q02, q[:, :-1] + q[:, 1:], four * q[:, -1:] - qend], dim=1)
    return _about_com(ch, C, V, L0 * rate)


def _com(ch: Character, Y: torch.Tensor) -> torch.Tensor:
    """Whole-body COM (3, T) from mass points: column 0 of each body's is sqrt(m) c."""
    tb = tables(ch)
    return (Y[:, 0] * constant(tb.mass_factors[3, 0] / tb.total_mass, Y)).sum(1)


def _about_com(ch: Character, C, V, L0) -> Momentum:
    """Momentum from COM C, its velocity V and the angular momentum about the origin L0 (3, T)
    each: shifting L0 to the COM subtracts ``M C x V``."""
    M = constant(tables(ch).total_mass, C)
    P = M * V
    return Momentum(C.T, V.T, P.T, (L0 - cross(C, P)).T)


_FIRST = (-3.0, 4.0, -1.0)       # second-order one-sided difference at the start (x h/2)


def _ends(x: torch.Tensor, dim: int, first: bool, coef) -> torch.Tensor:
    """coef . (the first or last three samples of x along dim), keeping dim (size 1)."""
    c = torch.tensor(coef if first else [-v for v in reversed(coef)], dtype=x.dtype)
    part = x.narrow(dim, 0 if first else x.shape[dim] - 3, 3)
    return torch.tensordot(part, c, dims=([dim], [0])).unsqueeze(dim)


def _stencil(x: torch.Tensor, h2: float, transpose: bool, dim: int) -> torch.Tensor:
    """D x (or D^T x) along dim for the finite-difference matrix D of :func:`time_derivative`."""
    T = x.shape[dim]
    if not transpose:
        mid = x.narrow(dim, 2, T - 2) - x.narrow(dim, 0, T - 2)
        out = torch.cat([_ends(x, dim, True, _FIRST), mid, _ends(x, dim, False, _FIRST)], dim=dim)
        return out if h2 == 1.0 else out / h2
    g = x if h2 == 1.0 else x / h2
    # interior rows: (D^T g)_j = g_{j-1} - g_{j+1} over interior i only, from a zero-padded copy
    z = g.new_zeros(g.shape[:dim] + (2,) + g.shape[dim + 1:])
    gp = torch.cat([z, g.narrow(dim, 1, T - 2), z], dim=dim)
    out = gp.narrow(dim, 0, T) - gp.narrow(dim, 2, T)
    shape = [1] * x.ndim
    shape[dim] = 3
    c = torch.tensor(_FIRST, dtype=x.dtype).reshape(shape)
    out.narrow(dim, 0, 3).add_(c * g.narrow(dim, 0, 1))
    out.narrow(dim, T - 3, 3).add_(-c.flip(dim) * g.narrow(dim, T - 1, 1))
    return out


class _TimeDerivative(torch.autograd.Function):
    """The linear map D (or D^T) with a hand-written adjoint: slicing x directly would make
    autograd allocate a full zero tensor per slice in the backward pass."""

    generate_vmap_rule = True

    @staticmethod
    def forward(x, h2, transpose, dim):
        return _stencil(x, h2, transpose, dim)

    @staticmethod
    def setup_context(ctx, inputs, output):
        ctx.h2, ctx.transpose, ctx.dim = inputs[1], inputs[2], inputs[3]

    @staticmethod
    def backward(ctx, g):
        return _TimeDerivative.apply(g, ctx.h2, not ctx.transpose, ctx.dim), None, None, None

    @staticmethod
    def jvp(ctx, dx, _h2, _transpose, _dim):           # forward mode: D is linear
        return _TimeDerivative.apply(dx, ctx.h2, ctx.transpose, ctx.dim)


def time_derivative(x: torch.Tensor, fps: float, dim: int = 0) -> torch.Tensor:
    """d/dt along axis ``dim`` (default the first) of samples at ``fps``: central differences
    inside, second-order one-sided differences at both ends (needs at least 3 samples)."""
    dim = dim % x.ndim
    if x.shape[dim] < 3:
        raise ValueError(f"velocities need at least 3 frames, got {x.shape[dim]}")
    return _TimeDerivative.apply(x, 2.0 / float(fps), False, dim)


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
