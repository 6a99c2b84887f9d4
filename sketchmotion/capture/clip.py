"""A captured clip as synthesis reads it: a window of it, resampled to the solve's frame rate,
standing on y = 0, and its poses as keyframe values.

Scalar DOFs are interpolated linearly in time and quaternion joints by slerp (the clip's own
frames are dense, so a cubic adds nothing but overshoot at a foot's impact); a window is
``first..last`` clip frames, inclusive.
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import interp1d
from scipy.spatial.transform import Rotation, Slerp

from ..errors import SketchmotionError
from ..kinematics.fk import tables
from ..motion import Motion
from ..rotations_numpy import hemisphere_continuous


def resample(motion: Motion, fps: float, first: int = 0, last: int | None = None) -> Motion:
    """Frames ``first..last`` of ``motion`` at ``fps`` frames per second (from the time of
    ``first``, as many frames as fit before ``last``'s)."""
    last = motion.n_frames - 1 if last is None else last
    if not 0 <= first < last < motion.n_frames:
        raise SketchmotionError(f"clip {motion.name!r}: frames {first}..{last} are not a window of its "
                                f"{motion.n_frames} frames (need 0 <= first < last < {motion.n_frames})")
    src = np.arange(first, last + 1) / motion.fps
    n = int(np.floor((src[-1] - src[0]) * fps + 1e-9)) + 1
    t = src[0] + np.arange(n) / fps
    q = motion.q[first:last + 1]
    out = interp1d(src, q, axis=0, assume_sorted=True)(np.minimum(t, src[-1]))
    for cols in tables(motion.character).quat_cols.numpy():
        rots = Rotation.from_quat(q[:, cols], scalar_first=True)
        out[:, cols] = hemisphere_continuous(Slerp(src, rots)(t).as_quat(scalar_first=True))
    return Motion(motion.character, out, float(fps), motion.name)


def pose_values(ch, q: np.ndarray, bodies=None) -> dict:
    """Keyframe values setting every DOF of ``bodies`` (default: all) to the pose ``q`` (n,):
    a root's translation and quaternion, a ball joint's quaternion, an Euler joint's angles."""
    out: dict = {}
    names = ch.dof_names
    for b, s in zip(ch.bodies, ch.q_start[:-1]):
        if bodies is not None and b.name not in bodies:
            continue
        t = b.joint.type
        if t == "free":
            for k in range(3):
                out[names[s + k]] = float(q[s + k])
            out[f"{b.name}:quat"] = tuple(float(x) for x in q[s + 3:s + 7])
        elif t == "ball":
            out[f"{b.name}:quat"] = tuple(float(x) for x in q[s:s + 4])
        elif t == "euler":
            for k in range(len(b.joint.axes)):
                out[names[s + k]] = float(q[s + k])
    return out


LIGHT = 0.005              # of the total mass: a subtree lighter than this follows its parent


def reduced(ch) -> tuple:
    """(character, kept columns): ``ch`` with every joint whose subtree weighs less than
    :data:`LIGHT` of the whole fixed to its parent (fingers, eyes, teeth, the twist and share
    helpers of a Character Creator rig: 100 bodies, 403 DOFs), and the columns of ``ch``'s
    DOFs that the reduced character keeps, in its order. Their capture still moves them when the
    clip is written back (:func:`~sketchmotion.capture.clean.clean_clip`)."""
    from dataclasses import replace

    from ..character.model import Character, Joint

    sub = np.array([b.mass for b in ch.bodies], dtype=float)
    for i in range(ch.n_bodies - 1, 0, -1):       # parents come first: children add up into them
        sub[ch.parents[i]] += sub[i]
    light = sub < LIGHT * ch.total_mass
    light[0] = False
    bodies, cols = [], []
    for i, (b, s, e) in enumerate(zip(ch.bodies, ch.q_start[:-1], ch.q_start[1:])):
        if light[i] and b.joint.type != "fixed":
            bodies.append(replace(b, joint=Joint("fixed")))
        else:
            bodies.append(b)
            cols += range(s, e)
    if not light.any():
        return ch, np.arange(ch.n_dofs)
    return Character(ch.name, tuple(bodies), ch.meta), np.array(cols, dtype=int)
