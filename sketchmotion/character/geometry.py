"""Contact geometry of a body, body frame: samples of its surface, its sole, a flat patch's
three points."""
from __future__ import annotations

import numpy as np

from .model import Body, Box, Capsule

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


def sole_points(body, tol: float = 0.01) -> np.ndarray:
    """Body-frame surface samples within ``tol`` of the body's lowest point in the zero pose."""
    s = surface_samples(body)
    return s[s[:, 1] <= s[:, 1].min() + tol]


def face_points(body, point, normal, tol: float = 0.01) -> np.ndarray:
    """Body-frame surface samples within ``tol`` of the body's face that rests on a plane
    through body point ``point`` with (body-frame, outward from the surface) ``normal``: a
    palm's points when a flat hand is planted, a kneecap's when a knee is."""
    s = surface_samples(body)
    h = (s - np.asarray(point)) @ np.asarray(normal)
    return s[h <= h.min() + tol]


def contact_triangle(pts: np.ndarray) -> np.ndarray:
    """Three well-spread points of a flat contact patch: they fix it (more would be redundant)."""
    if len(pts) <= 3:
        return pts
    i = int(np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
    j = int(np.argmax(np.linalg.norm(pts - pts[i], axis=1)))
    area = np.linalg.norm(np.cross(pts - pts[i], pts[j] - pts[i]), axis=1)
    return pts[[i, j, int(np.argmax(area))]]
