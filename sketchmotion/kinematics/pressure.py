"""Centre of pressure: the point of the floor through which the ground must push for a motion's
momentum to change as it does (a body standing still has it under its COM). The paper's
momentum rules (section 6) say how momentum changes, not where the floor could push from, so
a motion that meets them may need a push from beyond the feet: :func:`pressure_outside` says
how far.
"""
from __future__ import annotations

import numpy as np
import torch

from ..character.model import Character
from .fk import forward_kinematics
from .momentum import GRAVITY, center_of_mass, motion_interval_momentum


def pressure_centre(ch: Character, q, fps: float, floor: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the centre of pressure on the floor at height ``floor`` (T, 3) and the ground
    force (T, 3, N) that change the momentum from the interval before the frame to the one
    after it (:func:`~.momentum.interval_momentum`, what the spacetime problem constrains):
    F = dP/dt - M g and, with d the centre of pressure minus the COM, d x F = dL/dt (the torque
    about the COM; a twisting moment about the vertical is left out). NaN at the first and last
    frame, and the centre NaN where F_y <= 0 (nothing pushes)."""
    qt = torch.as_tensor(np.array(q, dtype=np.float64))
    with torch.no_grad():
        mom = motion_interval_momentum(ch, qt, fps)
        C = center_of_mass(ch, qt).numpy()
    P, L = mom.linear.numpy(), mom.angular.numpy()
    T = len(C)
    F, tau = np.full((T, 3), np.nan), np.full((T, 3), np.nan)
    F[1:-1] = (P[1:] - P[:-1]) * fps
    F[1:-1] -= ch.total_mass * GRAVITY
    tau[1:-1] = (L[1:] - L[:-1]) * fps
    push = np.where(F[:, 1] > 0, F[:, 1], np.nan)
    dy = floor - C[:, 1]
    cop = np.stack([C[:, 0] + (tau[:, 2] + dy * F[:, 0]) / push, np.where(np.isnan(push), np.nan, floor),
                    C[:, 2] + (dy * F[:, 2] - tau[:, 0]) / push], axis=1)
    return cop, F


def pressure_outside(ch: Character, q, fps: float, holds, floor: float = 0.0) -> np.ndarray:
    """Per frame (T,), how far (m, horizontally) the centre of pressure lies outside the box
    (x and z) of the points that support the body there: ``holds`` lists (body index, body-frame
    points (K, 3), frames) — a foot's sole held on the floor over those frames, say —, the
    points posed as q poses them. 0 inside; NaN on frames with no support or no push."""
    cop, _ = pressure_centre(ch, q, fps, floor)
    with torch.no_grad():
        fk = forward_kinematics(ch, torch.as_tensor(np.array(q, dtype=np.float64)))
    R, p = fk.R.numpy(), fk.p.numpy()
    T = len(cop)
    lo, hi = np.full((T, 2), np.inf), np.full((T, 2), -np.inf)
    for body, pts, frames in holds:
        f = np.asarray(sorted(frames), dtype=np.int64)
        f = f[(f >= 0) & (f < T)]
        x = (np.einsum("tij,kj->tki", R[f, body], np.asarray(pts, dtype=np.float64)) + p[f, body, None])[..., [0, 2]]
        lo[f] = np.minimum(lo[f], x.min(axis=1))
        hi[f] = np.maximum(hi[f], x.max(axis=1))
    c = cop[:, [0, 2]]
    with np.errstate(invalid="ignore"):
        out = np.linalg.norm(np.maximum(0.0, np.maximum(lo - c, c - hi)), axis=1)
    out[~np.isfinite(lo[:, 0]) | np.isnan(c[:, 0])] = np.nan
    return out
