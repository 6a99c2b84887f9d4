"""Body-geometry helpers for detection: surface samples, extent, "does the set lie on the body"."""
from __future__ import annotations

import numpy as np

from ..character.model import Body, Box, Capsule

_DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def surface_samples(body: Body) -> np.ndarray:
    """Body-frame points on the body's geometry (box corners and face centres, capsule ends pushed
    out along the axes), plus its sites; the body origin when it has no geometry."""
    pts = [np.asarray(p, float) for _, p in body.sites]
    for s in body.shapes:
        if isinstance(s, Capsule):
            a, b = np.asarray(s.p0), np.asarray(s.p1)
            for e in (a, b, (a + b) / 2):
                pts += list(e + s.radius * _DIRS)
        elif isinstance(s, Box):
            c, h = np.asarray(s.center), np.asarray(s.half)
            for sx in (-1, 1):
                for sy in (-1, 1):
                    for sz in (-1, 1):
                        pts.append(c + h * [sx, sy, sz])
            pts += list(c + h * _DIRS)
    if not pts:
        pts = [np.zeros(3)]
    return np.array(pts)


def center_and_extent(body: Body) -> tuple[np.ndarray, float]:
    """Centre of the body's samples and the radius (m) of the ball around it that holds them."""
    pts = surface_samples(body)
    c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    return c, max(float(np.linalg.norm(pts - c, axis=1).max()), 0.05)


def set_distance(body: Body, point: np.ndarray, axes: np.ndarray, extent: float) -> tuple[float, np.ndarray]:
    """Smallest distance (m) from the affine set ``point + span(axes)`` (body frame) to the body
    geometry, and the set's point that attains it (sampled within ``extent`` of ``point``)."""
    k = axes.shape[1] if axes.size else 0
    if k == 0:
        cand = point[None]
    else:
        t = np.linspace(-extent, extent, 41 if k == 1 else 15)
        grids = np.meshgrid(*([t] * k), indexing="ij")
        coef = np.stack([g.ravel() for g in grids], axis=1)
        cand = point + coef @ axes.T
    d = body.distance(cand) if body.shapes else np.linalg.norm(cand, axis=1)
    i = int(np.argmin(d))
    return float(max(d[i], 0.0)), cand[i]


def spread_subset(points: np.ndarray, k: int) -> np.ndarray:
    """Up to k of the points, far apart (farthest-point sampling from the first)."""
    if len(points) <= k:
        return points
    chosen = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return points[chosen]
