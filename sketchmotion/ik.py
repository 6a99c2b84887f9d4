"""Inverse kinematics from mass points (paper, section 5.1).

:func:`solve_mass_point_ik` finds a full pose whose three mass points (lower body, upper body,
arms COMs, relative to the centre of support in the transition's frame) meet given targets while
its support points stay put, its soles stay above the floor, its joints within their limits,
and the pose stays close to a reference pose (the sketch's pose at that frame) in mass
displacement, weighted by a similarity weight. It runs Levenberg-Marquardt with geodesic
acceleration on the stacked residuals, with exact Jacobians from the joint axes (no autodiff:
:class:`_Tangent`), Euler angles and ball joints' cones held at a bound the step pushes
against (:class:`_Limits`); :func:`solve_mass_point_ik_batch` solves several poses in one
batched pass.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .character.model import Character
from .kinematics import BodyStates, body_coms, forward_kinematics, tables
from .kinematics.axes import CoordinateAxes
from .character.geometry import sole_points
from .transitions import group_masses

# How far (m) IK may leave a suggestion's mass points with the supports held and the suggestion
# still stand. On the gallery's two-foot jumps IK meets them to 0.04-5 mm; turns, splits and
# hops leave 11-60 mm (the supports hold a stance the example's did not have) and still help
# the solve. A two-foot pose at the running's one-foot landings stays 154 mm off, a pose
# from a skater's landing 503 mm: what IK makes of those is no longer the example's pose.
REACH = 0.1


# per rad^2 of every DOF's distance from q_ref, beside the mass displacement (IKJob.similarity):
# a regularization that keeps Levenberg-Marquardt out of the many directions that move the mass
# points little (at 1e-8 a DeepMimic spin landing with lowered targets ended 12 mm short after
# 300 iterations, at 1e-5 6 mm; at 1e-4 alone, without the mass displacement, 1 mm, but the
# broad jump's and the twist jumps' takeoffs then stand on straight knees)
DOF_SIMILARITY = 1e-5


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray                 # (n,) the pose
    mass_point_error: float       # largest distance (m) of a mass point from its target
    support_error: float          # largest displacement (m) of a support point
    iterations: int
    penetration: float = 0.0      # deepest sole sample below the floor (m; 0 without a floor)


@dataclass(frozen=True)
class IKJob:
    """One pose to find (the arguments of :func:`solve_mass_point_ik`)."""
    targets: np.ndarray
    support_centre: np.ndarray
    frame: np.ndarray
    q_ref: np.ndarray
    q_init: np.ndarray | None = None
    support_points: tuple = ()
    similarity: float = 1e-4
    floor: float | None = None        # the ground height: soles kept above it (None: no floor)


def solve_mass_point_ik(ch: Character, targets: np.ndarray, support_centre: np.ndarray, frame: np.ndarray,
                        q_ref: np.ndarray, q_init: np.ndarray | None = None,
                        support_points: list[tuple[str, np.ndarray]] = (), similarity: float = 1e-4,
                        iterations: int = 100, tol: float = 1e-5, floor: float | None = None) -> IKResult:
    """targets (3, 3): mass points in the frame whose rows are ``frame`` (x, y, z axes, world)
    with origin ``support_centre``; q_ref (n,) the reference pose; support_points: (body name,
    body-frame point) pairs held at their world positions in q_ref; ``similarity`` weights
    closeness to q_ref, the mass displacement between the poses per kg of the body (m^2, the
    paper's section 7 metric), against the mass points (m, squared); with a ``floor``
    height the soles of the feet and toes are kept above it (a penalty on the depth below). Euler
    angles stay within their limits and ball joints within their ``max_angle``."""
    job = IKJob(targets, support_centre, frame, q_ref, q_init, tuple(support_points), similarity, floor)
    return solve_mass_point_ik_batch(ch, [job], iterations, tol)[0]


def solve_mass_point_ik_batch(ch: Character, jobs: list[IKJob], iterations: int = 100,
                              tol: float = 1e-5) -> list[IKResult]:
    """Several independent poses of one character at once: the forward kinematics of all of them
    is one batched pass, so P poses cost about what one does (a motion's takeoff and landing
    poses are found together)."""
    P = len(jobs)
    if P == 0:
        return []
    W = torch.as_tensor(group_masses(ch) * ch.masses[None])
    W = W / W.sum(dim=1, keepdim=True)
    S = max([1] + [len(j.support_points) for j in jobs])
    idx = np.zeros((P, S), dtype=np.int64)              # padded support points (weight 0)
    loc = np.zeros((P, S, 3))
    w_sup = np.zeros((P, S))
    for i, j in enumerate(jobs):
        for k, (b, pt) in enumerate(j.support_points):
            idx[i, k], loc[i, k], w_sup[i, k] = ch.body_index(b), np.asarray(pt, float), 10.0
    idx_t, loc_t = torch.as_tensor(idx), torch.as_tensor(loc)
    # sole samples of every foot and toe body, and each pose's floor (weight 0 without one)
    soles = [(ch.body_index(b), sole_points(ch.bodies[ch.body_index(b)])) for b in ch.bodies_of("foot", "toes")]
    sole_body = torch.as_tensor(np.concatenate([np.full(len(p), b) for b, p in soles] or [np.zeros(0, int)]))
    sole_loc = torch.as_tensor(np.concatenate([p for _, p in soles] or [np.zeros((0, 3))]))
    floor = torch.as_tensor([[0.0 if j.floor is None else float(j.floor)] for j in jobs])
    w_floor = torch.as_tensor([[0.0 if j.floor is None else 10.0] for j in jobs])

    def points(q, idx, loc):                            # q (k p, n) -> groups (k p, 3, 3), support (k p, S, 3)
        fk = forward_kinematics(ch, q)
        groups = torch.einsum("gb,pbi->pgi", W, body_coms(ch, fk))
        k = len(q) // len(idx)
        at = (torch.arange(len(q))[:, None], _stack(idx, k))
        sup = torch.einsum("psij,psj->psi", fk.R[at], _stack(loc, k)) + fk.p[at]
        return groups, sup, fk

    def depth(fk, fl):                                  # (k p, K): how far each sole sample is below the floor fl (p, 1)
        y = torch.einsum("pkj,kj->pk", fk.R[:, sole_body, 1], sole_loc) + fk.p[:, sole_body, 1]
        return torch.clamp(y - _stack(fl, len(y) // len(fl)), max=0.0)

    tgt = torch.as_tensor(np.stack([np.asarray(j.support_centre, float) + np.asarray(j.targets, float)
                                    @ np.asarray(j.frame, float) for j in jobs]))
    qr = torch.as_tensor(np.stack([np.array(j.q_ref, dtype=float) for j in jobs]))
    with torch.no_grad():
        sup_ref = points(qr, idx_t, loc_t)[1]
    ws = torch.as_tensor(w_sup)[..., None]
    w_sim = torch.as_tensor([float(np.sqrt(j.similarity / ch.total_mass)) for j in jobs])[:, None]
    w_dof = torch.full((P, 1), float(np.sqrt(DOF_SIMILARITY)), dtype=torch.float64)

    tg = _Tangent(ch)
    anc = torch.as_tensor(ch.ancestry[:, tg.body.numpy()], dtype=torch.float64)     # (B, nv)
    m_groups = W @ anc                                                            # (3, nv)
    m_sup, m_sole = anc[idx_t], anc[sole_body]                                    # (P, S, nv), (K, nv)
    lo_np, hi_np = ch.dof_bounds()
    limits = _Limits(ch, tg)
    ang = np.array([n.split(":")[1].startswith("r") for n in ch.dof_names])   # Euler angles only
    q0 = []
    for j in jobs:
        if j.q_init is None:
            # start off straight limbs: at a straight knee the first-order effect of bending is
            # nil, so a crouch target would pull the knee the wrong way; nudge Euler joints
            # 0.05 rad toward the middle of their range
            qi = np.array(j.q_ref, dtype=float)
            qi[ang] += 0.05 * np.sign(0.5 * (lo_np[ang] + hi_np[ang]) - qi[ang])
        else:
            qi = np.array(j.q_init, dtype=float)
        q0.append(qi)
    q = limits.project(torch.as_tensor(np.stack(q0)))

    # closeness to q_ref as the mass displacement between the poses (section 7's metric: the
    # paper's remedy for bending at the waist to lower the COM), per unit of the body's mass:
    # the rows sqrt(similarity / M) (Y - Y_ref) of the bodies' equivalent mass points Y = X F
    mp = _MassPoints(ch, anc)
    with torch.no_grad():
        Y_ref = mp.points(forward_kinematics(ch, qr).X)

    def select(sel, w_sim):
        """The rows and their Jacobian for the poses ``sel`` (indices) alone, with the
        similarity weights w_sim (P, 1): poses that settled are no longer evaluated (on 16 jumps
        in a row a few of the 32 transition poses take 200 iterations, most 60 or fewer)."""
        p = len(sel)
        idx, loc, fl, wf, tgt_s, ws_s, ref_s, Yr, m_s = (x[sel] for x in (
            idx_t, loc_t, floor, w_floor, tgt, ws, sup_ref, Y_ref, m_sup))
        w_s = w_sim[sel]
        rows = torch.arange(p)[:, None]

        def kinematic(q):
            """(rows (k p, ...): targets, held support, floor, mass displacement from q_ref
            weighted by w_sim; the transforms) for q, the p poses stacked k times."""
            g, s, fk = points(q, idx, loc)
            k = len(q) // p
            Y = mp.points(fk.X)
            return torch.cat([(g - _stack(tgt_s, k)).reshape(len(q), -1),
                              (_stack(ws_s, k) * (s - _stack(ref_s, k))).reshape(len(q), -1),
                              _stack(wf, k) * depth(fk, fl),
                              _stack(w_s, k) * (Y - _stack(Yr, k)).reshape(len(q), -1)], dim=1), fk

        def jacobian(q, fk):                            # d kinematic(retract(q, d)) / d d at d = 0
            Wc, Oc = tg.axes(q, fk)
            coms = body_coms(ch, fk)
            Mg = torch.einsum("gb,bc,pbi->pgci", W, anc, coms)
            s = torch.einsum("psij,psj->psi", fk.R[rows, idx], loc) + fk.p[rows, idx]
            y = torch.einsum("pkij,kj->pki", fk.R[:, sole_body], sole_loc) + fk.p[:, sole_body]
            Jg = _moment_jacobian(Wc, Oc, tg.is_trans, m_groups[None], Mg)
            Js = _moment_jacobian(Wc, Oc, tg.is_trans, m_s, m_s[..., None] * s[:, :, None])
            Jf = _moment_jacobian(Wc, Oc, tg.is_trans, m_sole[None], m_sole[None, ..., None] * y[:, :, None])[:, :, 1]
            below = ((y[..., 1] - fl) <= 0).to(q.dtype)
            Jd = mp.jacobian(Wc, Oc, tg.is_trans, fk.X)
            return torch.cat([Jg.reshape(p, -1, tg.nv), (ws_s[..., None] * Js).reshape(p, -1, tg.nv),
                              (wf * below)[..., None] * Jf, w_s[..., None] * Jd.reshape(p, -1, tg.nv)], dim=1)
        return kinematic, jacobian, (w_dof[sel], qr[sel])

    def error(q):
        with torch.no_grad():
            return (points(q, idx_t, loc_t)[0] - tgt).norm(dim=-1).amax(dim=-1)

    k = torch.zeros(P, dtype=torch.long)
    todo = torch.ones(P, dtype=torch.bool)
    # similarity continuation: where the targets are not met to 5 mm, the pull towards q_ref is
    # relaxed (twice at most), so it acts as the tie-breaker among poses that meet them; a pose
    # whose error a round did not cut by a fifth is held by its limits, not by the pull, and
    # stops (the 4 jumps' last takeoff, 6 cm short with the spine on its cones, crawled through
    # all 300 iterations: 3.7 s of IK instead of 1.0)
    before = error(q)
    for _ in range(3):
        q, it = _levenberg_marquardt(lambda sel, w=w_sim: select(sel, w), tg, q, limits, iterations, tol, todo)
        k += it
        now = error(q)
        todo = todo & (now >= 5e-3) & (now <= 0.8 * before)
        before = now
        if not todo.any():
            break
        w_sim = torch.where(todo[:, None], w_sim * 10 ** -0.5, w_sim)
    with torch.no_grad():
        gq, sq, fk = points(q, idx_t, loc_t)
        deep = -depth(fk, floor).amin(dim=1) if len(sole_loc) else torch.zeros(P)
    g_err = (gq - tgt).norm(dim=-1).amax(dim=-1)
    s_err = (sq - sup_ref).norm(dim=-1)
    return [IKResult(q[i].numpy().copy(), float(g_err[i]),
                     float(s_err[i, :len(j.support_points)].max()) if j.support_points else 0.0, int(k[i]),
                     float(deep[i]) if j.floor is not None else 0.0)
            for i, j in enumerate(jobs)]


def _qmul(a, b):
    w1, x1, y1, z1 = a.unbind(-1)
    w2, x2, y2, z2 = b.unbind(-1)
    return torch.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1)


class _Tangent(CoordinateAxes):
    """The pose manifold's local parametrization: a tangent vector holds 3 translations, then 3
    rotation-vector entries per quaternion joint (a body-frame increment) and the Euler angles
    (the columns of :class:`~.kinematics.axes.CoordinateAxes`); :meth:`retract` moves q along
    it and keeps every quaternion unit, so the solver sees no redundant quaternion scale.
    :meth:`axes` gives each tangent column's world axis and centre, from which the Jacobian of
    any body point is a cross product (no autodiff)."""

    @property
    def euler(self):
        return self.es, self.ed              # the bounded coordinates: q columns, tangent columns

    def retract(self, q, d):                 # q (..., n), d (..., nv)
        out = q.clone()
        for a, b in self.trans:
            out[..., a:a + 3] = q[..., a:a + 3] + d[..., b:b + 3]
        if len(self.qs):
            v = d[..., self.qd[:, None] + torch.arange(3)]                 # (..., J, 3)
            th = torch.sqrt((v * v).sum(-1, keepdim=True) + 1e-24)
            e = torch.cat([torch.cos(th / 2), 0.5 * torch.sinc(th / (2 * torch.pi)) * v], -1)
            cols = self.qs[:, None] + torch.arange(4)
            u = q[..., cols]
            out[..., cols] = _qmul(u / u.norm(dim=-1, keepdim=True), e)
        if len(self.es):
            out[..., self.es] = q[..., self.es] + d[..., self.ed]
        return out

    def retract_jacobian(self, q):
        """d retract(q, d) / d d at d = 0, (P, n, nv): identity on translations and Euler angles,
        u * (0, e_i) / 2 on the quaternions."""
        P = q.shape[0]
        B = torch.zeros(P, q.shape[1], self.nv, dtype=q.dtype)
        for a, b in self.trans:
            B[:, a:a + 3, b:b + 3] = torch.eye(3, dtype=q.dtype)
        if len(self.qs):
            u = q[:, self.qs[:, None] + torch.arange(4)]
            u = u / u.norm(dim=-1, keepdim=True)                            # (P, J, 4)
            pure = torch.eye(4, dtype=q.dtype)[1:]                          # (0, e_i)
            L = 0.5 * _qmul(u[:, :, None, :], pure)                          # (P, J, 3, 4)
            B[:, self.qs[:, None, None] + torch.arange(4), self.qd[:, None, None] + torch.arange(3)[:, None]] = L
        B[:, self.es, self.ed] = 1.0
        return B

    def axes(self, q, fk):
        """World axis W and centre O (P, nv, 3) of every tangent column at poses q."""
        return self.world_axes(q, fk.R, fk.p)


def _stack(x: torch.Tensor, k: int) -> torch.Tensor:
    """x (P, ...) stacked k times along its first axis."""
    return x if k == 1 else x.repeat(k, *[1] * (x.ndim - 1))


def _moment_jacobian(W, O, is_trans, m, M):
    """Jacobian (P, K, 3, nv) of K weighted point sums (sum of w_b x_b over the bodies moved by
    each column: total weight m (P or 1, K, nv), weighted sum M (P, K, nv, 3)) given the column
    axes and centres (P, nv, 3): a rotation moves the sum by W x (M - m O), a translation by m W."""
    rot = torch.linalg.cross(W[:, None], M - m[..., None] * O[:, None])
    return torch.where(is_trans[:, None], m[..., None] * W[:, None], rot).transpose(-1, -2)


class _MassPoints:
    """Each body's four equivalent mass points (:mod:`.kinematics.mass_points`: their squared
    differences sum to the mass displacement) at poses with body transforms X (P, B, 3, 4), as
    (P, 4, B, 3), and their Jacobian in the tangent space; ``anc`` (B, nv): which tangent columns
    move which body."""

    def __init__(self, ch: Character, anc: torch.Tensor):
        self.F = tables(ch).mass_factors[:, :, tables(ch).perm, 0]           # (4, 4, B) body order
        # a point's weight: sqrt(m) for the COM column, 0 for the three direction columns
        self.m = (self.F[3][:, :, None] * anc[None]).reshape(-1, anc.shape[1])   # (4 B, nv)
        self.anc = anc.repeat(4, 1)

    def points(self, X):
        return torch.einsum("pbik,kjb->pjbi", X, self.F)

    def jacobian(self, W, O, is_trans, X):
        """(P, 4 B, 3, nv) given the tangent columns' world axes and centres W, O (P, nv, 3)."""
        Y = self.points(X).reshape(X.shape[0], -1, 3)
        return _moment_jacobian(W, O, is_trans, self.m[None], self.anc[None, ..., None] * Y[:, :, None])


