"""How each step coordinate moves the bodies of its frame: the joint axes in world space, the
bodies' transforms and mass points and their derivatives, for the per-frame rows' Jacobians.

A rotation about the world axis W through O moves a body's frame by W x [R | p - O], a
translation along W by W; the coordinates come from the character's joint screws
(:class:`~sketchmotion.kinematics.axes.CoordinateAxes`), which cost a fifth of a forward-mode
product through the kinematics.
"""
from __future__ import annotations

import numpy as np
import torch

from ..kinematics import mass_points, tables, world_states_by_level
from ..kinematics.axes import CoordinateAxes
from ..kinematics.rotations_torch import cross
from .step_space import StepSpace


class StepAxes:
    """Per step coordinate of a frame (:class:`StepSpace`): its column of the character's
    :class:`CoordinateAxes` (``cols``), whether it translates (``trans``), which bodies (level
    order) it moves (``moves`` (n_t, B), and the moving pairs ``moved``: (coordinates, bodies,
    translates), 30% of all pairs for the human) and which it turns (``turns``)."""

    def __init__(self, character, space: StepSpace):
        ch = self.character = character
        self.nt, self.n = space.nt, space.n
        self.axes = ax = CoordinateAxes(ch)
        of_q = {int(a) + i: int(b) + i for a, b in ax.trans for i in range(3)}
        of_q.update({int(a): int(b) for a, b in zip(ax.es, ax.ed)})
        of_quat = {int(a): int(b) for a, b in zip(ax.qs, ax.qd)}
        missing = [ch.dof_names[c] for c in space.lin if int(c) not in of_q]
        if missing:
            raise NotImplementedError(f"no joint axis for the coordinates {missing}")
        cols = [of_q[int(c)] for c in space.lin]
        cols += [of_quat[int(j[0])] + i for j in tables(ch).quat_cols.numpy() for i in range(3)]
        self.cols = torch.as_tensor(cols)
        self.trans = ax.is_trans[self.cols]
        self.perm = tables(ch).perm
        level_body = np.empty(ch.n_bodies, np.int64)
        level_body[self.perm.numpy()] = np.arange(ch.n_bodies)
        moved = ch.ancestry[level_body][:, ax.body.numpy()[cols]].T          # (nt, B level)
        pk, pb = np.nonzero(moved)
        self.moved = (torch.as_tensor(pk), torch.as_tensor(pb), self.trans[torch.as_tensor(pk)])
        self.moves = torch.as_tensor(moved.astype(np.float64))
        self.turns = self.moves * (~self.trans)[:, None].to(torch.float64)
        self.root_mass = tables(ch).mass_factors[3, 0].to(torch.float64)    # (B, 1): sqrt(m) per body

    def at(self, q: torch.Tensor, X: torch.Tensor | None = None, Y: torch.Tensor | None = None,
           dirs: torch.Tensor | None = None) -> "FrameTangents":
        """The frames' tangents at poses q (T, n); X, Y the transforms and mass points there when
        known; ``dirs`` (n_t, T, n) the step coordinates' directions in q."""
        return FrameTangents(self, q, X, Y, dirs)


class FrameTangents:
    """At poses q: body transforms X and mass points Y (3, 4, B, T, level order), each step
    coordinate's world axis W and centre O (n_t, 3, T) at each frame, and the mass points'
    derivatives dYp (3, 4, P, T) along it for the P moving pairs: a rotation moves the mass points
    Y = X F by W x Y - (W x O) F[3] (F's homogeneous row is (sqrt(m), 0, 0, 0)), a translation by
    W F[3]."""

    def __init__(self, axes: StepAxes, q, X=None, Y=None, dirs=None):
        ch = axes.character
        self.axes, self.character, self.q, self.dirs = axes, ch, q, dirs
        self.T, self.n, self.nt = q.shape[0], axes.n, axes.nt
        self.moved, self.turns = axes.moved, axes.turns
        if X is None:
            X = world_states_by_level(ch, q).X
            Y = mass_points(ch, X)
        self.X, self.Y = X, Y
        Xb = X[:, :, axes.perm]                                             # body order
        W, O = axes.axes.world_axes(q, Xb[:, :3].permute(3, 2, 0, 1), Xb[:, 3].permute(2, 1, 0))
        self.W, self.O = W[:, axes.cols].permute(1, 2, 0), O[:, axes.cols].permute(1, 2, 0)   # (nt, 3, T)
        pk, pb, tr = axes.moved
        Wp, Op = self.W[pk].permute(1, 0, 2), self.O[pk].permute(1, 0, 2)    # (3, P, T)
        root_m = axes.root_mass[pb]                                         # (P, 1)
        dYp = cross(Wp[:, None], Y[:, :, pb], 0)                            # (3, 4, P, T)
        dYp[:, 0] -= cross(Wp, Op, 0) * root_m
        dYp[:, :, tr] = 0.0
        dYp[:, 0, tr] = Wp[:, tr] * root_m[tr]
        self.dYp = dYp

    def level(self, bodies: torch.Tensor) -> torch.Tensor:
        """The level-order positions of ``bodies`` (body indices)."""
        return self.axes.perm[bodies]

    def point_tangents(self, p: torch.Tensor, bodies: torch.Tensor, frames: torch.Tensor | None,
                       axis: int | None = None) -> torch.Tensor:
        """(n_t, 3, R): the derivatives of world points p (3, R) fixed on the bodies ``bodies``
        (level positions) at the frames ``frames`` along each step coordinate of that frame:
        W x (p - O) for a rotation, W for a translation, 0 where the coordinate does not move
        the body; with ``frames`` None, p (3, T, R) holds the points at every frame (n_t, 3, T,
        R); with ``axis``, only that component (the axis of size 3 dropped)."""
        if frames is None:
            W, O = self.W[..., None], self.O[..., None]
        else:
            W, O = self.W[:, :, frames], self.O[:, :, frames]
        r = p[None] - O
        if axis is None:
            turn = cross(W, r, 1)
        else:
            i, j = (axis + 1) % 3, (axis + 2) % 3
            turn = W[:, i] * r[:, j] - W[:, j] * r[:, i]
            W = W[:, axis]
        d = torch.where(self.axes.trans.reshape(-1, *[1] * (turn.ndim - 1)), W, turn)
        moves = self.axes.moves[:, bodies]                                  # (n_t, R)
        return d * moves.reshape(len(moves), *[1] * (d.ndim - 2), -1)

    def rotation_tangents(self, frames: torch.Tensor) -> torch.Tensor:
        """(n_t, 3, 3, B, F): the bodies' world rotations at ``frames`` moved along each step
        coordinate of their frame: ``[W]x R`` for a rotation about the world axis W that moves
        the body, 0 otherwise."""
        R, W = self.X[:, :3][..., frames], self.W[..., frames]
        zero = torch.zeros_like(W[:, 0])
        w1, w2, w3 = W.unbind(1)
        Wx = torch.stack([torch.stack([zero, -w3, w2], 1), torch.stack([w3, zero, -w1], 1),
                          torch.stack([-w2, w1, zero], 1)], 1)                  # (n_t, 3, 3, T)
        dR = torch.einsum("kiat,ajbt->kijbt", Wx, R)
        return dR * self.turns[:, None, None, :, None]
