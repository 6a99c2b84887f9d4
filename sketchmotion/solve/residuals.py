"""The problem as one vector function of z = [q.flatten(), params] with a sparse Jacobian.

Every term's residual at a row "anchored" at frame a depends only on the poses of frames
a-1..a+1 (central differences in time; one-sided three-frame stencils at the ends) and on at
most one named parameter block. So the Jacobian is block-banded, and colouring the columns by
(frame mod 3, DOF) plus (index inside a parameter block) lets ``3 n + max block size``
forward-mode products (``torch.func.jvp`` under ``vmap``) recover it exactly, whatever the number
of frames: the cost grows linearly with the motion's length.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch

from ..problem import Keyframe, Problem, evaluate, term_sizes
from ..kinematics import tables
from ..problem.terms import (ContactPoint, CurveShape, FlightAngularMomentum, FlightCOM, FlightMomentum,
                             GroundClearance, GroundMomentum, QuaternionNorm)


class Residuals:
    """z -> (c, g, r): scaled equalities (== 0), scaled inequalities (>= 0), objective residuals
    (objective = |r|^2), for ``problem``; :meth:`jacobian` gives all three rows as one CSR."""

    def __init__(self, problem: Problem):
        self.problem = pb = problem
        self.T, self.n = pb.q_sketch.shape
        if self.T < 3:
            raise ValueError(f"a spacetime problem needs at least 3 frames, got {self.T}")
        self.nq = self.T * self.n
        self.N = self.nq + pb.n_params
        self.eq_sizes, self.ineq_sizes, self.obj_sizes = term_sizes(pb)
        self.eq_scale = torch.as_tensor(pb.row_scales(self.eq_sizes))
        self.ineq_scale = torch.as_tensor(pb.inequality_scales(self.ineq_sizes))
        self.me, self.mi = int(sum(self.eq_sizes.values())), int(sum(self.ineq_sizes.values()))
        self.mo = int(sum(self.obj_sizes.values()))
        self.m = self.me + self.mi + self.mo
        self._build_pattern()

    # -- evaluation ---------------------------------------------------------------------------
    def split_z(self, z: torch.Tensor):
        return z[:self.nq].reshape(self.T, self.n), z[self.nq:]

    def join(self, q, params) -> torch.Tensor:
        return torch.cat([torch.as_tensor(q, dtype=torch.float64).reshape(-1),
                          torch.as_tensor(params, dtype=torch.float64).reshape(-1)])

    def __call__(self, z: torch.Tensor) -> torch.Tensor:
        """All rows, [c; g; r]."""
        q, params = self.split_z(z)
        ev = evaluate(self.problem, q, params)
        parts = [torch.cat(list(ev.equalities.values())) / self.eq_scale if self.me else z.new_zeros(0),
                 torch.cat(list(ev.inequalities.values())) / self.ineq_scale if self.mi else z.new_zeros(0),
                 torch.cat(list(ev.residuals.values())) if self.mo else z.new_zeros(0)]
        return torch.cat(parts)

    def split(self, v):
        return v[:self.me], v[self.me:self.me + self.mi], v[self.me + self.mi:]

    def jacobian(self, z: torch.Tensor) -> "Linearization":
        """Values at z and the exact Jacobian, compressed (one column per colour)."""
        f = self.__call__

        def push(v):
            return torch.func.jvp(f, (z,), (v,))

        vals, JV = torch.func.vmap(push, out_dims=(None, 0))(self._seeds)   # JV: (colours, m)
        return Linearization(self, vals, JV)

    # -- sparsity ---------------------------------------------------------------------------------
    def _row_layout(self):
        """Per row: anchor frame and parameter block (offset, size) or (-1, 0), in [c; g; r] order."""
        pb, T = self.problem, self.T
        anchors, poff, psize = [], [], []

        def add(frames, per_frame, param=None):
            a = np.repeat(np.asarray(frames, dtype=np.int64), per_frame)
            anchors.append(a)
            off, size = pb.params[param] if param else (-1, 0)
            poff.append(np.full(len(a), off))
            psize.append(np.full(len(a), size))

        J = tables(pb.character).quat_cols.shape[0]
        for t in pb.equalities:
            if isinstance(t, Keyframe):
                add(t.frames, 1)
            elif isinstance(t, ContactPoint):
                add(t.frames, 3)
            elif isinstance(t, (FlightCOM, FlightMomentum, FlightAngularMomentum, GroundMomentum)):
                add(t.frames, 3, t.param)
            elif isinstance(t, QuaternionNorm):
                add(range(T), J)
            else:
                raise NotImplementedError(f"no sparsity layout for the equality term {type(t).__name__}")
        for t in pb.inequalities:
            if isinstance(t, GroundClearance):
                add(range(T), len(t.points))
            elif isinstance(t, CurveShape):
                add([0] * 9, 1, t.param)
            else:
                raise NotImplementedError(f"no sparsity layout for the inequality term {type(t).__name__}")
        for o in pb.objectives:
            if isinstance(o, Keyframe):
                add(o.frames, 1)
            elif isinstance(o, CurveShape):
                add([0] * 9, 1, o.param)
            elif o.kind == "mass_displacement":
                add(range(T - 1), 12 * pb.character.n_bodies)
            elif o.kind == "dof_velocity":
                add(range(T - 1), len(o.dofs))
            elif o.kind == "sketch":
                add(range(T), len(o.dofs))
            elif o.kind == "static_balance":
                add(o.frames, 2)
            else:
                raise NotImplementedError(f"no sparsity layout for the objective {o.kind!r}")
        cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0, np.int64)  # noqa: E731
        a, po, ps = cat(anchors), cat(poff), cat(psize)
        sizes = [*self.eq_sizes.values(), *self.ineq_sizes.values(), *self.obj_sizes.values()]
        if len(a) != sum(sizes):
            raise AssertionError(f"row layout has {len(a)} rows, the evaluator {sum(sizes)}")
        return a, po, ps

    def _build_gn_pattern(self, w, psize):
        """Index tables for J^T W J: rows grouped by window start w (padded), the frame blocks
        each window's colour blocks land in, the CSR layout of the q-q part, the parameter rows."""
        T, n = self.T, self.n
        counts = np.bincount(w, minlength=T - 2)
        order = np.argsort(w, kind="stable")
        start = np.concatenate([[0], np.cumsum(counts)])
        pad = np.full((T - 2, int(counts.max())), self.m, dtype=np.int64)     # index m = a zero row
        pad[w[order], np.arange(self.m) - start[w[order]]] = order
        self._pad = torch.as_tensor(pad)
        fk = _colour_frames(np.arange(T - 2))                               # (T-2, 3) frame of colour k
        blk = fk[:, :, None] * 5 + (fk[:, None, :] - fk[:, :, None] + 2)  # block (f, f'-f+2)
        self._blk = torch.as_tensor(blk.reshape(-1))
        # CSR of the q-q part from the (T, 5, n, n) block store
        f, o, i, j = np.meshgrid(np.arange(T), np.arange(5), np.arange(n), np.arange(n), indexing="ij")
        g = f + o - 2
        keep = (g >= 0) & (g < T)
        rows, cols = (f * n + i)[keep], (g * n + j)[keep]
        flat = np.flatnonzero(keep.reshape(-1))
        srt = np.lexsort((cols, rows))
        self._qq_take = flat[srt]
        self._qq_indices = cols[srt]
        self._qq_indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=self.nq))])
        self._param_rows = np.flatnonzero(psize > 0)

    def _build_pattern(self):
        T, n = self.T, self.n
        anchor, poff, psize = self._row_layout()
        pmax = max([size for _, size in self.problem.params.values()], default=0)
        self.n_colours = 3 * n + pmax
        seeds = np.zeros((self.n_colours, self.N))
        f = np.arange(T)
        for d in range(n):
            seeds[(f % 3) * n + d, f * n + d] = 1.0
        for name, (off, size) in self.problem.params.items():
            seeds[3 * n + np.arange(size), self.nq + off + np.arange(size)] = 1.0
        self._seeds = torch.as_tensor(seeds)
        # q entries: for each row, the frames w..w+2 of its window, every DOF
        w = np.clip(anchor - 1, 0, T - 3)                                   # window start of each row
        k = np.arange(3)
        frames = _colour_frames(w)                                          # (m, 3): frame of colour k
        rows_q = np.repeat(np.arange(self.m), 3 * n)
        cols_q = (frames[:, :, None] * n + np.arange(n)).reshape(-1)
        colour_q = np.tile((k[:, None] * n + np.arange(n)).reshape(-1), self.m)
        # parameter entries
        has = np.flatnonzero(psize > 0)
        rows_p = np.repeat(has, psize[has])
        j = np.concatenate([np.arange(s) for s in psize[has]]) if len(has) else np.zeros(0, np.int64)
        cols_p = self.nq + np.repeat(poff[has], psize[has]) + j
        colour_p = 3 * n + j
        rows = np.concatenate([rows_q, rows_p])
        cols = np.concatenate([cols_q, cols_p])
        colour = np.concatenate([colour_q, colour_p])
        order = np.lexsort((cols, rows))
        self._row, self._colour = rows[order], colour[order]
        self._indices = cols[order]
        self._indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=self.m))])
        self._build_gn_pattern(w, psize)


