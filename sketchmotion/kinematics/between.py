"""How well a motion's frames sample it: checks that a second discretisation cannot contradict.

The spacetime problem constrains the momentum of the intervals between frames as if each mass
point moved in a straight line (:func:`~.momentum.interval_momentum`). That reading is exact
for its own interpolant, but a limb that turns 100 degrees in one frame is not a straight-line
motion of its points, and the frames then claim a physics that the motion does not have when
it plays. These checks read the same frames three other ways (numpy and scipy, rigid bodies,
not mass points):

- :func:`segment_rotation`: each body's world rotation between consecutive frames;
- :func:`rigid_angular_momentum`: angular momentum about the COM from central differences of
  each body's COM and orientation (log map), ``sum R I R^T w + m (c - C) x (c' - C')``;
- :func:`smooth_com`: the COM of the motion interpolated C2 between frames (a rotation spline
  per quaternion joint, cubic splines of the translations and Euler angles), K samples per frame.

:func:`between_frames` gathers them over a motion's flight stages.
"""
from __future__ import annotations

import numbers

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

from ..character.model import Character
from .chunked import frame_chunks, world_states
from .fk import tables
from .momentum import GRAVITY

MAX_SUBSTEPS = 1000          # samples per frame of the smooth interpolant, at most
DEFAULT_SUBSTEPS = 8
SMALL_L = 2.0                # kg m^2/s: below it the flight L deviation is read in absolute terms
# frames read on each side of a flight: a C2 spline's dependence on a knot k frames away falls
# as (2 - sqrt 3)^k = 0.27^k, so this window gives the whole motion's spline to 1e-9 of its size
SPLINE_MARGIN = 16


def check_substeps(substeps) -> int:
    """``substeps`` as an int in 1..:data:`MAX_SUBSTEPS`, else a ValueError saying so."""
    if isinstance(substeps, bool) or not isinstance(substeps, numbers.Integral) or not 1 <= substeps <= MAX_SUBSTEPS:
        raise ValueError(f"substeps must be a whole number of samples per frame from 1 to {MAX_SUBSTEPS}, "
                         f"got {substeps!r}")
    return int(substeps)