class _Limits:
    """The pose's bounds in the tangent space of :class:`_Tangent`: Euler angles within their
    limits, limited ball joints (``max_angle`` below a half turn) within their cone."""

    def __init__(self, ch: Character, tg: "_Tangent"):
        lo, hi = ch.dof_bounds()
        self.lo, self.hi = torch.as_tensor(lo), torch.as_tensor(hi)
        cols, angles = ch.ball_limits()
        at = {int(a): int(b) for a, b in zip(tg.qs, tg.qd)}
        self.cols = torch.as_tensor(cols[:, None] + np.arange(4)).reshape(-1, 4)         # (J, 4) q columns
        self.dirs = torch.as_tensor(np.array([at[int(c)] for c in cols], dtype=np.int64)[:, None]
                                    + np.arange(3)).reshape(-1, 3)                      # (J, 3) tangent columns
        self.half = torch.as_tensor(0.5 * angles)
        self.tg = tg

    def project(self, q):
        """q with Euler angles clipped and every limited quaternion turned back onto its cone."""
        q = torch.clamp(q, self.lo, self.hi)
        if len(self.half):
            u = q[..., self.cols]
            w, v = u[..., :1], u[..., 1:]
            sign = torch.where(w < 0, -1.0, 1.0)                            # q and -q: keep q's sign
            out = torch.cat([sign * torch.cos(self.half)[..., None],
                             torch.sin(self.half)[..., None] * v / v.norm(dim=-1, keepdim=True).clamp(min=1e-12)], -1)
            past = _half_angle(u)[..., None] > self.half[..., None]
            q = q.clone()
            q[..., self.cols] = torch.where(past, out, u)
        return q

    def held(self, q, g):
        """(P, nv, nv) projector onto the step directions left free: an Euler angle at a bound
        or a ball joint on its cone whose descent direction -g points outwards is held (its
        coordinate, the cone's radial direction: the rotation's own axis, along which the angle grows)."""
        P, nv = q.shape[0], self.tg.nv
        es, ed = self.tg.euler
        keep = torch.ones(P, nv, dtype=q.dtype)
        keep[:, ed] = 1.0 - (((q[:, es] <= self.lo[es] + 1e-12) & (g[:, ed] > 0))
                             | ((q[:, es] >= self.hi[es] - 1e-12) & (g[:, ed] < 0))).to(q.dtype)
        Pi = torch.diag_embed(keep)
        if len(self.half):
            u = q[:, self.cols]
            a = u[..., 1:] * torch.sign(u[..., :1] + 1e-300)
            a = a / a.norm(dim=-1, keepdim=True).clamp(min=1e-12)          # (P, J, 3) the axis
            on = _half_angle(u) >= self.half - 1e-9
            out = (g[:, self.dirs] * a).sum(-1) < 0
            h = (on & out).to(q.dtype)[..., None, None] * a[..., :, None] * a[..., None, :]     # (P, J, 3, 3)
            rows = self.dirs[:, :, None].expand(-1, 3, 3)
            Pi[:, rows, self.dirs[:, None, :].expand(-1, 3, 3)] -= h
        return Pi


