"""The solver's step space: quaternion joints move by rotation vectors (3 numbers instead of 4,
unit length kept exactly), every other variable by addition."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..problem import Problem
from ..kinematics import tables
from ..rotations_numpy import quat_multiply


class StepSpace:
    """Step coordinates of z: per frame the ``lin`` coordinates of q (moved by addition), then 3
    per quaternion joint (a rotation vector w, q <- q * exp(w / 2)); the parameters last.
    Frame-major, so coordinate i of the step belongs to frame i // n_t (parameters: -1)."""

    def __init__(self, problem: Problem):
        T, n = problem.q_sketch.shape
        self.T, self.n = T, n
        qc = tables(problem.character).quat_cols.numpy()                     # (J, 4)
        is_quat = np.zeros(n, bool)
        is_quat[qc.reshape(-1)] = True
        self.lin = np.flatnonzero(~is_quat)
        L, J = len(self.lin), len(qc)
        self.nt = L + 3 * J
        self.nqt = T * self.nt
        self.n_params = problem.n_params
        self.Nt = self.nqt + self.n_params
        f = np.arange(T)[:, None]
        nq = T * n
        self.keep_z = np.concatenate([(f * n + self.lin).reshape(-1), nq + np.arange(self.n_params)])
        self.keep_s = np.concatenate([(f * self.nt + np.arange(L)).reshape(-1), self.nqt + np.arange(self.n_params)])
        self.quat_z = (f[:, :, None] * n + qc[None]).reshape(-1, 4)              # (T J, 4)
        self.quat_s = (f[:, :, None] * self.nt + L + 3 * np.arange(J)[None, :, None]
                       + np.arange(3)).reshape(-1, 3)                             # (T J, 3)
        self.frame = np.concatenate([np.repeat(np.arange(T), self.nt), np.full(self.n_params, -1)])
        lo = np.concatenate([np.tile(problem.lower, T), np.full(self.n_params, -np.inf)])
        hi = np.concatenate([np.tile(problem.upper, T), np.full(self.n_params, np.inf)])
        self.z_lo, self.z_hi = lo, hi
        self.lo, self.hi = np.full(self.Nt, -np.inf), np.full(self.Nt, np.inf)
        self.lo[self.keep_s], self.hi[self.keep_s] = lo[self.keep_z], hi[self.keep_z]

    def start(self, z: np.ndarray) -> np.ndarray:
        """z clipped to the bounds, quaternions normalized."""
        z = np.clip(z, self.z_lo, self.z_hi)
        qs = z[self.quat_z]
        z[self.quat_z] = qs / np.linalg.norm(qs, axis=1, keepdims=True)
        return z

    def basis(self, z: np.ndarray) -> np.ndarray:
        """(T J, 4, 3): E(q) = d(q * (0, w / 2)) / dw for every quaternion of z."""
        w, x, y, zz = z[self.quat_z].T
        return 0.5 * np.stack([np.stack([-x, -y, -zz], 1), np.stack([w, -zz, y], 1),
                               np.stack([zz, w, -x], 1), np.stack([-y, x, w], 1)], 1)

    def P(self, z: np.ndarray) -> sp.csr_matrix:
        """The tangent map (N x N_t): identity on the ``lin`` coordinates and the parameters,
        :meth:`basis` blocks on the quaternions (for tests and dense cross-checks)."""
        E = self.basis(z)
        rows = np.concatenate([self.keep_z, np.repeat(self.quat_z, 3, axis=1).reshape(-1)])
        cols = np.concatenate([self.keep_s, np.tile(self.quat_s, (1, 4)).reshape(-1)])
        vals = np.concatenate([np.ones(len(self.keep_z)), E.reshape(-1)])
        return sp.csr_matrix((vals, (rows, cols)), shape=(len(self.z_lo), self.Nt))

    def box(self, z: np.ndarray):
        """Per step coordinate, how far it may move down / up before a bound."""
        down, up = self.lo.copy(), self.hi.copy()
        down[self.keep_s] -= z[self.keep_z]
        up[self.keep_s] -= z[self.keep_z]
        return down, up

    def retract(self, z: np.ndarray, d: np.ndarray) -> np.ndarray:
        """z moved by the step d (clipped to the bounds, quaternions kept unit)."""
        out = z.copy()
        out[self.keep_z] = np.clip(z[self.keep_z] + d[self.keep_s], self.z_lo[self.keep_z], self.z_hi[self.keep_z])
        v = d[self.quat_s]
        ang = np.linalg.norm(v, axis=1)
        half = 0.5 * ang
        sinc = np.where(ang > 1e-12, np.sin(half) / np.where(ang > 1e-12, ang, 1.0), 0.5)
        e = np.concatenate([np.cos(half)[:, None], sinc[:, None] * v], axis=1)      # exp(v / 2)
        prod = quat_multiply(z[self.quat_z], e)
        out[self.quat_z] = prod / np.linalg.norm(prod, axis=1, keepdims=True)
        return out