def _coms(ch: Character, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every body's COM (T, B, 3) and the whole body's (T, 3) from the bodies' world rotations R
    (T, B, 3, 3) and origins p (T, B, 3)."""
    c = np.einsum("tbij,bj->tbi", R, ch.coms) + p
    return c, np.einsum("b,tbi->ti", ch.masses, c) / ch.masses.sum()


def _relative_angles(R: np.ndarray) -> np.ndarray:
    """(T - 1, B) rotation angle (rad) of each body's world orientation from frame t to t + 1."""
    M = np.einsum("tbij,tbkj->tbik", R[1:], R[:-1])
    c = np.clip((np.trace(M, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    # arccos loses precision near 0: atan2 of |vee(M - M^T)| / 2 (= sin) and the cosine
    s = 0.5 * np.linalg.norm(np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0],
                                       M[..., 1, 0] - M[..., 0, 1]], -1), axis=-1)
    return np.arctan2(s, c)


def segment_rotation(ch: Character, q, fps: float) -> dict:
    """Each body's world rotation between consecutive frames of poses q (T, n) at ``fps``: the
    largest (degrees per frame, deg/s, its body and the interval's first frame) and the 99th
    percentile over all bodies and intervals, also per 1/30 s (deg/s / 30), the unit captured
    people are compared in."""
    q = np.asarray(q, dtype=np.float64)
    T = len(q)
    if T < 2:
        raise ValueError(f"segment rotation needs at least 2 frames, got {T}")
    ang = np.empty((T - 1, ch.n_bodies))                         # intervals, in chunks of frames
    for a, b, _, _ in frame_chunks(T - 1):
        ang[a:b] = np.degrees(_relative_angles(world_states(ch, q[a:b + 1])[0]))
    t, b = np.unravel_index(int(np.argmax(ang)), ang.shape)
    p99 = float(np.percentile(ang, 99))
    return {"max_deg": float(ang[t, b]), "max_deg_per_s": float(ang[t, b] * fps), "max_body": ch.bodies[b].name,
            "max_frame": int(t), "p99_deg": p99, "p99_deg_per_30th_s": p99 * fps / 30.0,
            "max_deg_per_30th_s": float(ang[t, b] * fps / 30.0)}


def rigid_angular_momentum(ch: Character, q, fps: float, states=None) -> np.ndarray:
    """(T - 2, 3) angular momentum about the whole-body COM at the inner frames 1..T-2 of poses q
    (T, n), kg m^2/s, from central differences of each rigid body's COM (linear velocity) and
    orientation (angular velocity ``log(R_{t+1} R_{t-1}^T) / 2h``, world frame)."""
    return body_angular_momenta(ch, q, fps, states).sum(1)


def body_angular_momenta(ch: Character, q, fps: float, states=None) -> np.ndarray:
    """(T - 2, B, 3): each body's share of :func:`rigid_angular_momentum` (its spin and its
    COM's orbit about the whole-body COM)."""
    R, p = world_states(ch, q) if states is None else states
    if len(R) < 3:
        raise ValueError(f"central differences need at least 3 frames, got {len(R)}")
    m, inertia = ch.masses, ch.inertias                          # (B,), (B, 3, 3)
    c, C = _coms(ch, R, p)
    h2 = 2.0 / fps
    dc, dC = (c[2:] - c[:-2]) / h2, (C[2:] - C[:-2]) / h2
    Mrel = np.einsum("tbij,tbkj->tbik", R[2:], R[:-2])            # world rotation over t-1 .. t+1
    w = Rotation.from_matrix(Mrel.reshape(-1, 3, 3)).as_rotvec().reshape(Mrel.shape[:2] + (3,)) / h2
    Rm = R[1:-1]
    Iw = np.einsum("tbij,bjk,tblk->tbil", Rm, inertia, Rm)       # world inertia about each COM
    spin = np.einsum("tbij,tbj->tbi", Iw, w)
    orbit = m[:, None] * np.cross(c[1:-1] - C[1:-1, None], dc - dC[:, None])
    return spin + orbit


def _spline_q(ch: Character, q: np.ndarray, substeps: int) -> np.ndarray:
    """Poses ((T - 1) K + 1, n) of the motion interpolated C2 between its frames: a rotation
    spline (scipy's :class:`RotationSpline`) per quaternion joint, a cubic spline of every other
    coordinate (translations, Euler angles); frame t sits at sample t K."""
    T = len(q)
    t = np.arange(T, dtype=np.float64)
    s = np.linspace(0.0, T - 1, (T - 1) * substeps + 1)
    out = CubicSpline(t, q, axis=0)(s)
    for cols in tables(ch).quat_cols.numpy():
        wxyz = q[:, cols]
        rot = Rotation.from_quat(wxyz[:, [1, 2, 3, 0]])
        xyzw = RotationSpline(t, rot)(s).as_quat()
        out[:, cols] = xyzw[:, [3, 0, 1, 2]]
    return out


def smooth_com(ch: Character, q, substeps: int = DEFAULT_SUBSTEPS) -> tuple[np.ndarray, np.ndarray]:
    """The COM ((T - 1) K + 1, 3) of poses q (T, n) interpolated C2 between frames
    (:func:`_spline_q`), and each sample's time in frames."""
    K = check_substeps(substeps)
    q = np.asarray(q, dtype=np.float64)
    if len(q) < 3:
        raise ValueError(f"a C2 interpolation needs at least 3 frames, got {len(q)}")
    qs = _spline_q(ch, q, K)
    return _coms(ch, *world_states(ch, qs))[1], np.arange(len(qs)) / K


def ballistic_fit(C: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Least-squares c0, v0 (2, 3) of the path ``c0 + v0 tau + g tau^2 / 2`` through points C (F, 3)
    at times tau (F,) s."""
    A = np.stack([np.ones_like(tau), tau], 1)
    return np.linalg.lstsq(A, C - 0.5 * np.outer(tau ** 2, GRAVITY), rcond=None)[0]


def between_frames(ch: Character, q, fps: float, stages, substeps: int = DEFAULT_SUBSTEPS) -> dict:
    """The between-frames figures of poses q (T, n) at ``fps`` with ``stages`` ((kind, first, last)
    frames, inclusive): :func:`segment_rotation`; per flight stage and at worst over them, the
    largest deviation of :func:`rigid_angular_momentum` from its mean over the flight's frames
    (relative to the mean's magnitude, in kg m^2/s where that is below :data:`SMALL_L`), and
    the largest distance (m) of :func:`smooth_com` over the flight from the ballistic path
    fitted to its frames' COMs (:func:`ballistic_fit`)."""
    K = check_substeps(substeps)
    q = np.asarray(q, dtype=np.float64)
    T = len(q)
    out = {"substeps": K, "segment_rotation": segment_rotation(ch, q, fps)}
    flights = [(int(a), int(b)) for kind, a, b in stages if kind == "flight"]
    per = []
    for a, b in flights:
        lo, hi = max(a - SPLINE_MARGIN, 0), min(b + 1 + SPLINE_MARGIN, T)   # the flight's window
        qw = q[lo:hi]
        states = world_states(ch, qw)
        C = _coms(ch, *states)[1]
        f = np.arange(max(a, 1), min(b, T - 2) + 1)          # frames with both neighbours
        entry = {"first": a, "last": b}
        if len(f) >= 2:
            Lf = rigid_angular_momentum(ch, qw, fps, states)[f - lo - 1]
            mean = Lf.mean(0)
            mag = float(np.linalg.norm(mean))
            dev = float(np.linalg.norm(Lf - mean, axis=1).max())
            entry.update(angular_momentum=mean.tolist(), angular_momentum_magnitude=mag,
                         angular_momentum_deviation=dev, angular_momentum_relative=dev / mag if mag > 0 else 0.0,
                         angular_momentum_deviation_read=dev / mag if mag >= SMALL_L else dev)
        if b - a >= 2:
            Cs, s = smooth_com(ch, qw, K)
            s = s + lo
            fr = np.arange(a, b + 1)
            c0, v0 = ballistic_fit(C[fr - lo], (fr - a) / fps)
            inside = (s >= a) & (s <= b)
            tau = (s[inside] - a) / fps
            path = c0 + np.outer(tau, v0) + 0.5 * np.outer(tau ** 2, GRAVITY)
            entry["smooth_com_off_path"] = float(np.linalg.norm(Cs[inside] - path, axis=1).max())
            entry["frame_com_off_path"] = float(np.linalg.norm(C[fr - lo] - path[::K], axis=1).max())
        per.append(entry)
    out["flights"] = per
    out["flight_angular_momentum_deviation"] = max((e.get("angular_momentum_deviation_read", 0.0) for e in per),
                                                   default=0.0)
    out["flight_smooth_com_off_path"] = max((e.get("smooth_com_off_path", 0.0) for e in per), default=0.0)
    return out
