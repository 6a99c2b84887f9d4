"""Batched forward kinematics over all frames at once (torch, float64, differentiable).

A body's world transform is the 3x4 matrix ``X = [R | p]``. Bodies are processed one tree level
at a time: every body at depth d is its parent's ``X`` times its 4x4 local transform, one
broadcast product per level in a component-major layout (:class:`LevelStates`), so the cost is
a handful of tensor ops per level, independent of the number of bodies, and linear in the
number of frames. (Per-op overhead, not arithmetic, dominates at a hundred frames: rotation and
position share one product for that reason.)
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import torch

from ..character.model import Character
from .rotations_torch import axis_matrix, matmul_cm, quat_matrix

_AXIS = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class Tables:
    """Constant index and mass tables of a character, as torch tensors (float64)."""

    quat_cols: torch.Tensor      # (J, 4) q columns of each quaternion joint
    euler_cols: torch.Tensor     # (K,) q column of each Euler coordinate
    euler_K: torch.Tensor        # (K, 3, 3) skew matrix of each Euler axis
    euler_K2: torch.Tensor       # (K, 3, 3) its square
    slots: list                  # per slot s: (B,) row into [I, quats, eulers]
    level_order: torch.Tensor    # (B,) bodies sorted by tree depth
    level_slices: list           # [(start, stop)] of each depth in level_order
    level_parents: list          # per depth: parent positions in the previous depth (slice or index)
    perm: torch.Tensor           # (B,) from level order back to body order
    offsets_by_level: torch.Tensor  # (B, 3) offsets in level order
    mass_factors: torch.Tensor   # (4, 4, B, 1) level order: F F^T = integral of [x; 1][x; 1]^T dm
    offsets: torch.Tensor        # (B, 3)
    masses: torch.Tensor         # (B,)
    coms: torch.Tensor           # (B, 3) body-frame COM
    inertias: torch.Tensor       # (B, 3, 3) body-frame inertia about the COM
    second_moments: torch.Tensor  # (B, 3, 3) integral of x x^T dm about the body origin
    total_mass: float


_cache: "weakref.WeakKeyDictionary[Character, Tables]" = weakref.WeakKeyDictionary()


def tables(ch: Character) -> Tables:
    """Derived constant tables of ``ch`` (computed once per character object)."""
    t = _cache.get(ch)
    if t is None:
        t = _cache[ch] = _build_tables(ch)
    return t


def _build_tables(ch: Character) -> Tables:
    B = ch.n_bodies
    qs = ch.q_start
    quat_cols, quat_body, eul_cols, eul_axes, eul_body, eul_slot = [], [], [], [], [], []
    for i, b in enumerate(ch.bodies):
        j = b.joint
        if j.type in ("free", "ball"):
            s = qs[i] + (3 if j.type == "free" else 0)
            quat_cols.append([s, s + 1, s + 2, s + 3])
            quat_body.append(i)
        elif j.type == "euler":
            for k, a in enumerate(j.axes):
                eul_cols.append(qs[i] + k)
                eul_axes.append(_AXIS[a])
                eul_body.append(i)
                eul_slot.append(k)
    J, K = len(quat_cols), len(eul_cols)
    n_slots = max([1] + [s + 1 for s in eul_slot])
    slots = [np.zeros(B, dtype=np.int64) for _ in range(n_slots)]
    for jj, bi in enumerate(quat_body):
        slots[0][bi] = 1 + jj
    for kk, (bi, s) in enumerate(zip(eul_body, eul_slot)):
        slots[s][bi] = 1 + J + kk
    axes = np.array(eul_axes, dtype=np.float64).reshape(K, 3)
    skew = np.zeros((K, 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
    skew -= skew.transpose(0, 2, 1)

    depth = ch.depth
    slices, parents_pos, order, pos = [], [], [], {}
    for d in range(depth.max() + 1):
        idx = np.flatnonzero(depth == d)
        par = np.array([pos[p] for p in ch.parents[idx]], dtype=np.int64) if d else np.zeros(0, np.int64)
        slices.append((len(order), len(order) + len(idx)))
        contiguous = d > 0 and np.array_equal(par, np.arange(par[0], par[0] + len(par)))
        parents_pos.append(slice(int(par[0]), int(par[0]) + len(par)) if contiguous else torch.as_tensor(par))
        for k, i in enumerate(idx):
            pos[i] = k
        order.extend(idx)
    perm = np.argsort(np.array(order))
    if slices[0] != (0, 1):      # the root's translation is q[:3]; world_states_by_level relies on it
        raise ValueError(f"character {ch.name!r} must have exactly one root body, has {slices[0][1]}")

    m = ch.masses
    c = ch.coms
    I = ch.inertias
    cov = 0.5 * np.trace(I, axis1=1, axis2=2)[:, None, None] * np.eye(3) - I
    second = cov + m[:, None, None] * np.einsum("bi,bj->bij", c, c)
    # F = [sqrt(m) c, Lc; sqrt(m), 0] with Lc Lc^T = cov: F F^T is the homogeneous second moment
    w, V = np.linalg.eigh(cov)
    factors = np.zeros((B, 4, 4))
    factors[:, :3, 0], factors[:, 3, 0] = np.sqrt(m)[:, None] * c, np.sqrt(m)
    factors[:, :3, 1:] = V * np.sqrt(np.clip(w, 0.0, None))[:, None, :]
    f64 = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))  # noqa: E731
    return Tables(
        quat_cols=torch.as_tensor(np.array(quat_cols, dtype=np.int64).reshape(J, 4)),
        euler_cols=torch.as_tensor(np.array(eul_cols, dtype=np.int64)),
        euler_K=f64(skew), euler_K2=f64(skew @ skew), slots=[torch.as_tensor(s) for s in slots],
        level_order=torch.as_tensor(np.array(order, dtype=np.int64)), level_slices=slices,
        level_parents=parents_pos, perm=torch.as_tensor(perm),
        offsets_by_level=f64(ch.offsets[order]), mass_factors=f64(factors[order]).permute(1, 2, 0)[..., None],
        offsets=f64(ch.offsets), masses=f64(m),
        coms=f64(c), inertias=f64(I), second_moments=f64(second), total_mass=float(m.sum()))


@dataclass
class BodyStates:
    """World transforms of every body, ``X`` (T, B, 3, 4) = ``[R | p]`` (rotation; origin in m);
    with velocities given, ``dX`` is its time derivative. ``R``, ``p``, ``dR``, ``dp`` are views."""

    X: torch.Tensor
    dX: torch.Tensor | None = None

    R = property(lambda self: self.X[..., :3])
    p = property(lambda self: self.X[..., 3])
    dR = property(lambda self: None if self.dX is None else self.dX[..., :3])
    dp = property(lambda self: None if self.dX is None else self.dX[..., 3])


@dataclass
class LevelStates:
    """The hot-path layout of the same transforms: component-major, bodies in tree-level order.
    ``X`` (3, 4, B, T): ``X[:, :, k, t]`` is ``[R | p]`` of body ``tables(ch).level_order[k]``
    (body b sits at k = ``tables(ch).perm[b]``) at frame t; ``dX`` its time derivative. With
    ``perm`` the states hold only some bodies: body b sits at k = ``perm[b]`` (-1: absent)."""

    X: torch.Tensor
    dX: torch.Tensor | None = None
    perm: torch.Tensor | None = None


def forward_kinematics(ch: Character, q: torch.Tensor, qdot: torch.Tensor | None = None) -> BodyStates:
    """World transforms of all bodies for q (T, n); with qdot (T, n), their time derivatives.

    Quaternions are normalized inside, so any non-zero quaternion is a valid pose.
    """
    st = world_states_by_level(ch, q, qdot)
    perm = tables(ch).perm
    fm = lambda x: None if x is None else x[:, :, perm].permute(3, 2, 0, 1).contiguous()  # noqa: E731
    return BodyStates(fm(st.X), fm(st.dX))


def world_states_by_level(ch: Character, q: torch.Tensor, qdot: torch.Tensor | None = None) -> LevelStates:
    """Like :func:`forward_kinematics`, as :class:`LevelStates` (sums over bodies need no
    reordering, and products are cheap in that layout)."""
    if not isinstance(q, torch.Tensor):                    # a numpy array or nested lists
        q = torch.as_tensor(np.asarray(q, dtype=np.float64))
    if q.ndim != 2 or q.shape[1] != ch.n_dofs:
        raise ValueError(f"q must have shape (T, {ch.n_dofs}) for {ch.name!r}, got {tuple(q.shape)}")
    tb = tables(ch)
    T, B, dt = q.shape[0], ch.n_bodies, q.dtype
    vel = qdot is not None
    sizes = [b - a for a, b in tb.level_slices]
    Rl, dRl = _local_rotations(ch, q, qdot, order=tb.level_order)         # (3, 3, B, T)
    # local transforms [R_l | offset] (the root's offset is its translation), then the 4th row
    offs = tb.offsets_by_level[1:].to(dt).T[:, None, :, None].expand(3, 1, B - 1, T)
    top = torch.cat([Rl, torch.cat([q.T[:3, None, None], offs], dim=2)], dim=1)   # (3, 4, B, T)
    row = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=dt).reshape(1, 4, 1, 1).expand(1, 4, B - 1, T)
    Xl = torch.cat([top[:, :, 1:], row]).split(sizes[1:], dim=2)
    X = [top[:, :, :1]]
    if vel:
        dtop = torch.cat([dRl, torch.cat([qdot.T[:3, None, None], torch.zeros_like(offs)], dim=2)], dim=1)
        dXl = torch.cat([dtop[:, :, 1:], torch.zeros_like(row)]).split(sizes[1:], dim=2)
        dX = [dtop[:, :, :1]]
    for k in range(1, len(sizes)):
        par = tb.level_parents[k] if sizes[k - 1] > 1 else slice(None)     # one parent: broadcast
        Xp = X[-1][:, :, par]
        X.append(matmul_cm(Xp, Xl[k - 1]))
        if vel:
            dX.append(matmul_cm(dX[-1][:, :, par], Xl[k - 1]) + matmul_cm(Xp, dXl[k - 1]))
    return LevelStates(torch.cat(X, dim=2), torch.cat(dX, dim=2) if vel else None)


def local_rotations(ch: Character, q: torch.Tensor, qdot: torch.Tensor | None = None, order=None):
    """Each body's rotation relative to its parent frame, (T, B, 3, 3), and its time derivative
    (None without qdot). Fixed joints and bodies without rotation give the identity. ``order``
    (B,) lists the bodies in the order wanted (default: the character's)."""
    return tuple(None if x is None else x.permute(3, 2, 0, 1) for x in _local_rotations(ch, q, qdot, order))


def _local_rotations(ch: Character, q: torch.Tensor, qdot: torch.Tensor | None = None, order=None):
    """:func:`local_rotations`, component-major: (3, 3, B, T)."""
    tb = tables(ch)
    T, dt = q.shape[0], q.dtype
    vel = qdot is not None
    qT, dT = q.T, (qdot.T if vel else None)
    qc, ec = tb.quat_cols.T, tb.euler_cols
    Rq, dRq = quat_matrix(qT[qc], dT[qc] if vel else None)                 # (3, 3, J, T)
    Re, dRe = axis_matrix(qT[ec], tb.euler_K.to(dt).permute(1, 2, 0), tb.euler_K2.to(dt).permute(1, 2, 0),
                          dT[ec] if vel else None)                          # (3, 3, K, T)
    eye = torch.eye(3, dtype=dt)[:, :, None, None].expand(3, 3, 1, T)
    rows = torch.cat([eye, Rq, Re], dim=2)
    slots = torch.cat(tb.slots if order is None else [g[order] for g in tb.slots])
    S = rows[:, :, slots].split(len(slots) // len(tb.slots), dim=2)     # one gather for all slots
    Rl = S[0]
    for s in S[1:]:
        Rl = matmul_cm(Rl, s)
    if not vel:
        return Rl, None
    drows = torch.cat([torch.zeros_like(eye), dRq, dRe], dim=2)
    dS = drows[:, :, slots].split(len(slots) // len(tb.slots), dim=2)
    dRl, acc = dS[0], S[0]
    for s, ds in zip(S[1:], dS[1:]):
        dRl = matmul_cm(dRl, s) + matmul_cm(acc, ds)
        acc = matmul_cm(acc, s)
    return Rl, dRl


def homogeneous(points: torch.Tensor) -> torch.Tensor:
    """Points (K, 3) as (K, 4) with a 1 appended, to multiply by 3x4 transforms ``[R | p]``."""
    return torch.cat([points, points.new_ones(len(points), 1)], dim=1)


def body_points(ch: Character, q: torch.Tensor, body: str | int, points) -> torch.Tensor:
    """World positions (T, P, 3) of body-frame ``points`` (P, 3) of one body over q (T, n)."""
    i = ch.body_index(body) if isinstance(body, str) else int(body)
    X = world_states_by_level(ch, q).X[:, :, int(tables(ch).perm[i])]     # (3, 4, T)
    pts = torch.as_tensor(np.asarray(points, dtype=np.float64), dtype=q.dtype).reshape(-1, 3)
    return torch.einsum("ijt,pj->tpi", X, homogeneous(pts))
