"""Batched forward kinematics over all frames at once (torch, float64, differentiable).

Bodies are processed one tree level at a time: every body at depth d is composed with its
parent (depth d-1) in one batched matmul, so the cost is a handful of tensor ops per level,
independent of the number of bodies, and linear in the number of frames.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import torch

from ..character.model import Character
from .rotations import axis_matrix, quat_matrix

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
    masses_by_level: torch.Tensor
    coms_by_level: torch.Tensor
    inertias_by_level: torch.Tensor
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

    m = ch.masses
    c = ch.coms
    I = ch.inertias
    cov = 0.5 * np.trace(I, axis1=1, axis2=2)[:, None, None] * np.eye(3) - I
    second = cov + m[:, None, None] * np.einsum("bi,bj->bij", c, c)
    f64 = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))  # noqa: E731
    return Tables(
        quat_cols=torch.as_tensor(np.array(quat_cols, dtype=np.int64).reshape(J, 4)),
        euler_cols=torch.as_tensor(np.array(eul_cols, dtype=np.int64)),
        euler_K=f64(skew), euler_K2=f64(skew @ skew), slots=[torch.as_tensor(s) for s in slots],
        level_order=torch.as_tensor(np.array(order, dtype=np.int64)), level_slices=slices,
        level_parents=parents_pos, perm=torch.as_tensor(perm),
        offsets_by_level=f64(ch.offsets[order]), masses_by_level=f64(m[order]), coms_by_level=f64(c[order]),
        inertias_by_level=f64(I[order]), offsets=f64(ch.offsets), masses=f64(m),
        coms=f64(c), inertias=f64(I), second_moments=f64(second), total_mass=float(m.sum()))


@dataclass
class BodyStates:
    """World transforms of every body: ``R`` (T, B, 3, 3), ``p`` (T, B, 3) (m); with
    velocities given, ``dR`` and ``dp`` are their time derivatives (1/s, m/s)."""

    R: torch.Tensor
    p: torch.Tensor
    dR: torch.Tensor | None = None
    dp: torch.Tensor | None = None


def forward_kinematics(ch: Character, q: torch.Tensor, qdot: torch.Tensor | None = None) -> BodyStates:
    """World transforms of all bodies for q (T, n); with qdot (T, n), their time derivatives.

    Quaternions are normalized inside, so any non-zero quaternion is a valid pose.
    """
    st = world_states_by_level(ch, q, qdot)
    perm = tables(ch).perm
    return BodyStates(*(None if x is None else x[:, perm] for x in (st.R, st.p, st.dR, st.dp)))


def world_states_by_level(ch: Character, q: torch.Tensor, qdot: torch.Tensor | None = None) -> BodyStates:
    """Like :func:`forward_kinematics`, with bodies in tree-level order ``tables(ch).level_order``
    (sums over bodies need no reordering). All outputs are contiguous: strided views of small
    matrices make later elementwise ops an order of magnitude slower."""
    if q.ndim != 2 or q.shape[1] != ch.n_dofs:
        raise ValueError(f"q must have shape (T, {ch.n_dofs}) for {ch.name!r}, got {tuple(q.shape)}")
    tb = tables(ch)
    vel = qdot is not None
    sizes = [b - a for a, b in tb.level_slices]
    Rl, dRl = local_rotations(ch, q, qdot, order=tb.level_order)
    Rls = Rl.split(sizes, dim=1)
    offs = tb.offsets_by_level.to(q.dtype).split(sizes, dim=0)
    R, p = [Rls[0]], [q[:, None, :3]]
    if vel:
        dRls = dRl.split(sizes, dim=1)
        dR, dp = [dRls[0]], [qdot[:, None, :3]]
    for k in range(1, len(sizes)):
        par = tb.level_parents[k]
        Rp, pp = R[-1][:, par], p[-1][:, par]
        R.append(Rp @ Rls[k])
        p.append(pp + (Rp @ offs[k][..., None])[..., 0])
        if vel:
            dRp, dpp = dR[-1][:, par], dp[-1][:, par]
            dR.append(dRp @ Rls[k] + Rp @ dRls[k])
            dp.append(dpp + (dRp @ offs[k][..., None])[..., 0])
    if not vel:
        return BodyStates(torch.cat(R, dim=1), torch.cat(p, dim=1))
    return BodyStates(torch.cat(R, dim=1), torch.cat(p, dim=1), torch.cat(dR, dim=1), torch.cat(dp, dim=1))


def local_rotations(ch: Character, q: torch.Tensor, qdot: torch.Tensor | None = None, order=None):
    """Each body's rotation relative to its parent frame, (T, B, 3, 3), and its time derivative
    (None without qdot). Fixed joints and bodies without rotation give the identity. ``order``
    (B,) lists the bodies in the order wanted (default: the character's)."""
    tb = tables(ch)
    T, dt = q.shape[0], q.dtype
    vel = qdot is not None
    Rq, dRq = quat_matrix(q[:, tb.quat_cols], qdot[:, tb.quat_cols] if vel else None)
    Re, dRe = axis_matrix(q[:, tb.euler_cols], tb.euler_K.to(dt), tb.euler_K2.to(dt),
                          qdot[:, tb.euler_cols] if vel else None)
    eye = torch.eye(3, dtype=dt).expand(T, 1, 3, 3)
    rows = torch.cat([eye, Rq, Re], dim=1)
    slots = tb.slots if order is None else [g[order] for g in tb.slots]
    S = [rows[:, g] for g in slots]
    Rl = S[0]
    for s in S[1:]:
        Rl = Rl @ s
    if not vel:
        return Rl, None
    drows = torch.cat([torch.zeros_like(eye), dRq, dRe], dim=1)
    dS = [drows[:, g] for g in slots]
    dRl, acc = dS[0], S[0]
    for s, ds in zip(S[1:], dS[1:]):
        dRl = dRl @ s + acc @ ds
        acc = acc @ s
    return Rl, dRl


def body_points(ch: Character, q: torch.Tensor, body: str | int, points) -> torch.Tensor:
    """World positions (T, P, 3) of body-frame ``points`` (P, 3) of one body over q (T, n)."""
    i = ch.body_index(body) if isinstance(body, str) else int(body)
    fk = forward_kinematics(ch, q)
    pts = torch.as_tensor(np.asarray(points, dtype=np.float64), dtype=q.dtype).reshape(-1, 3)
    return torch.einsum("tij,pj->tpi", fk.R[:, i], pts) + fk.p[:, i, None]
