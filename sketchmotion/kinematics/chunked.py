"""Per-frame algorithms over long motions in bounded memory: frames in chunks.

Forward kinematics keeps a rotation and an origin per body and frame, plus torch's
intermediates; over a 300,000-frame clip that is gigabytes. The functions here run the
torch kinematics :data:`CHUNK` frames at a time, with ``halo`` neighbours on each side where a
finite difference needs them, and keep only what the caller asks for.
"""
from __future__ import annotations

import numpy as np
import torch

from ..character.model import Character
from .fk import forward_kinematics
from .momentum import center_of_mass, motion_momentum

CHUNK = 4096


def frame_chunks(n: int, halo: int = 0, size: int | None = None):
    """(a, b, lo, hi) per chunk: frames [a, b) cover 0..n, [lo, hi) adds up to ``halo`` frames on
    each side (and at least 2 halo + 1 frames where the motion has them, for one-sided stencils
    at its ends); ``size`` defaults to :data:`CHUNK` (read at the call)."""
    size = size or CHUNK
    for a in range(0, n, size):
        b = min(a + size, n)
        lo, hi = max(a - halo, 0), min(b + halo, n)
        if hi - lo < 2 * halo + 1:
            lo = max(0, min(lo, n - (2 * halo + 1)))
            hi = min(n, max(hi, lo + 2 * halo + 1))
        yield a, b, lo, hi


def world_states(ch: Character, q: np.ndarray, bodies=None) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (T, B', 3, 3) and origins (T, B', 3) of ``bodies`` (indices; default all)
    in poses q (T, n), numpy float64."""
    q = np.asarray(q, dtype=np.float64)
    idx = np.arange(ch.n_bodies) if bodies is None else np.asarray(bodies, dtype=int)
    T = len(q)
    R, p = np.empty((T, len(idx), 3, 3)), np.empty((T, len(idx), 3))
    with torch.no_grad():
        for a, b, _, _ in frame_chunks(T):
            fk = forward_kinematics(ch, torch.tensor(q[a:b]))
            R[a:b], p[a:b] = fk.R[:, idx].numpy(), fk.p[:, idx].numpy()
    return R, p


def com_path(ch: Character, q: np.ndarray) -> np.ndarray:
    """The whole-body COM (T, 3) of poses q (T, n)."""
    q = np.asarray(q, dtype=np.float64)
    out = np.empty((len(q), 3))
    with torch.no_grad():
        for a, b, _, _ in frame_chunks(len(q)):
            out[a:b] = center_of_mass(ch, torch.tensor(q[a:b])).numpy()
    return out


def motion_physics(ch: Character, q: np.ndarray, fps: float) -> dict[str, np.ndarray]:
    """COM, COM velocity, linear and angular momentum (T, 3) each of poses q (T, n) at ``fps``:
    :func:`~sketchmotion.kinematics.momentum.motion_momentum` chunk by chunk, each with two
    frames of halo, so every frame has the velocity of the whole motion's finite differences."""
    q = np.asarray(q, dtype=np.float64)
    T = len(q)
    keys = ("com", "com_velocity", "linear_momentum", "angular_momentum")
    out = {k: np.empty((T, 3)) for k in keys}
    with torch.no_grad():
        for a, b, lo, hi in frame_chunks(T, halo=2):
            m = motion_momentum(ch, torch.tensor(q[lo:hi]), fps)
            for k, v in zip(keys, (m.com, m.com_velocity, m.linear, m.angular)):
                out[k][a:b] = v[a - lo:b - lo].numpy()
    return out