def _colour_frames(w: np.ndarray) -> np.ndarray:
    """(len(w), 3): in the window of frames w..w+2, the frame whose index mod 3 is k."""
    return w[:, None] + (np.arange(3)[None] - w[:, None]) % 3


class Linearization:
    """Residual values and the compressed Jacobian at one point, with the products a
    Gauss-Newton step needs."""

    def __init__(self, res: Residuals, values: torch.Tensor, JV: torch.Tensor):
        self.res, self.values, self.JV = res, values, JV
        self._J = None

    @property
    def J(self) -> sp.csr_matrix:
        """The Jacobian (m, N) as CSR."""
        if self._J is None:
            R = self.res
            data = self.JV.numpy()[R._colour, R._row]
            self._J = sp.csr_matrix((data, R._indices, R._indptr), shape=(R.m, R.N))
        return self._J

    def gauss_newton(self, weights: np.ndarray) -> sp.csc_matrix:
        """J^T diag(weights) J (N, N): the q-q part from dense window blocks (one batched matmul),
        the parameter parts from the few rows that touch parameters."""
        R = self.res
        T, n = R.T, R.n
        sw = torch.as_tensor(np.sqrt(weights))
        A = torch.cat([self.JV[:3 * n] * sw, torch.zeros(3 * n, 1, dtype=torch.float64)], dim=1)
        A = A[:, R._pad].permute(1, 0, 2)                             # (T-2, 3n, width)
        G = (A @ A.transpose(1, 2)).reshape(T - 2, 3, n, 3, n).permute(0, 1, 3, 2, 4).reshape(-1, n * n)
        store = torch.zeros(T * 5, n * n, dtype=torch.float64).index_add_(0, R._blk, G)
        Hqq = sp.csr_matrix((store.numpy().reshape(-1)[R._qq_take], R._qq_indices, R._qq_indptr),
                            shape=(R.nq, R.nq))
        if R.N == R.nq:
            return Hqq.tocsc()
        Jp = self.J[R._param_rows]
        Wp = sp.diags(weights[R._param_rows])
        Jq, Jpp = Jp[:, :R.nq], Jp[:, R.nq:]
        Hpq = (Jpp.T @ Wp @ Jq)
        Hpp = (Jpp.T @ Wp @ Jpp)
        return sp.bmat([[Hqq, Hpq.T], [Hpq, Hpp]], format="csc")
