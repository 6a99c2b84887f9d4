"""Detection's geometric tests: "does the set lie on the body", well-spread subsets (the bodies'
own samples: :mod:`sketchmotion.character.geometry`)."""
from __future__ import annotations

import numpy as np

from ..character.model import Body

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
