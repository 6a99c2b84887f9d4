"""The banded Cholesky + Schur complement solve of the Gauss-Newton step (solve/linear.py)."""
import numpy as np
import scipy.sparse as sp

import pytest

from sketchmotion.solve.linear import BandedSystem, Held, SparseLDL, UpperPattern


def _gauss_newton_like(rng, T=12, n=5, p=4, staged=False):
    """J^T J + delta I for rows coupling 3 consecutive frames, some rows touching the parameters
    (with ``staged``, parameter j only on rows of the j-th of p equal runs of frames, as a stage's
    parameters do); coordinates shuffled so that they are not in frame order."""
    rows = []
    for t in range(T - 2):
        for _ in range(2 * n):
            r = np.zeros(T * n + p)
            r[t * n:(t + 3) * n] = rng.normal(size=3 * n)
            if staged:
                r[T * n + min(p - 1, t * p // (T - 2))] = rng.normal()
            elif rng.random() < 0.3:
                r[T * n:] = rng.normal(size=p)
            rows.append(r)
    J = np.array(rows)
    H = J.T @ J + 1e-3 * np.eye(T * n + p)
    frame = np.r_[np.repeat(np.arange(T), n), -np.ones(p, int)]
    shuffle = rng.permutation(T * n + p)
    return H[shuffle][:, shuffle], frame[shuffle]


def _reference(H, damping, fixed, b):
    free = ~fixed
    x = np.zeros(len(b))
    x[free] = np.linalg.solve(H[free][:, free] + np.diag(damping[free]), b[free])
    return x


def test_banded_schur_solve_equals_dense_solve():
    rng = np.random.default_rng(3)
    H, frame = _gauss_newton_like(rng)
    b = rng.normal(size=len(H))
    system = BandedSystem(sp.csc_matrix(H), frame)
    none = np.zeros(len(H), bool)
    damping = 0.1 * rng.random(len(H))
    for fixed in (none, rng.random(len(H)) < 0.2, frame < 0):       # no bounds, an active set, all parameters held
        np.testing.assert_allclose(system.solve(b, damping, fixed), _reference(H, damping, fixed, b),
                                   rtol=1e-9, atol=1e-12)
    q = frame >= 0                                                  # no parameters at all
    Hq = H[q][:, q]
    np.testing.assert_allclose(BandedSystem(sp.csc_matrix(Hq), frame[q]).solve(b[q], damping[q], none[q]),
                               np.linalg.solve(Hq + np.diag(damping[q]), b[q]), rtol=1e-9, atol=1e-12)


def test_banded_schur_with_stage_parameters_equals_dense_solve():
    """Parameters that couple to their own stage's frames only: the Schur complement's
    triangular solves start at each group's first row; one and several right-hand sides."""
    rng = np.random.default_rng(9)
    H, frame = _gauss_newton_like(rng, T=30, n=3, p=5, staged=True)
    system = BandedSystem(sp.csc_matrix(H), frame)
    assert system.ldl is None and len(system.order) - system.nq == 5     # the band path, 5 parameters
    damping = 0.1 * rng.random(len(H))
    B = rng.normal(size=(len(H), 3))
    for fixed in (np.zeros(len(H), bool), rng.random(len(H)) < 0.2):
        f = system.factor(damping, fixed)
        np.testing.assert_allclose(f.solve(B[:, 0]), _reference(H, damping, fixed, B[:, 0]), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(f.solve_many(B), np.stack([_reference(H, damping, fixed, b) for b in B.T], 1),
                                   rtol=1e-9, atol=1e-12)


def test_indefinite_matrix_falls_back_on_lu():
    rng = np.random.default_rng(4)
    H, frame = _gauss_newton_like(rng)
    H = H - (np.linalg.eigvalsh(H).max() / 2) * np.eye(len(H))     # indefinite
    b = rng.normal(size=len(H))
    fixed = np.zeros(len(H), bool)
    fixed[:3] = True
    x = BandedSystem(sp.csc_matrix(H), frame).solve(b, np.zeros(len(H)), fixed)
    np.testing.assert_allclose(x, _reference(H, np.zeros(len(H)), fixed, b), rtol=1e-7, atol=1e-9)


def test_sparse_ldl_takes_many_parameters_and_equals_dense_solve():
    """More parameters than band width: the sparse LDL^T path, its symbolic analysis reused
    while held coordinates and damping change, a stale factorization refused."""
    rng = np.random.default_rng(5)
    H, frame = _gauss_newton_like(rng, T=10, n=2, p=12)       # band width 5 < 12 parameters
    b = rng.normal(size=len(H))
    ldl = SparseLDL()
    system = BandedSystem(sp.csc_matrix(H), frame, ldl)
    assert system.ldl is ldl and system.u < 12
    none = np.zeros(len(H), bool)
    damping = 0.1 * rng.random(len(H))
    factors = []
    for fixed in (none, rng.random(len(H)) < 0.2, frame < 0):
        f = system.factor(damping, fixed)
        np.testing.assert_allclose(f.solve(b), _reference(H, damping, fixed, b), rtol=1e-9, atol=1e-12)
        factors.append(f)
    assert ldl.generation == 3 and ldl.analyses == 1
    with pytest.raises(RuntimeError, match="replaced"):
        factors[0].solve(b)
    # a new matrix on the same index arrays (as the solver's Gauss-Newton matrices come): the
    # structure and the symbolic analysis carry over, the values are the new ones
    Hc = system.H
    H3 = sp.csc_matrix((2.0 * Hc.data, Hc.indices, Hc.indptr), shape=Hc.shape)
    structure = ldl._structure
    s3 = BandedSystem(H3, frame, ldl)
    assert ldl._structure is structure and s3.H is H3
    np.testing.assert_allclose(s3.factor(damping, none).solve(b), _reference(2.0 * H, damping, none, b),
                               rtol=1e-9, atol=1e-12)
    assert ldl.analyses == 1
    # few parameters: the band and the Schur complement, even with an SparseLDL offered
    H2, frame2 = _gauss_newton_like(rng)
    assert BandedSystem(sp.csc_matrix(H2), frame2, ldl).ldl is None


def test_sparse_ldl_zero_pivot_falls_back_on_lu():
    """A nonsingular matrix whose LDL^T without pivoting meets zero pivots is solved by SuperLU;
    the next (definite) factorization starts a fresh analysis."""
    K = np.kron(np.eye(3), [[0.0, 1.0], [1.0, 0.0]])
    Kc = sp.csc_matrix(K)
    pattern = UpperPattern(Kc.indices, np.repeat(np.arange(6), np.diff(Kc.indptr)), 6)   # adds the diagonal
    b = np.random.default_rng(6).normal(size=6)
    ldl, none = SparseLDL(), np.zeros(6, bool)
    np.testing.assert_allclose(ldl.factor(pattern, Kc, np.zeros(6), none).solve(b),
                               np.linalg.solve(K, b), rtol=1e-12)
    assert ldl.analyses == 0
    f = ldl.factor(pattern, Kc, np.full(6, 3.0), none)
    np.testing.assert_allclose(f.solve(b), np.linalg.solve(K + 3.0 * np.eye(6), b), rtol=1e-12)
    assert ldl.analyses == 1


@pytest.mark.parametrize("many_params", [False, True])
def test_held_coordinates_by_capacitance_equal_a_new_factorization(many_params):
    """Holding a few more coordinates through the capacitance matrix of a factorization (band or
    sparse LDL) gives the solve of a factorization with all of them held; the base keeps the
    held set it was given even when the caller's array changes."""
    rng = np.random.default_rng(8)
    H, frame = _gauss_newton_like(rng, T=10, n=2, p=12) if many_params else _gauss_newton_like(rng)
    system = BandedSystem(sp.csc_matrix(H), frame, SparseLDL())
    assert (system.ldl is not None) == many_params
    N = len(H)
    damping = 0.1 * rng.random(N)
    fixed = np.zeros(N, bool)
    fixed[:2] = True
    base = system.factor(damping, fixed)
    new = rng.choice(np.arange(2, N), 4, replace=False)
    both = fixed.copy()
    both[new] = True
    fixed[new] = True                                  # the caller's array changes: the base keeps its set
    b0 = rng.normal(size=N)
    np.testing.assert_allclose(base.solve(b0), _reference(H, damping, np.arange(N) < 2, b0), rtol=1e-9, atol=1e-12)
    held = Held(base).extend(new[:1]).extend(new[1:])
    b = rng.normal(size=N)
    np.testing.assert_allclose(held.solve(b), _reference(H, damping, both, b), rtol=1e-9, atol=1e-12)
    assert held.fixed[new].all() and not base.fixed[new].any()
