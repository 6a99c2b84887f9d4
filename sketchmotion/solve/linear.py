"""Linear solves with the damped Gauss-Newton matrix: banded Cholesky plus a Schur complement.

In frame-major order the matrix is block-banded (a row anchored at frame t couples frames
t and t+1, so the Gauss-Newton matrix couples frames t-1..t+1) except for the few stage
parameters, which couple to whole stages. Ordering the step coordinates by frame, with the
parameters last, gives

    [A  B] [x]   [a]
    [B' C] [y] = [b],   A banded (bandwidth ~ 2 frames of DOFs), C small and dense,

solved by a banded Cholesky of A (LAPACK pbtrf, O(N u^2)) and the Schur complement
S = C - B' A^-1 B. The band storage is built once per Gauss-Newton matrix; each solve adds the
Levenberg-Marquardt damping to its diagonal and decouples the coordinates held at a bound
(identity rows), so neither changes the structure. On the broad jump's systems (2,637 step
unknowns, band width 85, 57 parameters) a factorization takes about 5.5 ms (23 ms with the
band of three-frame windows, 128, and the Schur complement as two passes) against 85-95 ms
for SuperLU with COLAMD; falls back on SuperLU when the matrix is not numerically positive
definite.

The Schur complement costs p triangular solves (:class:`_BandedSchur`), so with many stages
(p grows with the motion's length) it grows quadratically: on 16 jumps in a row (25,707
unknowns, 552 parameters) 1.6 s of a factorization's 1.7 s were those solves (two passes each
then). When the parameters outnumber the band's width by half (p > 1.5 u, :data:`LDL_FROM`) the
system goes instead to a sparse LDL^T factorization (qdldl, AMD ordering), whose symbolic
analysis a :class:`SparseLDL` keeps across the factorizations of one solve: 0.36 s there,
linear in the length; on the broad jump (p = 57 < u = 85) the band stays (5.3 ms against 43 ms). The solver's Gauss-Newton matrices all
have one pattern (zeros stored), so what depends on the pattern only (ordering, band width,
where each stored entry goes, the LDL's upper triangle) is worked out once per solve
(:class:`_Structure`, kept by the ``SparseLDL``).
"""
from __future__ import annotations

import contextlib

import numpy as np
import qdldl
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import ThreadpoolController

# one controller: threadpool_limits() inspects the loaded libraries on every call (0.5 ms)
_THREADS = ThreadpoolController()


_HELD = 0          # how many single_blas_thread contexts are open


@contextlib.contextmanager
def single_blas_thread():
    """A context in which numpy's and scipy's BLAS run one thread. The solver's small dense and
    banded products take turns with torch's OpenMP-parallel ops every few milliseconds, and
    two thread pools on the same cores then fight: on 2 cores the broad jump took 9.0-9.6 s with
    both pools at two threads, 5.2-6.2 s with BLAS at one (torch keeping its two). Inside an
    open one (the whole solve holds one) a nested context costs nothing: setting and restoring
    the limit took 0.12 ms, 29 ms over the 236 a broad jump opens."""
    global _HELD
    if _HELD:
        yield
        return
    with _THREADS.limit(limits=1, user_api="blas"):
        _HELD += 1
        try:
            yield
        finally:
            _HELD -= 1


# Parameters per band width above which the sparse LDL beats the band and its Schur complement
# (p banded solves). Measured factorizations (ms, band / LDL) at band width 85: 2 jumps, p = 90:
# 13.5 / 22.4; 3 jumps, p = 123: 21.3 / 27.9; 4 jumps, p = 156: 38.0 / 29.2.
LDL_FROM = 1.5


