"""The Jacobian's sparsity pattern and colouring, and the Gauss-Newton matrix's fixed pattern.

Every term's row anchored at frame a reads only the poses of frames a - 1 .. a + 1 and at most
one parameter block (:meth:`~sketchmotion.problem.terms.Term.layout`). So the Jacobian is
block-banded, and colouring the columns by (frame mod :data:`WINDOW`, step coordinate) plus
(index inside a parameter block) lets ``WINDOW n_t + max block size`` forward-mode products
recover it exactly, whatever the number of frames.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch

from ..problem.terms import kind_of

# Frames a coupled row may touch: a - 1 .. a + 1 around its anchor a (the interval momentum
# a..a+1; a flight's spin rows at a); the columns are coloured by frame mod WINDOW, and the
# Gauss-Newton matrix couples frames t - 2 .. t + 2.
WINDOW = 3
# frames per chunk of the Gauss-Newton products, which then stay in cache
FRAME_CHUNK = 64


def _colour_frames(w: np.ndarray) -> np.ndarray:
    """(len(w), WINDOW): in the window of frames w..w+WINDOW-1, the frame whose index mod WINDOW is k."""
    return w[:, None] + (np.arange(WINDOW)[None] - w[:, None]) % WINDOW


class SparsityPattern:
    """The pattern of the coupled rows of a :class:`~.residuals.Residuals` (a mixin: it reads the
    residuals' ``_coupled`` problem, ``space``, ``T``, ``N``, ``nq``, ``mc``)."""

    def _row_layout(self):
        """Per coupled row: anchor frame (-1: the row depends on parameters only) and parameter
        block (offset, size) or (-1, 0), in the coupled problem's [c; g; r] order (each term's
        :meth:`~sketchmotion.problem.terms.Term.layout`)."""
        pb = self._coupled
        anchors, poff, psize = [], [], []
        for t in [*pb.equalities, *pb.inequalities, *pb.objectives]:
            a, params = kind_of(t).layout(t, pb)
            anchors.append(np.asarray(a, dtype=np.int64))
            off, size = pb.params[params[0]] if params else (-1, 0)
            poff.append(np.full(len(a), off))
            psize.append(np.full(len(a), size))
        cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0, np.int64)  # noqa: E731
        a, po, ps = cat(anchors), cat(poff), cat(psize)
        if len(a) != self.mc:
            raise AssertionError(f"row layout has {len(a)} rows, the evaluator {self.mc}")
        # each parameter row reads the whole block that holds its parameters (the colours and
        # the Gauss-Newton matrix's parameter blocks are laid out per block)
        bo, bs = np.array(self._param_blocks(), np.int64).reshape(-1, 2).T
        has = ps > 0
        k = np.searchsorted(bo, po[has], side="right") - 1
        po[has], ps[has] = bo[k], bs[k]
        return a, po, ps

    def _param_blocks(self) -> list[tuple[int, int]]:
        """The parameter blocks (offset, size) as the rows read them: the problem's, with the
        blocks that one term reads together (a centre of pressure's two curves) merged into
        one; they must be neighbours."""
        pb = self.problem
        blocks = dict(pb.params.values())
        for t in [*pb.equalities, *pb.inequalities, *pb.objectives]:
            names = kind_of(t).layout(t, pb)[1]
            if len(names) < 2:
                continue
            spans = [pb.params[nm] for nm in names]
            lo = spans[0][0]
            for (o, n), (o2, _) in zip(spans, spans[1:]):
                if o2 != o + n:
                    raise AssertionError(f"{t.name}: the parameter blocks it reads must be neighbours")
            for o, _ in spans[1:]:
                blocks.pop(o, None)
            blocks[lo] = max(blocks[lo], spans[-1][0] + spans[-1][1] - lo)
        return sorted(blocks.items())

    def _build_gn_pattern(self, w):
        """Index tables for J^T W J: coupled rows grouped by window start w (padded), and the
        frame blocks each window's colour blocks land in."""
        T = self.T
        counts = np.bincount(w, minlength=T - WINDOW + 1)
        # a window with many rows (the end windows take two frames' rows each) is split into
        # several slots of a common width, so that padding to one width wastes little
        cands = np.unique(np.concatenate([counts[counts > 0], [max(1, int(counts.max()))]]))
        width = int(min(cands, key=lambda c: (c * np.ceil(counts / c).sum(), -c)))
        per = np.maximum(1, np.ceil(counts / width).astype(np.int64))        # slots per window
        first = np.concatenate([[0], np.cumsum(per)])
        order = np.argsort(w, kind="stable")
        start = np.concatenate([[0], np.cumsum(counts)])
        ww = w[order]
        pos = np.arange(self.mc) - start[ww]                                # rank within its window
        pad = np.full((int(first[-1]), width), self.mc, dtype=np.int64)    # index mc = a zero row
        pad[first[ww] + pos // width, pos % width] = order
        self._pad = torch.as_tensor(pad)
        fk = _colour_frames(np.repeat(np.arange(T - WINDOW + 1), per))     # (slots, W) frame of colour k
        blk = fk[:, :, None] * (2 * WINDOW - 1) + (fk[:, None, :] - fk[:, :, None] + WINDOW - 1)  # (f, f'-f+W-1)
        self._blk = torch.as_tensor(blk.reshape(-1))

    def _param_pairs(self):
        """The (parameter block, frame) pairs that rows couple: per parameter row its block, per
        row that depends on frames the pair of each of its window frames."""
        T = self.T
        blocks = self._param_blocks()
        self._boff = np.array([o for o, _ in blocks], np.int64)
        self._bsize = np.array([b for _, b in blocks], np.int64)
        pmax = int(self._bsize.max(initial=0))
        P = self._param_rows
        blk = np.searchsorted(self._boff, self._poff[P])                    # block of each parameter row
        self._pp_block = torch.as_tensor(blk)
        # rows that depend on frames only: a curve-shape row would otherwise couple its stage's
        # parameters to frames 0..2 (fill-in for the LDL)
        self._pq_rows = np.flatnonzero(~self._q_free[P])                   # among the parameter rows
        Q = P[self._pq_rows]
        self._pairs, pair_idx = np.unique(blk[self._pq_rows, None] * T + self._frames[Q], return_inverse=True)
        self._pq_pair = torch.as_tensor(pair_idx.reshape(-1))              # (|Q| W,) pair of (row, k)
        self._h_sizes = (len(self._pairs), len(blocks), pmax)
        self._pq_live = None                                               # (pairs, pmax): see _h_pattern
        self._h = None

    def _h_pattern(self, live: np.ndarray):
        """The Gauss-Newton matrix's pattern for the parameter-frame entries ``live`` (pairs,
        pmax): every entry of the q-q frame blocks and of the parameter blocks, zeros included,
        and the rows (parameter, frame) of ``live``, dense over the frame's coordinates. Returns
        (indices, indptr, take): CSC arrays and, per stored entry, its position in the
        concatenated block stores [q-q (T, 2 W - 1, n, n); parameter-q (pairs, pmax, n); parameter
        blocks (blocks, pmax, pmax)]. A fixed pattern lets the sparse LDL keep its symbolic
        analysis for a whole solve (scipy's products drop the zeros that a weight of 0 leaves)."""
        if self._h is not None and np.array_equal(live, self._pq_live):
            return self._h
        T, n, nqt = self.T, self.space.nt, self.space.nqt
        npairs, nblocks, pmax = self._h_sizes
        boff, bsize = self._boff, self._bsize
        rows, cols, src = [], [], []
        f, o, i, j = np.meshgrid(np.arange(T), np.arange(2 * WINDOW - 1), np.arange(n), np.arange(n), indexing="ij")
        g = f + o - (WINDOW - 1)
        keep = (g >= 0) & (g < T)
        rows.append((f * n + i)[keep])
        cols.append((g * n + j)[keep])
        src.append(np.flatnonzero(keep.reshape(-1)))
        base = T * (2 * WINDOW - 1) * n * n
        pb_, pf = self._pairs // T, self._pairs % T
        k, a, j = np.meshgrid(np.arange(npairs), np.arange(pmax), np.arange(n), indexing="ij")
        keep = live[k, a]
        prow, qcol = (nqt + boff[pb_[k]] + a)[keep], (pf[k] * n + j)[keep]
        flat = base + np.flatnonzero(keep.reshape(-1))
        rows += [prow, qcol]
        cols += [qcol, prow]
        src += [flat, flat]
        base += npairs * pmax * n
        b, a, c = np.meshgrid(np.arange(nblocks), np.arange(pmax), np.arange(pmax), indexing="ij")
        keep = (a < bsize[b]) & (c < bsize[b])
        rows.append((nqt + boff[b] + a)[keep])
        cols.append((nqt + boff[b] + c)[keep])
        src.append(base + np.flatnonzero(keep.reshape(-1)))
        # scipy sorts: the source positions (+1) ride along as the values
        S = sp.csc_matrix((np.concatenate(src) + 1.0, (np.concatenate(rows), np.concatenate(cols))),
                          shape=(self.space.Nt, self.space.Nt))
        S.sort_indices()
        self._pq_live = live.copy()
        self._h = (S.indices, S.indptr, S.data.astype(np.int64) - 1)
        return self._h

    def _build_pattern(self):
        T, n, sp_ = self.T, self.n, self.space
        nt = sp_.nt
        anchor, poff, psize = self._row_layout()
        blocks = self._param_blocks()
        pmax = max([size for _, size in blocks], default=0)
        self.n_colours = WINDOW * nt + pmax
        # seeds: unit vectors for the additive coordinates and the parameters; the quaternion
        # entries (rotation-vector directions) are filled in per point by :meth:`seeds`
        seeds = np.zeros((self.n_colours, self.N))
        f = np.arange(T)
        L = len(sp_.lin)
        for i, c in enumerate(sp_.lin):
            seeds[(f % WINDOW) * nt + i, f * n + c] = 1.0
        for off, size in blocks:
            seeds[WINDOW * nt + np.arange(size), self.nq + off + np.arange(size)] = 1.0
        self._seeds = torch.as_tensor(seeds)
        J = len(sp_.quat_z) // T
        colour = (f % WINDOW)[:, None, None, None] * nt + L + 3 * np.arange(J)[None, :, None, None] \
            + np.arange(3)[None, None, :, None]                             # (T, J, axis, 1)
        col = sp_.quat_z.reshape(T, J, 1, 4)                                 # (T, J, 1, coord)
        colour, col = np.broadcast_arrays(colour, col)                       # (T, J, 3, 4)
        self._quat_colour = torch.as_tensor(colour.reshape(-1))
        self._quat_col = torch.as_tensor(col.reshape(-1))
        # q entries: for each row, the frames w..w+W-1 of its window (ending at the anchor's next
        # frame), every step coordinate
        w = np.clip(anchor + 2 - WINDOW, 0, T - WINDOW)                     # window start of each row
        self._q_free = anchor < 0
        self._frames = frames = _colour_frames(w)                           # (m, W): frame of colour k
        self._frames_t = torch.as_tensor(frames)
        self._frame_mask = torch.as_tensor((np.arange(T)[None] % WINDOW == np.arange(WINDOW)[:, None]).astype(np.float64))
        self._poff, self._psize = poff, psize
        # the rows that touch parameters, as their own small CSR (the Gauss-Newton matrix's
        # parameter blocks and the parameter part of gradients); the full pattern only on demand
        self._param_rows = has = np.flatnonzero(psize > 0)
        self._p_row, self._p_colour, self._p_indices, self._p_indptr = self._csr_pattern(has)
        self._full = None
        self._build_gn_pattern(w)
        self._param_pairs()

    def _csr_pattern(self, rows: np.ndarray):
        """For the Jacobian rows ``rows`` (sorted): per stored entry, its row, its colour, its
        column, and the CSR row pointer (len(rows) + 1) of the submatrix."""
        nt, nqt = self.space.nt, self.space.nqt
        frames, poff, psize = self._frames[rows], self._poff[rows], self._psize[rows]
        k = np.arange(WINDOW)
        rank = np.repeat(np.arange(len(rows)), WINDOW * nt)
        cols_q = (frames[:, :, None] * nt + np.arange(nt)).reshape(-1)
        colour_q = np.tile((k[:, None] * nt + np.arange(nt)).reshape(-1), len(rows))
        has = np.flatnonzero(psize > 0)
        rank_p = np.repeat(has, psize[has])
        j = np.concatenate([np.arange(s) for s in psize[has]]) if len(has) else np.zeros(0, np.int64)
        cols_p = nqt + np.repeat(poff[has], psize[has]) + j
        rk = np.concatenate([rank, rank_p])
        cols = np.concatenate([cols_q, cols_p])
        colour = np.concatenate([colour_q, WINDOW * nt + j])
        order = np.lexsort((cols, rk))
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rk, minlength=len(rows)))])
        return rows[rk[order]], colour[order], cols[order], indptr