def _half_angle(u):
    """Half the rotation angle (...,) of quaternions u (..., 4), whichever their sign and norm."""
    return torch.acos((u[..., 0].abs() / u.norm(dim=-1)).clamp(max=1.0))


def _levenberg_marquardt(select, tg, q, limits, iterations, tol, active):
    """Minimize |kinematic(q)_i|^2 + |w_i (q_i - q_ref,i)|^2 for every pose i of the batch q
    (P, n) over the pose manifold (steps in the tangent space, within the joints' ``limits``,
    :class:`_Limits`), each pose with its own damping. ``select(sel)`` gives for the poses
    ``sel`` (indices into the batch) ``kinematic(q)``, the rows and the transforms
    (:class:`~.kinematics.BodyStates`) of q (k stacked copies of those poses at once),
    ``jacobian(q, transforms)``, the rows' Jacobian in the tangent space of ``tg``
    (:class:`_Tangent`), and ``reference`` = (w (p, 1), q_ref (p, n)). The ``active`` poses
    move until they settle, and only those still moving are evaluated. Returns q and the
    iterations per pose."""
    P = q.shape[0]
    q = q.clone()
    lam = torch.full((P,), 1e-3, dtype=q.dtype)
    cost = torch.full((P,), float("inf"), dtype=q.dtype)
    active = active.clone()
    its = torch.zeros(P, dtype=torch.long)
    eye = torch.eye(tg.nv, dtype=q.dtype)
    history = []
    chosen = None
    for _ in range(iterations):
        if not active.any():
            break
        sel = torch.nonzero(active)[:, 0]
        if chosen is None or not torch.equal(sel, chosen):
            kinematic, jacobian, (w_ref, qr) = select(sel)
            refs = {k: (_stack(w_ref, k), _stack(qr, k)) for k in (1, 2)}

            def residual(q, kinematic=kinematic, refs=refs):      # rows and transforms, k p poses
                rows, fk = kinematic(q)
                w, r0 = refs[len(q) // len(refs[1][0])]
                return torch.cat([rows, w * (q - r0)], dim=1), fk.X
            if chosen is None:
                with torch.no_grad():
                    r, X = residual(q[sel])
                cost[sel] = (r * r).sum(1)
            else:                                   # the active set only shrinks: keep their rows
                keep = torch.searchsorted(chosen, sel)
                r, X = r[keep], X[keep]
            chosen = sel
        p = len(sel)
        qs, cs, ls = q[sel], cost[sel], lam[sel]
        its[sel] += 1
        # the transforms of the last accepted trial: no forward kinematics of its own
        J = torch.cat([jacobian(qs, BodyStates(X)), w_ref[..., None] * tg.retract_jacobian(qs)], dim=1)
        A = J.transpose(1, 2) @ J
        g = (J.transpose(1, 2) @ r[..., None])[..., 0]
        # active set: a bound that the descent direction pushes outwards is held (its
        # direction removed from the step, an identity block in its place), instead of stepping
        # across and being projected back every time; then, per damping tried, one that the step
        # would cross
        Pi0 = limits.held(qs, g)
        trying = torch.ones(p, dtype=torch.bool)
        q_new, r_new, c_new, X_new = qs.clone(), r.clone(), cs.clone(), X.clone()
        while trying.any():
            Pi = Pi0
            for again in (True, False):
                Ah = Pi @ A @ Pi + (eye - Pi)
                M = Ah + ls[:, None, None] * (torch.diag_embed(torch.diagonal(Ah, dim1=1, dim2=2)) + 1e-9 * eye)
                step = torch.linalg.solve(M, -(Pi @ g[..., None]))[..., 0]
                if again:
                    Pi = Pi @ limits.held(qs, -step)
            with torch.no_grad():
                # the trial and, for the geodesic acceleration (Transtrum & Sethna 2012), a
                # tenth of it, in one batch: the residual's second directional derivative along
                # the step bends it along the curved valley that the weak similarity term leaves
                qb = limits.project(tg.retract(torch.cat([qs, qs]), torch.cat([step, 0.1 * step])))
                rb, Xb = residual(qb)
                qt, (rt, rh), (Xt, _) = qb[:p], rb.split(p), Xb.split(p)
                ct = (rt * rt).sum(1)
                rvv = 20 * ((rh - r) / 0.1 - (J @ step[..., None])[..., 0])
                acc = (Pi @ torch.linalg.solve(M, -(J.transpose(1, 2) @ rvv[..., None])))[..., 0]
                qg = limits.project(tg.retract(qs, step + 0.5 * acc))
                rg, Xg = residual(qg)
                cg = (rg * rg).sum(1)
                use = (2 * acc.norm(dim=1) <= 0.75 * step.norm(dim=1)) & (cg < ct)
                qt, rt, ct, Xt = (torch.where(use[:, None], qg, qt), torch.where(use[:, None], rg, rt),
                                  torch.where(use, cg, ct), torch.where(use[:, None, None, None], Xg, Xt))
            take = trying & ((ct < cs) | (ls > 1e8))
            q_new[take], r_new[take], c_new[take], X_new[take] = qt[take], rt[take], ct[take], Xt[take]
            trying &= ~take
            ls = torch.where(trying, ls * 10, ls)
        better = c_new < cs
        improvement = cs - c_new
        q[sel] = torch.where(better[:, None], q_new, qs)
        r = torch.where(better[:, None], r_new, r)
        X = torch.where(better[:, None, None, None], X_new, X)
        lam[sel] = torch.where(better, torch.clamp(ls / 3, min=1e-9), ls)
        # settled (targets met, or out of reach), or no decrease at all
        active[sel] = better & (improvement >= torch.clamp(1e-5 * c_new, min=tol * tol))
        cost[sel] = torch.where(better, c_new, cs)
        # crawling: less than 0.1% gained over the last 10 steps (a target out of reach pulls
        # the pose along a flat valley for hundreds of steps, a few millimetres in all)
        history.append(cost.clone())
        if len(history) > 10:
            active &= history[-11] - cost >= 1e-3 * history[-11]
    return q, its
