"""Linear solves with the damped Gauss-Newton matrix: banded Cholesky plus a Schur complement.

In frame-major order the matrix is block-banded (a row anchored at frame t couples frames
t-1..t+1, so the Gauss-Newton matrix couples frames t-2..t+2) except for the few stage
parameters, which couple to whole stages. Ordering the step coordinates by frame, with the
parameters last, gives

    [A  B] [x]   [a]
    [B' C] [y] = [b],   A banded (bandwidth ~ 3 frames of DOFs), C small and dense,

solved by a banded Cholesky of A (LAPACK pbtrf, O(N u^2)) and the Schur complement
S = C - B' A^-1 B. The band storage is built once per Gauss-Newton matrix; each solve adds the
Levenberg-Marquardt damping to its diagonal and decouples the coordinates held at a bound
(identity rows), so neither changes the structure. On the broad jump's systems (3,117 unknowns,
bandwidth 128, 57 parameters) a solve takes about 23 ms against 85-95 ms for SuperLU with COLAMD;
falls back on SuperLU when the matrix is not numerically positive definite.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits


class BandedSystem:
    """The symmetric matrix H (N x N, sparse) with ``frame[i]`` the frame of coordinate i (-1 for
    parameters), prepared for :meth:`solve`."""

    def __init__(self, H: sp.spmatrix, frame: np.ndarray):
        frame = np.asarray(frame, dtype=np.int64)
        is_p = frame < 0
        self.H = H
        self.order = np.argsort(np.where(is_p, frame.max(initial=0) + 1, frame), kind="stable")
        rank = np.empty_like(self.order)
        rank[self.order] = np.arange(len(self.order))
        self.nq = nq = int((~is_p).sum())
        coo = H.tocoo()
        r, c, v = rank[coo.row], rank[coo.col], coo.data
        up = (c >= r) & (c < nq)
        self.u = u = int((c[up] - r[up]).max(initial=0))
        self.ab = np.zeros((u + 1, nq))
        self.ab[u + r[up] - c[up], c[up]] = v[up]             # LAPACK upper band storage
        p = len(frame) - nq
        self.C = np.zeros((p, p))
        inb = (r < nq) & (c >= nq)
        # B stays sparse: a stage's parameters couple to that stage's frames only, and the
        # Schur product B' (A^-1 B) is then linear in the motion's length instead of quadratic
        self.Bq, self.Bp, self.Bv = r[inb], c[inb] - nq, v[inb]
        inc = (r >= nq) & (c >= nq)
        self.C[r[inc] - nq, c[inc] - nq] = v[inc]

    def solve(self, rhs: np.ndarray, damping: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """x with (H + diag(damping)) x = rhs on the free coordinates and x = 0 on the ``fixed`` ones."""
        o, nq, u = self.order, self.nq, self.u
        d, b, fx = damping[o], np.where(fixed, 0.0, rhs)[o], fixed[o]
        ab, C = self.ab.copy(), self.C.copy()
        ab[u] += d[:nq]
        C[np.diag_indices_from(C)] += d[nq:]
        fq, fp = np.flatnonzero(fx[:nq]), np.flatnonzero(fx[nq:])
        if len(fq):                                           # identity rows/columns
            ab[:, fq] = 0.0
            k = np.arange(u + 1)
            cols = fq[:, None] + k[None]
            ok = cols < nq
            ab[(u - k)[None].repeat(len(fq), 0)[ok], cols[ok]] = 0.0
            ab[u, fq] = 1.0
        if len(fp):
            C[fp] = 0.0
            C[:, fp] = 0.0
            C[fp, fp] = 1.0
        live = ~(fx[:nq][self.Bq] | fx[nq:][self.Bp])          # entries off the held rows/columns
        B = sp.csc_matrix((self.Bv[live], (self.Bq[live], self.Bp[live])), shape=(nq, len(C)))
        try:
            # one BLAS thread: these factorizations are small, and OpenBLAS's threads otherwise
            # fight torch's OpenMP workers for the cores (2.4x slower measured on 2 cores)
            with threadpool_limits(1, user_api="blas"):
                x = _banded_schur(ab, B, C, b)
        except np.linalg.LinAlgError:
            free = ~fixed
            A = (self.H[free][:, free] + sp.diags(damping[free])).tocsc()
            out = np.zeros(len(rhs))
            out[free] = spla.splu(A, permc_spec="COLAMD").solve(rhs[free])
            return out
        out = np.empty_like(x)
        out[o] = x
        return out


def _banded_schur(ab: np.ndarray, B: sp.csc_matrix, C: np.ndarray, b: np.ndarray) -> np.ndarray:
    nq = ab.shape[1]
    cb = sla.cholesky_banded(ab, lower=False, check_finite=False)
    if not C.size:
        return sla.cho_solve_banded((cb, False), b, check_finite=False)
    X = sla.cho_solve_banded((cb, False), np.column_stack([B.toarray(), b[:nq]]), check_finite=False)
    AiB, Aib = X[:, :-1], X[:, -1]
    y = sla.solve(C - B.T @ AiB, b[nq:] - B.T @ Aib, assume_a="pos", check_finite=False)
    return np.concatenate([Aib - AiB @ y, y])
