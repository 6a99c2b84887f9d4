"""Rotation conversions on numpy arrays (file borders: BVH, sketches, MuJoCo).

Quaternions are (w, x, y, z). Euler sequences are *intrinsic* and written in upper case,
as BVH lists its channels: "ZYX" means R = Rz(a) @ Ry(b) @ Rx(c).
The differentiable torch versions live in :mod:`sketchmotion.kinematics.rotations_torch`.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

_AXES = "XYZ"


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """q: (..., 4) (w, x, y, z), any norm -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    flat = q.reshape(-1, 4)
    return Rotation.from_quat(flat, scalar_first=True).as_matrix().reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """R: (..., 3, 3) -> (..., 4) unit quaternions with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(scalar_first=True, canonical=True)
    return q.reshape(R.shape[:-2] + (4,))


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """angles: (..., k) radians about the intrinsic axes of ``order`` (k letters) -> (..., 3, 3)."""
    angles = np.asarray(angles, dtype=np.float64)
    k = len(order)
    flat = angles.reshape(-1, k)
    if k == 0:
        return np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    return Rotation.from_euler(order.upper(), flat).as_matrix().reshape(angles.shape[:-1] + (3, 3))


def hemisphere_continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip quaternion signs along ``axis`` (time) so consecutive ones have a positive dot product.

    q and -q are the same rotation; differencing or interpolating needs one consistent sign.
    """
    q = np.moveaxis(np.array(q, dtype=np.float64), axis, 0)
    if len(q) > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
        q[1:] *= flips[..., None]
    return np.moveaxis(q, 0, axis)


def matrix_to_euler(R: np.ndarray, order: str, previous: np.ndarray | None = None) -> np.ndarray:
    """R: (T, ..., 3, 3) -> (T, ..., 3) radians for a 3-letter intrinsic ``order``, continuous in T.

    Each frame has two Euler solutions; we keep the one closest to the previous frame and
    unwrap by multiples of 2*pi, so the curves have no 360 degree jumps. ``previous`` (..., 3),
    the angles of the frame before R[0], continues a sequence converted in pieces.
    """
    R = np.asarray(R, dtype=np.float64)
    order = order.upper()
    if len(order) != 3 or len(set(order)) != 3:
        raise ValueError(f"matrix_to_euler needs a Tait-Bryan order like 'ZYX', got {order!r}")
    shape = R.shape[:-2]
    a = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler(order).reshape(shape + (3,))
    # the other branch of a Tait-Bryan decomposition
    b = np.stack([a[..., 0] + np.pi, np.pi - a[..., 1], a[..., 2] + np.pi], axis=-1)
    out = np.empty_like(a)
    two_pi = 2.0 * np.pi
    first = 0
    if previous is None:
        out[0] = a[0]
        first = 1
    for t in range(first, shape[0]):
        prev = out[t - 1] if t else np.asarray(previous, dtype=np.float64)
        ca = a[t] + two_pi * np.round((prev - a[t]) / two_pi)
        cb = b[t] + two_pi * np.round((prev - b[t]) / two_pi)
        use_b = np.sum((cb - prev) ** 2, axis=-1) < np.sum((ca - prev) ** 2, axis=-1)
        out[t] = np.where(use_b[..., None], cb, ca)
    return out


def matrix_to_axes(R: np.ndarray, axes: str, previous: np.ndarray | None = None,
                   full_angles: bool = False):
    """Angles about a 1-3 letter intrinsic ``axes`` sequence that best reproduce R.

    Exact when R lies in that family (a hinge's rotation about its own axis, say); for
    fewer than three axes the missing axes are appended and their angles dropped.
    ``previous`` and ``full_angles`` continue a sequence converted in pieces: the three angles
    of the frame before, and (angles, the three angles of the last frame) returned.
    """
    axes = axes.upper()
    full = axes + "".join(c for c in _AXES if c not in axes)
    # append the missing axes so that the sequence is Tait-Bryan
    ang = matrix_to_euler(R, full, previous)
    return (ang[..., : len(axes)], ang[-1]) if full_angles else ang[..., : len(axes)]


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a * b of quaternions (..., 4), (w, x, y, z)."""
    w1, x1, y1, z1 = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    w2, x2, y2, z2 = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle (rad) of the rotation between unit quaternions a and b (..., 4), whatever their
    signs (q and -q are the same rotation)."""
    dot = np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
