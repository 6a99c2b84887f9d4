"""The residuals linearized at one point: values, the step-space Jacobian (coupled rows
compressed to one column per colour, separable rows as per-frame feature derivatives) and the
products a Gauss-Newton step needs (J^T v, J d, J^T W J on a fixed pattern)."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch

from .pattern import FRAME_CHUNK, WINDOW


class Linearization:
    """For the :class:`~.residuals.Residuals` ``res``: residual values and the step-space Jacobian at one point, with the products a
    Gauss-Newton step needs: the coupled rows compressed (one column per colour), the separable
    terms as per-frame feature derivatives G_t (rows F_{t+1} - F_t or F_t)."""

    def __init__(self, res, values: torch.Tensor, JV: torch.Tensor, separable=()):
        self.res, self.values, self.JV = res, values, JV
        # per group of separable blocks (Residuals._groups): (kind, row table (F, K) of rows of
        # [c; g; r], m for padding; G (T, n_t, K))
        self.separable = list(separable)
        self._J = self._Jp = None
        self._gn = None         # the last Gauss-Newton matrix's (weights, curvature, blocks, pattern)

    @property
    def J(self) -> sp.csr_matrix:
        """The Jacobian (m, N_t) in step coordinates, as CSR (= dr/dz P, :meth:`StepSpace.P`)."""
        if self._J is None:
            R = self.res
            if R._full is None:
                R._full = R._csr_pattern(np.arange(R.mc))
            row, colour, indices, indptr = R._full
            Jc = sp.csr_matrix((self.JV.numpy()[colour, row], indices, indptr), shape=(R.mc, R.space.Nt)).tocoo()
            parts = [(R._c_rows[Jc.row], Jc.col, Jc.data)] + [self._separable_coo(kind, table.numpy(), G)
                                                             for kind, table, G in self.separable]
            rows, cols, data = (np.concatenate(x) for x in zip(*parts))
            self._J = sp.csr_matrix((data, (rows, cols)), shape=(R.m, R.space.Nt))
        return self._J

    def _separable_coo(self, kind: str, table: np.ndarray, G: torch.Tensor):
        """(rows, columns, values) of a group's entries (its padding left out)."""
        T, nt, K = G.shape
        g = G.transpose(1, 2).numpy()                                        # (T, K, nt)
        frame_cols = np.arange(T)[:, None, None] * nt + np.arange(nt)        # (T, 1, nt)
        if kind == "unary":
            cols = np.broadcast_to(frame_cols, g.shape).reshape(T * K, nt)
            data = g.reshape(T * K, nt)
        else:                                    # row (t, k): -G_t[k] on frame t, G_{t+1}[k] on t + 1
            cols = np.concatenate([np.broadcast_to(frame_cols[:-1], (T - 1, K, nt)),
                                   np.broadcast_to(frame_cols[1:], (T - 1, K, nt))], axis=2).reshape(-1, 2 * nt)
            data = np.concatenate([-g[:-1], g[1:]], axis=2).reshape(-1, 2 * nt)
        rows = np.broadcast_to(table.reshape(-1, 1), cols.shape)
        keep = rows < self.res.m
        return rows[keep], cols[keep], data[keep]

    @property
    def J_params(self) -> sp.csr_matrix:
        """The coupled rows that touch parameters (``res._param_rows``, indices of coupled rows)."""
        if self._Jp is None:
            R = self.res
            data = self.JV.numpy()[R._p_colour, R._p_row]
            self._Jp = sp.csr_matrix((data, R._p_indices, R._p_indptr), shape=(len(R._param_rows), R.space.Nt))
        return self._Jp

    def rmatvec(self, v: np.ndarray) -> np.ndarray:
        """J^T v (N_t,), or J^T V (N_t, k) for the columns of V (m, k) at the cost of about one:
        the coupled rows straight from the compressed columns (row r's colour block k belongs to
        the frame ``_frames[r, k]``; the parameter part from the parameter rows), the separable
        ones from their G."""
        R = self.res
        T, nt = R.T, R.space.nt
        v = np.asarray(v, dtype=np.float64)
        V = v.reshape(len(v), -1)
        k = V.shape[1]
        Vc = V[R._c_rows]                                                   # (mc, k)
        M = (self.JV[:WINDOW * nt, :, None] * torch.as_tensor(Vc)).reshape(WINDOW, nt, R.mc, k)
        out = torch.zeros(T, nt, k, dtype=torch.float64)
        for w in range(WINDOW):
            out.index_add_(0, R._frames_t[:, w], M[w].permute(1, 0, 2))
        V_ext = torch.as_tensor(np.concatenate([V, np.zeros((1, k))]))      # the padding rows: 0
        for kind, table, G in self.separable:
            out += torch.einsum("tnr,trk->tnk", G, _on_frames(kind, V_ext[table], -1.0))
        g = np.concatenate([out.numpy().reshape(-1, k), np.zeros((R.space.n_params, k))])
        if len(R._param_rows):
            gp = self.J_params.T @ Vc[R._param_rows]
            g[R.space.nqt:] += gp[R.space.nqt:]
        return g.reshape(-1) if v.ndim == 1 else g

    def matvec(self, d: np.ndarray) -> np.ndarray:
        """J d (m,): the rows' first-order change along the step d (N_t,), the transpose of
        :meth:`rmatvec` (coupled rows from the compressed columns, separable ones from their G)."""
        R = self.res
        T, nt, nqt = R.T, R.space.nt, R.space.nqt
        d = np.asarray(d, dtype=np.float64)
        D = torch.as_tensor(d[:nqt]).reshape(T, nt)
        JV = self.JV[:WINDOW * nt].reshape(WINDOW, nt, R.mc)
        jc = sum((JV[w].T * D[R._frames_t[:, w]]).sum(1) for w in range(WINDOW)).numpy()
        if len(R._param_rows):
            dp = np.concatenate([np.zeros(nqt), d[nqt:]])
            jc[R._param_rows] += self.J_params @ dp
        out = np.zeros(R.m + 1)                                            # (the padding row: m)
        out[R._c_rows] = jc
        for kind, table, G in self.separable:
            v = torch.einsum("tnk,tn->tk", G, D)
            if kind == "pair":
                v = v[1:] - v[:-1]
            out[table.numpy().reshape(-1)] = v.numpy().reshape(-1)
        return out[:R.m]

    def _add_separable(self, blocks: torch.Tensor, weights: np.ndarray) -> None:
        """Adds the separable terms' frame blocks, weighted by ``weights`` (rows of [c; g; r]),
        into ``blocks`` (T, 2 WINDOW - 1, n_t, n_t): G_t^T W G_t on the diagonal and, for pair
        terms, -G_t^T W G_{t+1} beside it."""
        T, c = self.res.T, WINDOW - 1                                  # c: the diagonal blocks
        w_ext = np.append(weights, 0.0)                               # the padding rows: 0
        for kind, table, F in self.separable:
            w = w_ext[table.numpy()]
            if not w.any():
                continue
            # the objectives weigh every row of a frame alike (1, or 0 in the projection): then
            # the weights scale the products instead of the (T, n_t, K) factors (2 of 8 ms)
            uniform = bool((w == w[:, :1]).all())
            w = torch.as_tensor(w[:, :1] if uniform else w)
            wd = _on_frames(kind, w, 1.0)                             # (T, K or 1) weights of G_t^T G_t
            for a in range(0, T, FRAME_CHUNK):                        # in chunks of frames (cache)
                b = min(a + FRAME_CHUNK, T)
                if uniform:
                    blocks[a:b, c] += (F[a:b] @ F[a:b].transpose(1, 2)) * wd[a:b, :, None]
                else:
                    blocks[a:b, c] += (F[a:b] * wd[a:b, None, :]) @ F[a:b].transpose(1, 2)
                if kind == "pair":                                    # rows frame t, columns t + 1
                    e = min(b, T - 1)
                    if uniform:
                        U = (F[a:e] @ F[a + 1:e + 1].transpose(1, 2)) * (-w[a:e, :, None])
                    else:
                        U = (F[a:e] * (-w[a:e, None, :])) @ F[a + 1:e + 1].transpose(1, 2)
                    blocks[a:e, c + 1] += U
                    blocks[a + 1:e + 1, c - 1] += U.transpose(1, 2)

    def gauss_newton(self, weights: np.ndarray, curvature: torch.Tensor | None = None) -> sp.csc_matrix:
        """J^T diag(weights) J (N_t, N_t) on the fixed pattern of :meth:`Residuals._h_pattern`:
        the coupled q-q part from dense window blocks (batched products, in chunks) plus the separable
        terms' frame blocks (G_t^T W G_t and, for pair terms, -G_t^T W G_{t+1}), the parameter
        parts from outer products of the few rows that touch parameters; plus ``curvature``
        (T, n_t, n_t) on the frames' diagonal blocks (:meth:`Residuals.curvature`). Where the
        weights differ from the previous call's on separable rows only (the solver's model with a
        few more inequality rows active), the previous matrix is updated by those rows' blocks."""
        R = self.res
        T, n = R.T, R.space.nt
        weights = np.asarray(weights, dtype=np.float64)
        if self._gn is not None:
            updated = self._gauss_newton_update(weights, curvature)
            if updated is not None:
                return updated
        wc = weights[R._c_rows]
        sw = torch.as_tensor(np.sqrt(wc))
        # rows (mc + 1, 3n), then each window's rows gathered as contiguous rows (gathering
        # columns of the (3n, mc) layout instead was the slowest part of the assembly)
        A = torch.cat([self.JV[:WINDOW * n].T * sw[:, None], torch.zeros(1, WINDOW * n, dtype=torch.float64)])
        # the q-q blocks, then the parameter-q and parameter blocks, in one flat buffer: the
        # pattern's ``take`` gathers from it directly
        npairs, nblocks, pmax = R._h_sizes if R.space.n_params else (0, 0, 0)
        sizes = [T * (2 * WINDOW - 1) * n * n, npairs * pmax * n, nblocks * pmax * pmax]
        flat = torch.zeros(sum(sizes), dtype=torch.float64)
        store = flat[:sizes[0]].view(T * (2 * WINDOW - 1), n * n)
        # slots (windows) in chunks, so that the products stay in cache (16x: 0.41 s a call at once)
        for s0 in range(0, len(R._pad), FRAME_CHUNK):
            Ac = A[R._pad[s0:s0 + FRAME_CHUNK]]                      # (slots, width, 3n)
            G = (Ac.transpose(1, 2) @ Ac).reshape(-1, WINDOW, n, WINDOW, n).permute(0, 1, 3, 2, 4).reshape(-1, n * n)
            store.index_add_(0, R._blk[WINDOW ** 2 * s0:WINDOW ** 2 * (s0 + FRAME_CHUNK)], G)
        blocks = store.view(T, 2 * WINDOW - 1, n, n)                  # (frame, frame offset + W - 1)
        c = WINDOW - 1                                                # the diagonal blocks
        self._add_separable(blocks, weights)
        if curvature is not None:
            blocks[:, c] += curvature
        if R.space.n_params:
            P = torch.as_tensor(R._param_rows)
            Jp = self.JV[WINDOW * n:WINDOW * n + pmax, P].T                # (|P|, pmax)
            WJp = Jp * torch.as_tensor(wc[R._param_rows])[:, None]
            flat[sizes[0] + sizes[1]:].view(nblocks, pmax, pmax).index_add_(
                0, R._pp_block, WJp[:, :, None] * Jp[:, None, :])
            Q = torch.as_tensor(R._pq_rows)
            Jq = self.JV[:WINDOW * n, P[Q]].T.reshape(-1, WINDOW, n)       # (|Q|, frame k, n)
            flat[sizes[0]:sizes[0] + sizes[1]].view(npairs, pmax, n).index_add_(
                0, R._pq_pair, (WJp[Q][:, None, :, None] * Jq[:, :, None, :]).reshape(-1, pmax, n))
            # which (parameter, frame) rows of H can be nonzero, from the unweighted products:
            # a parameter enters its rows linearly with constant coefficients (the curves are
            # linear in their knots), so Jp's pattern is fixed, and a row either depends on a
            # window frame or not; grown (a new analysis) should a later point show more
            coupled = torch.zeros(npairs, pmax, dtype=torch.float64).index_add_(
                0, R._pq_pair, (Jp[Q].abs()[:, None, :] * (Jq.abs().sum(-1) > 0)[:, :, None]).reshape(-1, pmax))
            live = coupled.numpy() > 0
            if R._pq_live is not None:
                live |= R._pq_live
            indices, indptr, take = R._h_pattern(live)
        else:
            indices, indptr, take = R._h_pattern(np.zeros((0, 0), bool))
        self._gn = (weights.copy(), curvature, flat, (indices, indptr, take))
        data = flat.numpy()[take]
        return sp.csc_matrix((data, indices, indptr), shape=(R.space.Nt, R.space.Nt))

    def _gauss_newton_update(self, weights: np.ndarray, curvature) -> sp.csc_matrix | None:
        """The previous :meth:`gauss_newton` matrix with the weights of separable rows changed to
        ``weights`` (and ``curvature`` for the previous one), or None when coupled rows changed
        (whose products are not kept)."""
        R = self.res
        w0, curv0, flat0, (indices, indptr, take) = self._gn
        dw = weights - w0
        if dw[R._c_rows].any():
            return None
        T, n = R.T, R.space.nt
        flat = flat0.clone()
        blocks = flat[:T * (2 * WINDOW - 1) * n * n].view(T, 2 * WINDOW - 1, n, n)
        self._add_separable(blocks, dw)
        for k, sign in ((curvature, 1.0), (curv0, -1.0)):
            if k is not None:
                blocks[:, WINDOW - 1] += sign * k
        self._gn = (weights.copy(), curvature, flat, (indices, indptr, take))
        return sp.csc_matrix((flat.numpy()[take], indices, indptr), shape=(R.space.Nt, R.space.Nt))


def _on_frames(kind: str, u: torch.Tensor, sign: float) -> torch.Tensor:
    """Per-row values u (F, K, ...) of a separable group gathered onto the frames (T, K, ...): a
    pair row (t, t+1) goes to frame t + 1 and, times ``sign``, to frame t (-1 for J^T v, +1 for
    the weights of the diagonal blocks); a unary row stays on its frame."""
    if kind == "unary":
        return u
    out = u.new_zeros(u.shape[0] + 1, *u.shape[1:])
    out[1:] += u
    out[:-1] += sign * u
    return out
