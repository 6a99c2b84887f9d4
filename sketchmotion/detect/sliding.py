"""Sliding constraints (paper, section 4.2): a body point confined to a world line or plane.

Equation 6 minimizes the distance of the point's trajectory ``x_i = W_i p`` to a line (or plane)
over the point p and the line. We solve it over a set of candidate body points (the geometry's
surface samples and sites): for each, the best line/plane through its trajectory over a run is the
principal-axis fit of the positions (scatter accumulated frame by frame), and a run grows while
the RMS and the newest distance stay under ``e`` and the point keeps to the fit. Frames already
held by a more restrictive constraint on the same body are excluded, so detection goes in order
of decreasing restriction: positional points/lines/planes, then sliding lines, then sliding planes.
Sliding happens on support surfaces: only lines within 20 degrees of horizontal and planes facing
up (within 20 degrees) are accepted; a ballistic arc also lies in a (vertical) plane, and a foot
dropping straight down moves on a (vertical) line. And a sliding point glides
(:func:`gliding`): its speed changes no faster than friction could change it.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

_UP = np.array([0.0, 1.0, 0.0])
_MAX_TILT_COS = np.cos(np.radians(20.0))
_MAX_SLOPE_SIN = np.sin(np.radians(20.0))


@dataclass
class SlideRun:
    candidate: int
    first: int
    last: int
    point: np.ndarray     # world point on the line/plane (the trajectory's mean)
    axis: np.ndarray      # line direction or plane normal
    residual: float
    travel: float


def sliding_runs(x: np.ndarray, blocked: np.ndarray, n_min: int, e: float, shape: str) -> list[SlideRun]:
    """x (T, P, 3): trajectories of P candidate points; blocked (T, P): frames they may not use.
    shape: 'line' or 'plane'. Returns maximal runs of at least n_min frames. Only candidates
    that are free at a frame are evaluated there (most are blocked: in the air or held)."""
    T, P = x.shape[:2]
    S1 = np.zeros((P, 3))
    S2 = np.zeros((P, 3, 3))
    cnt = np.zeros(P, int)
    start = np.zeros(P, int)
    mean_b, axis_b = np.zeros((P, 3)), np.zeros((P, 3))
    res_b, travel_b = np.zeros(P), np.zeros(P)
    runs: list[SlideRun] = []

    def close(idx, last):
        for i in idx[(cnt[idx] >= n_min) & (travel_b[idx] > 2 * e)]:
            runs.append(SlideRun(int(i), int(start[i]), int(last), mean_b[i].copy(), axis_b[i].copy(),
                                 float(res_b[i]), float(travel_b[i])))

    def reset(idx, k, begin):
        # begin: candidates that start a new run at frame k with x[k]; the others start empty
        close(idx, k - 1)
        xk = x[k, idx]
        S1[idx] = np.where(begin[:, None], xk, 0.0)
        S2[idx] = np.where(begin[:, None, None], np.einsum("pi,pj->pij", xk, xk), 0.0)
        cnt[idx] = begin.astype(int)
        start[idx] = np.where(begin, k, k + 1)
        res_b[idx] = 0.0
        travel_b[idx] = 0.0

    for k in range(T):
        free = ~blocked[k]
        gone = np.flatnonzero(~free & (cnt > 0))
        if len(gone):
            reset(gone, k, np.zeros(len(gone), bool))
        act = np.flatnonzero(free)
        if not len(act):
            continue
        xk = x[k, act]
        S1n, S2n, cn = S1[act] + xk, S2[act] + np.einsum("pi,pj->pij", xk, xk), cnt[act] + 1
        mean = S1n / cn[:, None]
        cov = S2n / cn[:, None, None] - np.einsum("pi,pj->pij", mean, mean)
        lam, U = np.linalg.eigh(cov)
        lam = np.maximum(lam, 0.0)
        d = xk - mean
        if shape == "line":
            axis = U[:, :, 2]
            rms = np.sqrt(lam[:, 0] + lam[:, 1])
            along = np.einsum("pi,pi->p", d, axis)
            dist = np.linalg.norm(d - along[:, None] * axis, axis=1)
            facing = (np.abs(axis @ _UP) <= _MAX_SLOPE_SIN) | (cn < 3)
        else:
            axis = U[:, :, 0]
            rms = np.sqrt(lam[:, 0])
            dist = np.abs(np.einsum("pi,pi->p", d, axis))
            facing = (np.abs(axis @ _UP) >= _MAX_TILT_COS) | (cn < 3)
        ok = (rms <= e / 2) & (dist <= e) & facing
        good = act[ok]
        start[good[cnt[good] == 0]] = k          # a run begins with its first frame
        S1[good], S2[good], cnt[good] = S1n[ok], S2n[ok], cn[ok]
        mean_b[good], axis_b[good] = mean[ok], axis[ok]
        res_b[good] = np.maximum(res_b[good], dist[ok])
        travel_b[good] = np.sqrt(12 * lam[ok, 2])     # extent of uniform motion along the main axis
        bad = act[~ok]
        if len(bad):
            reset(bad, k, np.ones(len(bad), bool))
    close(np.arange(P), T - 1)
    return runs


# The fastest change of a gliding point's speed (m/s^2): friction changes it by mu g, mu below 1
# on any floor (0.01 on ice). A toe leaving the floor at a jogger's push-off speeds up along the
# floor from rest at 25-35 m/s^2 (SFU 0005 jogging, 120 fps), and without this bound its last
# 60 ms on the floor were taken for a sliding constraint that held the body up in flight.
GLIDE_MAX_ACCEL = 9.81


def gliding(runs: list[SlideRun], x: np.ndarray, fps: float, n_min: int, e: float,
            a_max: float = GLIDE_MAX_ACCEL) -> list[SlideRun]:
    """The stretches of ``runs`` (on trajectories x (T, P, 3)) where the point glides: the
    least-squares trend of its speed over n_min frames stays within ``a_max``; stretches of at
    least n_min frames that travel more than 2e are kept, with the run's line or plane."""
    out = []
    for r in runs:
        xs = x[r.first:r.last + 1, r.candidate]
        v = np.linalg.norm(np.gradient(xs, axis=0), axis=1) * fps
        ok = np.abs(_trend(v, n_min) * fps) <= a_max
        edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2] - 1):
            if b - a + 1 < n_min:
                continue
            seg = xs[a:b + 1]
            along = seg @ _main_axis(seg)
            travel = float(along.max() - along.min())
            if travel > 2 * e:
                out.append(replace(r, first=r.first + int(a), last=r.first + int(b), travel=travel))
    return out


