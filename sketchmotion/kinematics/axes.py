"""Each pose coordinate's motion as a screw about a world axis (no autodiff).

Columns: per body in order, the free joint's 3 translations, 3 rotation-vector entries per
quaternion joint (a body-frame increment, q <- q exp(w / 2)) and the Euler angles. Moving along
column c turns the bodies below ``body[c]`` about the world axis W_c through the joint centre
O_c (a translation moves them along W_c), so the derivative of any body point x is W x (x - O)
(or W): the IK's Jacobians and the solver's per-frame derivatives come from these.
"""
from __future__ import annotations

import numpy as np
import torch

from ..character.model import Character
from .fk import tables
from .rotations_torch import axis_matrix


class CoordinateAxes:
    """The column tables of a character (see the module docstring)."""

    def __init__(self, ch: Character):
        trans, quats, eulers = [], [], []        # (q column, tangent column[, body])
        body, kind, k = [], [], 0                # per tangent column: moving body, 0/1/2 = t/quat/Euler
        eslots = {}                              # slot -> [(body, q column, tangent column, axis)]
        for i, (b, s) in enumerate(zip(ch.bodies, ch.q_start[:-1])):
            j = b.joint
            if j.type == "free":
                trans.append((s, k))
                body += [i] * 3
                kind += [0] * 3
                k, s = k + 3, s + 3
            if j.type in ("free", "ball"):
                quats.append((s, k, i))
                body += [i] * 3
                kind += [1] * 3
                k += 3
            elif j.type == "euler":
                for a, ax in enumerate(j.axes):
                    # the coordinate's index among the Euler ones is its row in fk's axis tables
                    eslots.setdefault(a, []).append((i, s + a, k + a, "xyz".index(ax), len(eulers)))
                    eulers.append((s + a, k + a))
                body += [i] * len(j.axes)
                kind += [2] * len(j.axes)
                k += len(j.axes)
        self.nv, self.trans = k, trans
        T = lambda x: torch.tensor(x, dtype=torch.long)            # noqa: E731
        self.qs, self.qd, self.qb = (T([x[c] for x in quats]) for c in range(3))
        self.es, self.ed = T([a for a, _ in eulers]), T([b for _, b in eulers])
        self.body, self.kind = T(body), T(kind)
        self.is_trans = self.kind == 0
        self.trans_axis = torch.eye(3, dtype=torch.float64).repeat(len(trans), 1)
        self.ebody = T(sorted({b for rows in eslots.values() for b, *_ in rows}))
        pos = {b: e for e, b in enumerate(self.ebody.tolist())}
        par = ch.parents[self.ebody.numpy()] if len(self.ebody) else np.zeros(0, int)
        self.eparent = T(np.where(par < 0, ch.n_bodies, par))     # the root's parent: the identity
        tb, eye = tables(ch), np.eye(3)
        self.eslots = []                        # per slot: Euler bodies, q columns, tangent columns, axes, K, K^2
        for _, rows in sorted(eslots.items()):
            b, qc, tc, ax, e = (list(x) for x in zip(*rows))
            self.eslots.append((T([pos[x] for x in b]), T(qc), T(tc), torch.as_tensor(eye[ax]),
                                tb.euler_K[e].permute(1, 2, 0), tb.euler_K2[e].permute(1, 2, 0)))

    def world_axes(self, q, R, p):
        """World axis W and centre O (P, nv, 3) of every column at poses q (P, n) with the
        bodies' world rotations R (P, B, 3, 3) and origins p (P, B, 3): moving along column c
        turns the bodies below ``body[c]`` about W_c through O_c (a translation column moves
        them along W_c)."""
        P = q.shape[0]
        W = torch.zeros(P, self.nv, 3, dtype=q.dtype)
        W[:, self.is_trans] = self.trans_axis.to(q.dtype)
        W[:, self.qd[:, None] + torch.arange(3)] = R.transpose(-1, -2)[:, self.qb]     # columns of R
        if len(self.ebody):
            Rx = torch.cat([R, torch.eye(3, dtype=q.dtype).expand(P, 1, 3, 3)], dim=1)
            A = Rx[:, self.eparent]                                        # parent frames (P, E, 3, 3)
            for sel, qc, tc, axis, K, K2 in self.eslots:                   # R_l = R_a1 R_a2 R_a3
                As = A[:, sel]
                W[:, tc] = (As @ axis.to(q.dtype)[..., None])[..., 0]
                Ra = axis_matrix(q[:, qc].T, K.to(q.dtype), K2.to(q.dtype))[0].permute(3, 2, 0, 1)  # (P, sel, 3, 3)
                A = A.clone()
                A[:, sel] = As @ Ra
        return W, p[:, self.body]
