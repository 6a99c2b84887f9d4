"""The CasADi twin of the kinematics: FK, COM, momentum and mass displacement of one frame as
``casadi.Function``s, mapped over frames with ``Function.map``.

Built from the same constant tables as the torch version (:func:`~sketchmotion.kinematics.fk.tables`:
quaternion and Euler columns, axis skew matrices, offsets, masses, COMs, inertias, second
moments) and the same quaternion-to-matrix tensor, so there is one model, not two. Velocities
are exact: CasADi's forward mode (``jtimes``) differentiates the transforms along qdot.
"""
from __future__ import annotations

import weakref

import casadi as ca
import numpy as np

from ..character.model import Character
from .fk import tables
from .rotations_torch import _QUAT_C

_cache: "weakref.WeakKeyDictionary[Character, dict]" = weakref.WeakKeyDictionary()


def _dm(a) -> ca.DM:
    return ca.DM(np.asarray(a, dtype=np.float64))


def _world(ch: Character, q: ca.SX):
    """Lists of world rotations (3x3) and positions (3x1) of every body for one pose q (n x 1)."""
    tb = tables(ch)
    C = np.asarray(_QUAT_C)
    rows = [ca.SX.eye(3)]
    for cols in tb.quat_cols.numpy():
        u = q[cols.tolist()]
        u = u / ca.norm_2(u)
        P = ca.reshape(u @ u.T, 1, 16)              # row-major flatten of u u^T (it is symmetric)
        rows.append(ca.reshape(P @ _dm(C), 3, 3).T)
    K, K2 = tb.euler_K.numpy(), tb.euler_K2.numpy()
    for k, col in enumerate(tb.euler_cols.numpy()):
        th = q[int(col)]
        rows.append(ca.SX.eye(3) + ca.sin(th) * _dm(K[k]) + (1 - ca.cos(th)) * _dm(K2[k]))
    local = []
    for b in range(ch.n_bodies):
        R = rows[int(tb.slots[0][b])]
        for s in tb.slots[1:]:
            R = R @ rows[int(s[b])]
        local.append(R)
    offsets = tb.offsets.numpy()
    Rw, pw = [None] * ch.n_bodies, [None] * ch.n_bodies
    for b, par in enumerate(ch.parents):
        if par < 0:
            Rw[b], pw[b] = local[b], q[0:3]
        else:
            Rw[b] = Rw[par] @ local[b]
            pw[b] = pw[par] + Rw[par] @ _dm(offsets[b])
    return Rw, pw


def _build(ch: Character) -> dict:
    tb = tables(ch)
    n = ch.n_dofs
    q, qd, qb = ca.SX.sym("q", n), ca.SX.sym("qdot", n), ca.SX.sym("qb", n)
    Rw, pw = _world(ch, q)
    m, c, I, S = (t.numpy() for t in (tb.masses, tb.coms, tb.inertias, tb.second_moments))
    M = float(m.sum())
    cb = [pw[b] + Rw[b] @ _dm(c[b]) for b in range(ch.n_bodies)]
    com = sum((m[b] * cb[b] for b in range(ch.n_bodies)), ca.SX.zeros(3)) / M
    vb = [ca.jtimes(cb[b], q, qd) for b in range(ch.n_bodies)]
    vcom = ca.jtimes(com, q, qd)
    L = ca.SX.zeros(3)
    for b in range(ch.n_bodies):
        dR = ca.jtimes(Rw[b], q, qd)
        W = dR @ Rw[b].T
        w = 0.5 * ca.vertcat(W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1])
        L += Rw[b] @ _dm(I[b]) @ Rw[b].T @ w + m[b] * ca.cross(cb[b] - com, vb[b] - vcom)
    Rb, pb = _world(ch, qb)
    D = ca.SX(0)
    for b in range(ch.n_bodies):
        A = Rw[b] - Rb[b]
        d = pw[b] - pb[b]
        D += ca.trace(A @ _dm(S[b]) @ A.T) + 2 * d.T @ A @ _dm(m[b] * c[b]) + m[b] * d.T @ d
    R_all = ca.horzcat(*[ca.reshape(R, 9, 1) for R in Rw])     # column-major 3x3 per body
    p_all = ca.horzcat(*pw)
    return {
        "fk": ca.Function("fk", [q], [R_all, p_all], ["q"], ["R", "p"]),
        "com": ca.Function("com", [q], [com], ["q"], ["com"]),
        "momentum": ca.Function("momentum", [q, qd], [com, vcom, M * vcom, L], ["q", "qdot"],
                                ["com", "com_velocity", "linear", "angular"]),
        "mass_displacement": ca.Function("mass_displacement", [q, qb], [D], ["qa", "qb"], ["D"]),
    }


def casadi_functions(ch: Character) -> dict[str, ca.Function]:
    """Per-frame functions ``fk``, ``com``, ``momentum``, ``mass_displacement`` (built once per
    character)."""
    f = _cache.get(ch)
    if f is None:
        f = _cache[ch] = _build(ch)
    return f


def casadi_momentum(ch: Character, q: np.ndarray, qdot: np.ndarray) -> dict[str, np.ndarray]:
    """COM, COM velocity, linear and angular momentum (T, 3) for poses and velocities (T, n)."""
    F = casadi_functions(ch)["momentum"].map(len(q))
    out = F(np.asarray(q, float).T, np.asarray(qdot, float).T)
    return {k: np.asarray(v).T for k, v in zip(("com", "com_velocity", "linear", "angular"), out)}


def casadi_fk(ch: Character, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (T, B, 3, 3) and positions (T, B, 3)."""
    T = len(q)
    B = ch.n_bodies
    R, p = casadi_functions(ch)["fk"].map(T)(np.asarray(q, float).T)   # (9, T*B), (3, T*B)
    # columns are frame-major; each 9-vector is a column-major 3x3 matrix
    Rm = np.asarray(R).reshape(3, 3, T, B).transpose(2, 3, 1, 0)
    pm = np.asarray(p).reshape(3, T, B).transpose(1, 2, 0)
    return Rm, pm


def casadi_mass_displacement(ch: Character, qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    F = casadi_functions(ch)["mass_displacement"].map(len(qa))
    return np.asarray(F(np.asarray(qa, float).T, np.asarray(qb, float).T)).ravel()