class BandedSystem:
    """The symmetric matrix H (N x N, sparse) with ``frame[i]`` the frame of coordinate i (-1 for
    parameters), prepared for :meth:`solve`. With ``ldl`` (the solve's :class:`SparseLDL`) a
    matrix with more parameters than band width is factorized by it instead."""

    def __init__(self, H: sp.spmatrix, frame: np.ndarray, ldl: "SparseLDL | None" = None):
        H = H.tocsc()                                # (a CSC matrix itself, its indices sorted)
        H.sort_indices()
        st = ldl.structure(H, frame) if ldl is not None else _Structure(H, frame)
        self.H, self.order, self.nq, self.u = H, st.order, st.nq, st.u
        p = len(st.rank) - st.nq
        self.ldl = ldl if ldl is not None and p > LDL_FROM * st.u else None
        if self.ldl is not None:                                  # no band storage needed
            self.pattern = st.upper()
            return
        u, v = self.u, H.data
        self.ab = np.zeros((u + 1, self.nq))
        self.ab[st.band_at] = v[st.band]                          # LAPACK upper band storage
        self.C = np.zeros((p, p))
        # B stays sparse: a stage's parameters couple to that stage's frames only, so the
        # product B' (A^-1 B) costs what the nonzeros of B do (the p banded solves remain)
        self.Bq, self.Bp, self.Bv, self.B_first = st.Bq, st.Bp, v[st.B], st.B_first
        self.C[st.C_at] = v[st.C]

    def solve(self, rhs: np.ndarray, damping: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """x with (H + diag(damping)) x = rhs on the free coordinates and x = 0 on the ``fixed`` ones."""
        return self.factor(damping, fixed).solve(rhs)

    def factor(self, damping: np.ndarray, fixed: np.ndarray) -> "Factor":
        """The factorization of H + diag(damping) with the ``fixed`` coordinates decoupled, for
        several right-hand sides."""
        fixed = np.array(fixed, dtype=bool)          # the factorization's own copy
        if self.ldl is not None:
            return self.ldl.factor(self.pattern, self.H, damping, fixed)
        o, nq, u = self.order, self.nq, self.u
        d, fx = damping[o], fixed[o]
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
        B = np.zeros((nq, len(C)))                             # dense: the solves take it so
        B[self.Bq[live], self.Bp[live]] = self.Bv[live]
        try:
            # one BLAS thread: these factorizations are small, and OpenBLAS's threads otherwise
            # fight torch's OpenMP workers for the cores (2.4x slower measured on 2 cores)
            with single_blas_thread():
                return _BandedSchur(o, fixed, ab, B, C, self.B_first)
        except np.linalg.LinAlgError:
            free = ~fixed
            A = (self.H[free][:, free] + sp.diags(damping[free])).tocsc()
            return _SparseLU(fixed, spla.splu(A, permc_spec="COLAMD"))


class Factor:
    """A factorized system: :meth:`solve` gives x with x = 0 on the fixed coordinates."""

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def solve_many(self, rhs: np.ndarray) -> np.ndarray:
        """:meth:`solve` for the columns of rhs (N, k)."""
        return np.stack([self.solve(r) for r in rhs.T], axis=1) if rhs.shape[1] else np.zeros(rhs.shape)


class Held(Factor):
    """A factorization ``base`` with the further coordinates ``extra`` held at 0 as well, without
    factorizing again: x = M^-1 (b + E lam), E the unit columns of ``extra``, lam chosen so that
    x vanishes there (the capacitance matrix E' M^-1 E, k x k). Costs k solves with M: the
    solver's active set fixes a few more coordinates at a time (median 6 of 3,117 on the broad
    jump), where a new factorization cost 25 solves."""

    def __init__(self, base: Factor, extra=(), Z=None):
        self.base = base
        self.extra = np.asarray(extra, dtype=np.int64)
        self.Z = np.zeros((0, 0)) if Z is None else Z               # M^-1 E (N, k)
        self._S = None

    def extend(self, new: np.ndarray) -> "Held":
        """This factor with the coordinates ``new`` held too."""
        E = np.zeros((len(self.base.fixed), len(new)))
        E[new, np.arange(len(new))] = 1.0
        Zn = self.base.solve_many(E)
        Z = np.concatenate([self.Z, Zn], axis=1) if self.Z.size else Zn
        return Held(self.base, np.concatenate([self.extra, new]), Z)

    @property
    def fixed(self):
        out = self.base.fixed.copy()
        out[self.extra] = True
        return out

    def solve(self, rhs):
        x = self.base.solve(rhs)
        if len(self.extra):
            if self._S is None:
                self._S = sla.lu_factor(self.Z[self.extra])
            x = x - self.Z @ sla.lu_solve(self._S, x[self.extra])
            x[self.extra] = 0.0
        return x


class _BandedSchur(Factor):
    """Banded Cholesky A = U'U and the Cholesky of the Schur complement S = C - W'W, W = U'^-1 B.

    W takes one triangular pass where A^-1 B takes two, and a column of B that is zero above
    row r (a stage's parameters couple to its frames only) has W zero there too, so each group
    of columns is solved from its first row on: on the broad jump 3 ms against 8-9 ms for
    A^-1 B, of a factorization's 13 ms. A solve is then x = U^-1 (U'^-1 a - W y) with
    S y = b - W' U'^-1 a: two triangular passes, as before."""

    def __init__(self, order, fixed, ab, B, C, first):
        self.order, self.fixed = order, fixed
        self.cb = sla.cholesky_banded(ab, overwrite_ab=True, lower=False, check_finite=False)   # ab: the factor's own copy
        self.nq = ab.shape[1]
        if C.size:
            self.W = _forward_columns(self.cb, B, first)
            self.cs = sla.cho_factor(C - self.W.T @ self.W, check_finite=False)

    def solve(self, rhs):            # rhs (N,) or (N, k)
        with single_blas_thread():
            b = np.where(self.fixed if rhs.ndim == 1 else self.fixed[:, None], 0.0, rhs)[self.order]
            b = b.reshape(len(b), -1)
            nq = self.nq
            w = _tbtrs(self.cb, b[:nq], "T")
            if nq == len(b):
                x = _tbtrs(self.cb, w, "N")
            else:
                y = sla.cho_solve(self.cs, b[nq:] - self.W.T @ w, check_finite=False)
                x = np.concatenate([_tbtrs(self.cb, w - self.W @ y, "N"), y])
        out = np.empty_like(x)
        out[self.order] = x
        return out[:, 0] if rhs.ndim == 1 else out

    solve_many = solve


def _tbtrs(cb: np.ndarray, b: np.ndarray, trans: str) -> np.ndarray:
    """U'^-1 b (trans 'T') or U^-1 b ('N') for the upper band factor cb (LAPACK dtbtrs)."""
    x, info = sla.lapack.dtbtrs(cb, b, uplo="U", trans=trans)
    if info != 0:
        raise np.linalg.LinAlgError(f"dtbtrs: info {info}")
    return x


def _forward_columns(cb: np.ndarray, B: np.ndarray, first: np.ndarray) -> np.ndarray:
    """W = U'^-1 B (nq, p) for the upper band factor cb, each group of B's columns solved from
    its ``first`` structurally nonzero row on (rows above it stay zero): the trailing block of
    U is the factor's own band from that column on. Columns whose first rows lie within a band
    width of each other share one solve."""
    nq, p = B.shape
    u = cb.shape[0] - 1
    W = np.zeros((nq, p))
    order = np.argsort(first, kind="stable")
    k = 0
    while k < p and first[order[k]] < nq:
        r0 = first[order[k]]
        m = k
        while m < p and first[order[m]] < min(r0 + u, nq):
            m += 1
        cols = order[k:m]
        W[r0:, cols] = _tbtrs(cb[:, r0:], B[r0:, cols], "T")
        k = m
    return W


class _SparseLU(Factor):
    """SuperLU on the free coordinates (when the band is not numerically positive definite)."""

    def __init__(self, fixed, lu):
        self.fixed, self.lu = fixed, lu

    def solve(self, rhs):
        out = np.zeros(len(rhs))
        out[~self.fixed] = self.lu.solve(rhs[~self.fixed])
        return out


class _Structure:
    """What a :class:`BandedSystem` needs of H's sparsity pattern and the coordinates' frames
    (the ordering, the band width, where each stored entry goes), computed once per pattern:
    a solve's Gauss-Newton matrices share one (:meth:`SparseLDL.structure` keeps it)."""

    def __init__(self, H: sp.csc_matrix, frame: np.ndarray):
        self.frame = frame = np.asarray(frame, dtype=np.int64)
        self.indices, self.indptr, self.N = H.indices, H.indptr, H.shape[0]
        is_p = frame < 0
        self.order = np.argsort(np.where(is_p, frame.max(initial=0) + 1, frame), kind="stable")
        self.rank = rank = np.empty_like(self.order)
        rank[self.order] = np.arange(len(self.order))
        self.nq = nq = int((~is_p).sum())
        self.rows, self.cols = H.indices, np.repeat(np.arange(H.shape[1]), np.diff(H.indptr))
        r, c = rank[self.rows], rank[self.cols]
        self.band = np.flatnonzero((c >= r) & (c < nq))
        self.u = u = int((c[self.band] - r[self.band]).max(initial=0))
        self.band_at = (u + r[self.band] - c[self.band], c[self.band])
        self.B = np.flatnonzero((r < nq) & (c >= nq))
        self.Bq, self.Bp = r[self.B], c[self.B] - nq
        self.B_first = np.full(len(rank) - nq, nq)          # per parameter, its first coupled row
        np.minimum.at(self.B_first, self.Bp, self.Bq)
        self.C = np.flatnonzero((r >= nq) & (c >= nq))
        self.C_at = (r[self.C] - nq, c[self.C] - nq)
        self._upper = None

    def same(self, H: sp.csc_matrix, frame: np.ndarray) -> bool:
        """Whether H (CSC, sorted) has this pattern and the coordinates the same frames (the
        Gauss-Newton matrices of one solve share theirs)."""
        same = lambda a, b: a is b or (a.shape == b.shape and np.array_equal(a, b))  # noqa: E731
        return same(H.indptr, self.indptr) and same(H.indices, self.indices) and same(np.asarray(frame), self.frame)

    def upper(self) -> "UpperPattern":
        if self._upper is None:
            self._upper = UpperPattern(self.rows, self.cols, self.N)
        return self._upper


class UpperPattern:
    """The upper triangle plus the diagonal of a symmetric pattern (entries at ``rows``,
    ``cols`` of H's data), as one sorted CSC, with each entry's source in H's data (-1: a
    diagonal entry H lacks) and the diagonal's positions: every factorization of
    H + diag(damping) with held coordinates then only rewrites values (assembling the CSC anew
    each time cost as much as qdldl's numeric factorization)."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray, N: int):
        keep = np.flatnonzero(rows <= cols)
        diag = np.arange(N)
        # scipy sorts and merges: the source positions (+1) ride along as the values
        A = sp.csc_matrix((np.concatenate([keep + 1.0, np.zeros(N)]),
                           (np.concatenate([rows[keep], diag]), np.concatenate([cols[keep], diag]))), shape=(N, N))
        A.sum_duplicates()
        A.sort_indices()
        self.indices, self.indptr, self.N = A.indices, A.indptr, N
        self.src = A.data.astype(np.int64) - 1
        self.rows = A.indices
        self.cols = np.repeat(np.arange(N), np.diff(A.indptr))
        self.diag = np.flatnonzero(self.rows == self.cols)
        self.key = (A.indptr.tobytes(), A.indices.tobytes())

    def matrix(self, data: np.ndarray, damping: np.ndarray, fixed: np.ndarray) -> sp.csc_matrix:
        """The upper triangle of H + diag(damping) (H's stored values ``data``), the ``fixed``
        coordinates decoupled (identity rows and columns)."""
        base = np.where(self.src >= 0, data[self.src], 0.0)
        v = np.where(fixed[self.rows] | fixed[self.cols], 0.0, base)
        v[self.diag] = np.where(fixed, 1.0, base[self.diag] + damping)
        return sp.csc_matrix((v, self.indices, self.indptr), shape=(self.N, self.N))


class SparseLDL:
    """Sparse LDL^T factorizations (qdldl) of matrices with one sparsity pattern, the symbolic
    analysis (AMD ordering, elimination tree) done once: the Gauss-Newton matrices of one solve
    share their pattern, and the held coordinates and the damping change only values. A new
    pattern starts a new analysis. Only the latest :meth:`factor` can solve."""

    def __init__(self):
        self._key = None
        self._solver = None
        self._structure = None
        self.generation = 0         # factorizations so far
        self.analyses = 0           # symbolic analyses so far

    def structure(self, H: sp.csc_matrix, frame: np.ndarray) -> _Structure:
        """H's :class:`_Structure` (H CSC, sorted), kept while the matrices come with the same pattern."""
        if self._structure is None or not self._structure.same(H, frame):
            self._structure = _Structure(H, frame)
        return self._structure

    def factor(self, pattern: UpperPattern, H: sp.csc_matrix, damping: np.ndarray, fixed: np.ndarray) -> "Factor":
        """(H + diag(damping)) with the ``fixed`` coordinates decoupled, H's upper triangle
        laid out by ``pattern``."""
        A = pattern.matrix(H.data, damping, fixed)
        self.generation += 1
        try:
            if pattern.key == self._key:
                self._solver.update(A, upper=True)
            else:
                self._solver, self._key = qdldl.Solver(A, upper=True), pattern.key
                self.analyses += 1
        except RuntimeError:                  # a zero pivot (LDL^T without pivoting): SuperLU instead
            self._key = None
            free = ~fixed
            full = (A + sp.triu(A, k=1).T).tocsc()
            return _SparseLU(fixed, spla.splu(full[free][:, free].tocsc(), permc_spec="COLAMD"))
        return _LDLFactor(self, fixed)


class _LDLFactor(Factor):
    """The current factorization of a :class:`SparseLDL` (refuses to solve once replaced)."""

    def __init__(self, ldl: SparseLDL, fixed):
        self.ldl, self.generation, self.fixed = ldl, ldl.generation, fixed

    def solve(self, rhs):
        if self.generation != self.ldl.generation:
            raise RuntimeError("this factorization was replaced by a later one of the same SparseLDL")
        return self.ldl._solver.solve(np.where(self.fixed, 0.0, rhs))
