"""Skeleton scaling of mass points (the paper's equation 7).

A mass point C_A suggested for skeleton A, whose default pose has the mass point Cbar_A, maps to
skeleton B (default-pose mass point Cbar_B) as

    C_B = Cbar_B + (C_A - Cbar_A) * |Cbar_B| / |Cbar_A|

(all relative to the centre of support): the displacement from the default pose, rescaled by the
ratio of the default poses' sizes. Equal skeletons give the identity.
"""
from __future__ import annotations

import numpy as np


def rescale(points_a: np.ndarray, default_a: np.ndarray, default_b: np.ndarray) -> np.ndarray:
    """points_a (..., 3, 3): mass points on skeleton A; default_a, default_b (3, 3): the
    default-pose mass points of A and B (rows: lower body, upper body, arms)."""
    pa, da, db = (np.asarray(v, dtype=np.float64) for v in (points_a, default_a, default_b))
    na = np.linalg.norm(da, axis=-1, keepdims=True)
    nb = np.linalg.norm(db, axis=-1, keepdims=True)
    if np.any(na <= 0):
        raise ValueError("default-pose mass points of skeleton A must not sit at the centre of support")
    return db + (pa - da) * (nb / na)
