"""Positional constraints (paper, section 4.1), batched over bodies.

For a run of frames starting at s, each later frame k gives ``T_k = W_k W_s^{-1}``; a world point x
is stationary when ``(R_k R_s^T - I) x = -(p_k - R_k R_s^T p_s)``. The least-squares solution over
the run (normal equations accumulated frame by frame) is a point, a line or a plane depending on
the rank of the stacked system: a direction counts as free when moving the point along it by the
body's extent moves it by less than ``e/4`` (RMS over the run and in the newest frame). A run grows
while the solution moves less than ``e``; it is closed when the point starts moving, or when the
body was entirely still for at least ``n`` frames and starts to move about a line or point (a flat
foot starting to roll), or when a line held for ``n`` frames shrinks because the newest frame keeps
none of its points still (the pivot moved), in which case the next run starts one frame back, so
that the heel-toe roll reads plane -> line -> point. Otherwise a shrinking set only sharpens the
intersection (a hand on a bar: the pivot point becomes clear after a few frames of swing).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Run:
    body: int            # index among the constrainable bodies
    first: int
    last: int
    dim: int             # dimension of the stationary set: 0 point, 1 line, 2 plane, 3 whole body
    point: np.ndarray    # world point of the set (closest to the body centre)
    axes: np.ndarray     # (3, dim) world directions spanning it
    normal: np.ndarray   # world normal (the non-free direction) when dim == 2
    residual: float      # largest displacement (m) of the point from its place at frame first


_FREE = 0.25   # a direction is free when it moves points at the body's extent by < e/4


def _solve(M, v, c, n, ctr, e, extent, A_new=None):
    lam, U = np.linalg.eigh(M)
    lam = np.maximum(lam, 0.0)
    limit = (_FREE * e / extent)[:, None]
    free = np.sqrt(lam / n[:, None]) < limit
    if A_new is not None:   # the newest frame must not move along a free direction either
        free &= np.linalg.norm(np.einsum("bij,bjk->bik", A_new, U), axis=1) < limit
    dim = free.sum(axis=1)
    rhs = np.einsum("bij,bi->bj", U, -v - np.einsum("bij,bj->bi", M, ctr))
    inv = np.where(free, 0.0, 1.0 / np.where(free, 1.0, lam))
    x = ctr + np.einsum("bij,bj->bi", U, rhs * inv)
    rms2 = (np.einsum("bi,bij,bj->b", x, M, x) + 2 * np.einsum("bi,bi->b", v, x) + c) / n
    return x, dim, U, np.sqrt(np.maximum(rms2, 0.0))


def positional_runs(R: np.ndarray, p: np.ndarray, centers: np.ndarray, extent: np.ndarray,
                    n_min: int, e: float) -> list[Run]:
    """R (T, B, 3, 3), p (T, B, 3): world transforms of B bodies; centers (B, 3) body-frame centres
    of their geometry; extent (B,) their radii (m). Runs of at least ``n_min`` frames."""
    T, B = p.shape[:2]
    ar = np.arange(B)
    eye = np.eye(3)
    ctr_w = np.einsum("tbij,bj->tbi", R, centers) + p          # geometry centres in world
    start = np.zeros(B, int)
    M = np.zeros((B, 3, 3))
    v = np.zeros((B, 3))
    c = np.zeros(B)
    cnt = np.zeros(B, int)
    state = {"x": np.zeros((B, 3)), "dim": np.full(B, 4), "U": np.tile(eye, (B, 1, 1)), "res": np.zeros(B)}
    runs: list[Run] = []

    def close(b, last):
        if cnt[b] >= 1 and last - start[b] + 1 >= n_min:
            d = int(state["dim"][b])
            U = state["U"][b]
            runs.append(Run(b, int(start[b]), int(last), d, state["x"][b].copy(), U[:, :d].copy(),
                            U[:, 2].copy(), float(state["res"][b])))

    def pair_terms(s, k, idx):
        Rr = R[k, idx] @ np.swapaxes(R[s, idx], -1, -2)
        A = Rr - eye
        bb = p[k, idx] - np.einsum("bij,bj->bi", Rr, p[s, idx])
        return A, bb

    for k in range(1, T):
        s = start
        A, bb = pair_terms(s, k, ar)
        M1 = M + np.einsum("bji,bjk->bik", A, A)
        v1 = v + np.einsum("bji,bj->bi", A, bb)
        c1 = c + np.einsum("bi,bi->b", bb, bb)
        n1 = cnt + 1
        x, dim, U, rms = _solve(M1, v1, c1, n1, ctr_w[s, ar], e, extent, A)
        new_res = np.linalg.norm(np.einsum("bij,bj->bi", A, x) + bb, axis=1)
        ok = (new_res <= e) & (rms <= e)
        # a body that was entirely still starts to roll: a new run (unless the still part is too
        # short to count); a line/plane that shrinks is a new run only when the newest frame keeps
        # none of its points still (the foot's pivot moved from the toe joint to the toe tip);
        # otherwise a smaller set just sharpens the intersection (the hand's pivot on a bar)
        shrink = ok & (cnt >= 1) & (dim < state["dim"]) & (k - start >= n_min)
        drop = shrink & (state["dim"] == 3)
        for b in np.flatnonzero(shrink & (state["dim"] < 3)):
            Ap, bp = pair_terms(np.array([k - 1]), k, np.array([b]))
            Uf = state["U"][b][:, :state["dim"][b]]
            r = Ap[0] @ state["x"][b] + bp[0]
            if Uf.shape[1]:
                t = np.linalg.lstsq(Ap[0] @ Uf, -r, rcond=None)[0]
                r = r + Ap[0] @ Uf @ t
            drop[b] = np.linalg.norm(r) > e
        keep = ok & ~drop
        for b in np.flatnonzero(~keep):
            close(b, k - 1)
        # accepted frames extend their runs
        M[keep], v[keep], c[keep], cnt[keep] = M1[keep], v1[keep], c1[keep], n1[keep]
        state["x"][keep], state["dim"][keep], state["U"][keep] = x[keep], dim[keep], U[keep]
        state["res"][keep] = np.maximum(state["res"][keep], new_res[keep])
        # a moving point ends the run: start afresh at k
        moved = np.flatnonzero(~ok)
        start[moved], M[moved], v[moved], c[moved], cnt[moved] = k, 0, 0, 0, 0
        state["dim"][moved] = 4
        state["res"][moved] = 0
        # a dimension drop: a new run from frame k-1 holding the single pair (k-1, k)
        dropped = np.flatnonzero(drop)
        if len(dropped):
            A2, b2 = pair_terms(np.full(len(dropped), k - 1), k, dropped)
            M2 = np.einsum("bji,bjk->bik", A2, A2)
            v2 = np.einsum("bji,bj->bi", A2, b2)
            c2 = np.einsum("bi,bi->b", b2, b2)
            n2 = np.ones(len(dropped), int)
            x2, d2, U2, _ = _solve(M2, v2, c2, n2, ctr_w[k - 1, dropped], e, extent[dropped], A2)
            r2 = np.linalg.norm(np.einsum("bij,bj->bi", A2, x2) + b2, axis=1)
            start[dropped], M[dropped], v[dropped], c[dropped], cnt[dropped] = k - 1, M2, v2, c2, 1
            state["x"][dropped], state["dim"][dropped], state["U"][dropped] = x2, d2, U2
            state["res"][dropped] = r2
    for b in range(B):
        close(b, T - 1)
    return runs
