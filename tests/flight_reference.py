"""An independent 'in flight' reference for motion-capture clips, from foot-marker heights and
speeds only (no constraint detection): a foot marker is in contact when it is within 3 cm of its
own resting height (its 5th-percentile height over the surrounding 4 s) and slower than 0.5 m/s;
a frame is in flight when no foot marker is in contact. Markers: the origins of the foot and toe
joints and their end sites. The resting height is local because captures drift: in CMU 05_17 the
dancer stands still on one foot for two seconds 5 cm above where that foot rests later, which a
clip-wide percentile called flight."""
import numpy as np
import torch

WINDOW_S = 4.0     # seconds over which a marker's resting height is measured

from sketchmotion.kinematics import forward_kinematics


def reference_flight(character, motion, height_tol: float = 0.03, speed_tol: float = 0.5) -> np.ndarray:
    """In flight (T,) bool; the thresholds (m, m/s) are the module docstring's 3 cm and 0.5 m/s."""
    X = foot_markers(character, motion.q)                  # (T, K, 3)
    height = X[..., 1]
    rest = _rolling_low(height, int(round(WINDOW_S * motion.fps)))
    speed = np.linalg.norm(np.gradient(X, 1.0 / motion.fps, axis=0), axis=-1)
    contact = (height < rest + height_tol) & (speed < speed_tol)
    return ~contact.any(axis=1)


def foot_markers(character, q) -> np.ndarray:
    """(T, K, 3): the origins of the foot and toe bodies and their end sites, at poses q (T, n)."""
    with torch.no_grad():
        fk = forward_kinematics(character, torch.as_tensor(np.array(q, dtype=np.float64)))
    P, R = fk.p.numpy(), fk.R.numpy()
    markers = []
    for i, b in enumerate(character.bodies):
        if b.segment in ("foot", "toes"):
            markers.append(P[:, i])
            markers += [np.einsum("tij,j->ti", R[:, i], np.asarray(s)) + P[:, i] for _, s in b.sites]
    return np.stack(markers, axis=1)


def _rolling_low(h: np.ndarray, w: int) -> np.ndarray:
    """The 5th-percentile height of each marker over a centred window of w frames (clipped at the ends)."""
    T = len(h)
    if T <= w:
        return np.broadcast_to(np.percentile(h, 5, axis=0), h.shape)
    win = np.lib.stride_tricks.sliding_window_view(h, w, axis=0)   # (T-w+1, K, w)
    low = np.percentile(win, 5, axis=-1)
    a = w // 2
    return np.concatenate([np.repeat(low[:1], a, 0), low, np.repeat(low[-1:], T - len(low) - a, 0)])


def com_vertical_acceleration(motion, window_s: float = 0.06) -> np.ndarray:
    """(T,) the vertical acceleration (m/s^2) of the whole-body COM (the character's de Leva mass
    model on the clip's skeleton), a Savitzky-Golay second derivative over ``window_s`` seconds
    (at least 5 frames). A physical arbiter where the detector and the marker reference disagree:
    in flight the COM falls at g (paper, eq. 8), on the ground the floor holds it up."""
    from scipy.signal import savgol_filter

    from sketchmotion.detect.fall import com_heights
    y = com_heights(motion)
    w = max(5, int(round(window_s * motion.fps)) | 1)
    if len(y) < w:
        return np.full(len(y), np.nan)
    return savgol_filter(y, w, 2, deriv=2, delta=1.0 / motion.fps)


def f1_score(pred: np.ndarray, ref: np.ndarray, collar: int = 0) -> float:
    """F1 of 'in flight' frames; with a ``collar``, the frames within that many frames of a
    reference take-off or touch-down are not scored (event-detection practice: a boundary the
    reference itself places to within a frame or two should not dominate a 5-frame flight)."""
    keep = np.ones(len(ref), bool)
    if collar:
        for b in np.flatnonzero(np.diff(ref.astype(int))) + 1:        # first frame of the new state
            keep[max(0, b - collar):b + collar] = False
    p, r = pred[keep], ref[keep]
    tp = np.sum(p & r)
    return float(2 * tp / max(2 * tp + np.sum(p & ~r) + np.sum(~p & r), 1))


def count_runs(x: np.ndarray) -> int:
    return int(np.sum(np.diff(np.r_[0, x.astype(int)]) == 1))


def with_jitter(motion, sigma: float, seed: int = 0):
    """The motion with white noise of ``sigma`` (m, per axis and frame) on the root translation:
    every body point then jitters by sigma, as marker noise shakes a capture (rigidly here, so
    the flight reference of the clean clip stays the truth)."""
    from sketchmotion.motion import Motion
    q = np.array(motion.q, dtype=np.float64)
    q[:, :3] += np.random.default_rng(seed).normal(scale=sigma, size=(len(q), 3))
    return Motion(motion.character, q, motion.fps, motion.name)
