"""Inverse kinematics from mass points (paper, section 5.1) and the transition-pose editor.

:func:`solve_mass_point_ik` finds a full pose whose three mass points (lower body, upper body,
arms COMs, relative to the centre of support in the transition's frame) meet given targets while
its support points stay put and the pose stays close to a reference pose (the sketch's pose at
that frame), weighted by a similarity weight. It runs Levenberg-Marquardt on the stacked
residuals with the exact Jacobian (torch.func), projecting onto the joint limits each step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.func import jacrev

from .character.model import Character
from .kinematics import body_coms, forward_kinematics
from .transitions import group_masses


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray                 # (n,) the pose
    mass_point_error: float       # largest distance (m) of a mass point from its target
    support_error: float          # largest displacement (m) of a support point
    iterations: int


def _points_fn(ch: Character, support_pts: list[tuple[int, np.ndarray]]):
    W = torch.as_tensor(group_masses(ch) * ch.masses[None])
    W = W / W.sum(dim=1, keepdim=True)
    idx = torch.tensor([b for b, _ in support_pts], dtype=torch.long)
    loc = torch.as_tensor(np.array([p for _, p in support_pts]).reshape(-1, 3))

    def f(q):
        fk = forward_kinematics(ch, q[None])
        groups = W @ body_coms(ch, fk)[0]                           # (3, 3) world group COMs
        sup = torch.einsum("kij,kj->ki", fk.R[0, idx], loc) + fk.p[0, idx]
        return groups, sup
    return f


def solve_mass_point_ik(ch: Character, targets: np.ndarray, support_centre: np.ndarray, frame: np.ndarray,
                        q_ref: np.ndarray, q_init: np.ndarray | None = None,
                        support_points: list[tuple[str, np.ndarray]] = (), similarity: float = 1e-4,
                        iterations: int = 100, tol: float = 1e-5) -> IKResult:
    """targets (3, 3): mass points in the frame whose rows are ``frame`` (x, y, z axes, world)
    with origin ``support_centre``; q_ref (n,) the reference pose; support_points: (body name,
    body-frame point) pairs held at their world positions in q_ref; ``similarity`` weights
    closeness to q_ref (per DOF, squared) against the mass points (m, squared)."""
    tgt_world = torch.as_tensor(np.asarray(support_centre, float) + np.asarray(targets, float) @ np.asarray(frame, float))
    sup = [(ch.body_index(b), np.asarray(p, float)) for b, p in support_points] or [(0, np.zeros(3))]
    f = _points_fn(ch, sup)
    qr = torch.as_tensor(np.array(q_ref, dtype=float))
    with torch.no_grad():
        sup_ref = f(qr)[1]
    w_sup = 0.0 if not support_points else 10.0
    w_ref = float(np.sqrt(similarity))        # read by residual() at call time

    retract, nv = _tangent(ch)

    lo_np, hi_np = ch.dof_bounds()
    lo, hi = torch.as_tensor(lo_np), torch.as_tensor(hi_np)
    if q_init is None:
        # start off straight limbs: at a straight knee the first-order effect of bending is nil,
        # so a crouch target would pull the knee the wrong way; nudge Euler joints 0.05 rad toward
        # the middle of their range
        q_init = np.array(q_ref, dtype=float)
        ang = np.array([n.split(":")[1].startswith("r") for n in ch.dof_names])   # Euler angles only
        q_init[ang] += 0.05 * np.sign(0.5 * (lo_np[ang] + hi_np[ang]) - q_init[ang])
    q = torch.tensor(np.array(q_init, dtype=float))

    def residual(q):
        g, s = f(q)
        return torch.cat([(g - tgt_world).reshape(-1), w_sup * (s - sup_ref).reshape(-1), w_ref * (q - qr)])

    k = 0
    # similarity continuation: when the targets are not met to 5 mm, the pull towards q_ref is
    # relaxed (twice at most), so it acts as the tie-breaker among poses that meet them
    for _ in range(3):
        q, it = _levenberg_marquardt(residual, retract, nv, q, lo, hi, iterations, tol)
        k += it
        with torch.no_grad():
            err = float((f(q)[0] - tgt_world).norm(dim=1).max())
        if err < 5e-3:
            break
        w_ref *= 10 ** -0.5
    with torch.no_grad():
        gq, sq = f(q)
    return IKResult(q.numpy().copy(), float((gq - tgt_world).norm(dim=1).max()),
                    float((sq - sup_ref).norm(dim=1).max()) if support_points else 0.0, k)


def _qmul(a, b):
    w1, x1, y1, z1 = a.unbind(-1)
    w2, x2, y2, z2 = b.unbind(-1)
    return torch.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1)


def _tangent(ch: Character):
    """The pose manifold's local parametrization: a tangent vector holds 3 translations, then 3
    rotation-vector entries per quaternion joint (a body-frame increment) and the Euler angles;
    ``retract(q, d)`` moves q along it and keeps every quaternion unit, so the solver sees no
    redundant quaternion scale."""
    trans, quats, eulers = [], [], []
    k = 0
    for b, s in zip(ch.bodies, ch.q_start[:-1]):
        j = b.joint
        if j.type == "free":
            trans.append((s, k))
            k += 3
            s += 3
        if j.type in ("free", "ball"):
            quats.append((s, k))
            k += 3
        elif j.type == "euler":
            eulers += [(s + a, k + a) for a in range(len(j.axes))]
            k += len(j.axes)
    qs = torch.tensor([a for a, _ in quats], dtype=torch.long)
    qd = torch.tensor([b for _, b in quats], dtype=torch.long)
    es = torch.tensor([a for a, _ in eulers], dtype=torch.long)
    ed = torch.tensor([b for _, b in eulers], dtype=torch.long)

    def retract(q, d):
        out = q.clone()
        for a, b in trans:
            out[a:a + 3] = q[a:a + 3] + d[b:b + 3]
        if len(qs):
            v = d[qd[:, None] + torch.arange(3)]                       # (J, 3)
            th = torch.sqrt((v * v).sum(-1, keepdim=True) + 1e-24)
            e = torch.cat([torch.cos(th / 2), 0.5 * torch.sinc(th / (2 * torch.pi)) * v], -1)
            u = q[qs[:, None] + torch.arange(4)]
            u = _qmul(u / u.norm(dim=-1, keepdim=True), e)
            out[qs[:, None] + torch.arange(4)] = u
        if len(es):
            out[es] = q[es] + d[ed]
        return out
    return retract, k


def _levenberg_marquardt(residual, retract, nv, q, lo, hi, iterations, tol):
    """Minimize |residual(q)|^2 over the pose manifold (steps in the tangent space, Euler angles
    projected onto their bounds)."""
    lam = 1e-3
    r = residual(q)
    cost = float(r @ r)
    zero = torch.zeros(nv, dtype=q.dtype)
    k = 0
    for k in range(1, iterations + 1):
        J = jacrev(lambda d: residual(retract(q, d)))(zero)
        A = J.T @ J
        g = J.T @ r
        while True:
            step = torch.linalg.solve(A + lam * torch.diag(torch.diag(A) + 1e-9), -g)
            with torch.no_grad():
                q_new = torch.clamp(retract(q, step), lo, hi)
            r_new = residual(q_new)
            c_new = float(r_new @ r_new)
            if c_new < cost or lam > 1e8:
                break
            lam *= 10
        if c_new >= cost:
            break
        improvement = cost - c_new
        q, r, cost = q_new, r_new, c_new
        lam = max(lam / 3, 1e-9)
        if improvement < max(tol * tol, 1e-5 * cost):   # settled (targets met, or out of reach)
            break
    return q, k
