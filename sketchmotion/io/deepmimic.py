"""DeepMimic ``humanoid3d_*.txt`` motion clips (shipped by pybullet) and their character.

Format (see ``shared/reference/deepmimic_motion_format.md``): JSON ``{"Loop": ..., "Frames": [...]}``,
each frame = duration to the next frame (s) + 43 pose numbers: root position (m, world, Y up),
root quaternion (w, x, y, z, world), then chest, neck, right hip, right knee (rad about z), right
ankle, right shoulder, right elbow (rad about z), left hip, left knee, left ankle, left shoulder,
left elbow, each local to its parent. The character below (Peng et al.'s humanoid3d: 45 kg,
faces +X, right side +Z) has exactly that DOF layout, so a pose is ``q = frame[1:44]``. Frame
durations need not be uniform (the roll clip), so clips are resampled to a fixed rate.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..character.deleva import box_inertia
from ..character.model import Body, Box, Capsule, Character, Joint
from ..character.presets import _I
from ..errors import SketchmotionError
from ..limits import FPS, POSITION_M, fps_in_range
from ..motion import Motion
from ..rotations_numpy import hemisphere_continuous

CLIPS = ("jump", "run", "spin", "spinkick", "kick", "cartwheel", "backflip", "roll")


class DeepMimicError(SketchmotionError, ValueError):
    """A DeepMimic clip is malformed."""


def _sphere(m, r):
    return 0.4 * m * r * r * np.eye(3)


def _capsule_y(m, r, length):   # a solid cylinder along y
    i_perp = m * (3 * r * r + length * length) / 12
    return np.diag([i_perp, 0.5 * m * r * r, i_perp])


def deepmimic_character() -> Character:
    """Peng et al.'s humanoid3d: 15 joints (wrists fixed), 43 DOFs, masses from its file."""
    bodies = [
        Body("root", None, Joint("free"), (0, 0.8819, 0), 6.0, (0, 0.07, 0), _I(_sphere(6.0, 0.09)),
             (Capsule((0, 0.07, 0), (0, 0.07, 0), 0.09),), segment="pelvis"),
        Body("chest", "root", Joint("ball", max_angle=1.2), (0, 0.236151, 0), 14.0, (0, 0.12, 0),
             _I(_sphere(14.0, 0.11)), (Capsule((0, 0.12, 0), (0, 0.12, 0), 0.11),), segment="thorax"),
        Body("neck", "chest", Joint("ball", max_angle=1.0), (0, 0.223894, 0), 2.0, (0, 0.175, 0),
             _I(_sphere(2.0, 0.1025)), (Capsule((0, 0.175, 0), (0, 0.175, 0), 0.1025),),
             (("head_top", (0, 0.2775, 0)),), segment="head"),
    ]
    for side, s in (("right", 1.0), ("left", -1.0)):
        bodies += [
            Body(f"{side}_hip", "root", Joint("ball", max_angle=2.6), (0, 0, s * 0.084887), 4.5, (0, -0.21, 0),
                 _I(_capsule_y(4.5, 0.055, 0.30)), (Capsule((0, -0.06, 0), (0, -0.36, 0), 0.055),),
                 segment="thigh", side=side),
            Body(f"{side}_knee", f"{side}_hip", Joint("euler", "z", (-3.14,), (0.0,)), (0, -0.421546, 0), 3.0,
                 (0, -0.2, 0), _I(_capsule_y(3.0, 0.05, 0.31)), (Capsule((0, -0.045, 0), (0, -0.355, 0), 0.05),),
                 segment="shank", side=side),
            Body(f"{side}_ankle", f"{side}_knee", Joint("ball", max_angle=1.6), (0, -0.40987, 0), 1.0,
                 (0.045, -0.0225, 0), _I(box_inertia(1.0, np.array([0.0885, 0.0275, 0.045]))),
                 (Box((0.045, -0.0225, 0), (0.0885, 0.0275, 0.045)),),
                 ((f"{side}_toe_tip", (0.1335, -0.05, 0)), (f"{side}_heel", (-0.0435, -0.05, 0))),
                 segment="foot", side=side),
            Body(f"{side}_shoulder", "chest", Joint("ball", max_angle=3.14), (-0.02405, 0.2435, s * 0.18311), 1.5,
                 (0, -0.14, 0), _I(_capsule_y(1.5, 0.045, 0.18)), (Capsule((0, -0.05, 0), (0, -0.23, 0), 0.045),),
                 segment="upper_arm", side=side),
            Body(f"{side}_elbow", f"{side}_shoulder", Joint("euler", "z", (0.0,), (3.14,)), (0, -0.274788, 0), 1.0,
                 (0, -0.12, 0), _I(_capsule_y(1.0, 0.04, 0.135)), (Capsule((0, -0.0525, 0), (0, -0.1875, 0), 0.04),),
                 segment="forearm", side=side),
            Body(f"{side}_wrist", f"{side}_elbow", Joint("fixed"), (0, -0.258947, 0), 0.5, (0, 0, 0),
                 _I(_sphere(0.5, 0.04)), (Capsule((0, 0, 0), (0, 0, 0), 0.04),), segment="hand", side=side),
        ]
    # DeepMimic lists the right side before the left for every joint group: keep its order
    order = ["root", "chest", "neck"] + [f"{s}_{j}" for s in ("right", "left")
                                          for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")]
    by = {b.name: b for b in bodies}
    return Character("deepmimic-humanoid3d", tuple(by[n] for n in order),
                     (("source", "DeepMimic humanoid3d (Peng et al. 2018)"),))


def clip_paths() -> dict[str, Path]:
    """The DeepMimic clips that pybullet ships, by short name."""
    try:
        import pybullet_data
    except ImportError:
        raise DeepMimicError("the DeepMimic clips come with pybullet: pip install pybullet==3.2.7") from None
    base = Path(pybullet_data.getDataPath()) / "data" / "motions"
    return {n: base / f"humanoid3d_{n}.txt" for n in CLIPS if (base / f"humanoid3d_{n}.txt").exists()}


def load_deepmimic(path: str | os.PathLike, fps: float | None = None) -> Motion:
    """A DeepMimic clip as a Motion of :func:`deepmimic_character`, resampled to ``fps``
    (default: the clip's median frame rate)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        frames = np.asarray(doc["Frames"], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DeepMimicError(f"{path}: not a DeepMimic clip: {e}") from None
    if frames.ndim != 2 or frames.shape[1] != 44 or len(frames) < 2:
        raise DeepMimicError(f"{path}: expected frames of 44 numbers, got shape {frames.shape}")
    if not np.all(np.isfinite(frames)):
        raise DeepMimicError(f"{path}: non-finite values")
    dt = frames[:-1, 0]
    lo, hi = 1.0 / FPS[1], 1.0 / FPS[0]
    if np.any(dt <= 0):
        raise DeepMimicError(f"{path}: frame durations must be positive")
    if np.any((dt < lo) | (dt > hi)):
        k = int(np.argmax((dt < lo) | (dt > hi)))
        raise DeepMimicError(f"{path}: Frames[{k}]: duration {dt[k]:g} s is outside {lo:g} .. {hi:g} s")
    big = np.abs(frames[:, 1:]).max(axis=1) > POSITION_M
    if big.any():
        raise DeepMimicError(f"{path}: Frames[{int(np.argmax(big))}]: a value beyond {POSITION_M:g} (m or rad)")
    t = np.concatenate([[0.0], np.cumsum(dt)])
    fps = float(fps or round(1.0 / np.median(dt)))
    if not fps_in_range(fps):
        raise DeepMimicError(f"{path}: fps {fps:g} is outside {FPS[0]:g} .. {FPS[1]:,.0f}")
    ts = np.arange(0.0, t[-1] + 1e-9, 1.0 / fps)
    ch = deepmimic_character()
    pose = frames[:, 1:]
    q = np.empty((len(ts), ch.n_dofs))
    for b, s in zip(ch.bodies, ch.q_start[:-1]):
        j = b.joint
        if j.type == "free":
            q[:, s:s + 3] = np.stack([np.interp(ts, t, pose[:, s + k]) for k in range(3)], axis=1)
            s += 3
        if j.type in ("free", "ball"):
            if np.linalg.norm(pose[:, s:s + 4], axis=1).min() < 1e-9:
                raise DeepMimicError(f"{path}: a zero quaternion for {b.name!r}")
            quats = hemisphere_continuous(pose[:, s:s + 4] / np.linalg.norm(pose[:, s:s + 4], axis=1, keepdims=True))
            q[:, s:s + 4] = hemisphere_continuous(
                Slerp(t, Rotation.from_quat(quats, scalar_first=True))(ts).as_quat(scalar_first=True))
        elif j.type == "euler":
            q[:, s] = np.interp(ts, t, pose[:, s])
    return Motion(ch, q, fps, path.stem)