def _main_axis(xs: np.ndarray) -> np.ndarray:
    """The direction along which the points xs (F, 3) spread most."""
    return np.linalg.svd(xs - xs.mean(axis=0), full_matrices=False)[2][0]


def _trend(v: np.ndarray, w: int) -> np.ndarray:
    """Per sample, the least-squares slope (per sample) of v over the centred window of w samples
    (the nearest full window at the ends; the whole series when shorter)."""
    if len(v) < max(w, 2):
        t = np.arange(len(v)) - 0.5 * (len(v) - 1)
        return np.full(len(v), (t @ v) / max(t @ t, 1e-300))
    t = np.arange(w) - 0.5 * (w - 1)
    slope = np.convolve(v, (t / (t @ t))[::-1], mode="valid")          # windows v[i:i + w]
    a = (w - 1) // 2
    return np.concatenate([np.full(a, slope[0]), slope, np.full(len(v) - len(slope) - a, slope[-1])])


def choose_per_body(runs: list[SlideRun], owner: np.ndarray) -> list[SlideRun]:
    """For each body keep the longest, then best-fitting, runs that do not overlap in time."""
    chosen: list[SlideRun] = []
    taken: dict[int, list[tuple[int, int]]] = {}
    for r in sorted(runs, key=lambda r: (-(r.last - r.first), r.residual)):
        b = int(owner[r.candidate])
        if all(r.last < a or r.first > z for a, z in taken.get(b, [])):
            taken.setdefault(b, []).append((r.first, r.last))
            chosen.append(r)
    return sorted(chosen, key=lambda r: (r.first, int(owner[r.candidate])))
