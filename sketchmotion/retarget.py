"""A pose carried from one skeleton to another by the orientations of its segments; a sketch
carried to another character by the size of its stance.

The pose prior's IK starts from the nearest example's pose (paper, section 5.1: "the initial
states of the unknown DOFs equivalent to the DOFs of the poses from the nearest training-set
example"), and the seed examples are DeepMimic poses: another skeleton, facing another way.

Every body frame is aligned with the world in its character's zero pose (the model's
convention), so a body's world rotation is its rotation away from the zero pose. Each body of
the target takes the world rotation of the source body with the same segment and side, carried
from the source's zero-pose heading to the target's (conjugation) and from the source pose's
heading to the target's reference heading (a turn about y). A body without a counterpart
takes half the way from its parent's rotation to its first matched child's (an abdomen where
the source has one trunk joint), or its parent's (toes). The local rotations then follow down
the tree, each projected onto its joint (a quaternion within ``max_angle``, the Euler axes'
angles within their limits) before its children read it; the root keeps the reference pose's
position, moved so the feet's mean is where the reference's is.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from .character.model import Character
from .errors import SketchError
from .kinematics import forward_kinematics
from .rotations_numpy import matrix_to_axes, matrix_to_quat, quat_angle
from .transitions import facing

_UP = np.array([0.0, 1.0, 0.0])


def _yaw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation about y that turns horizontal direction a onto b."""
    ang = np.arctan2(np.cross(a, b) @ _UP, a @ b)
    return Rotation.from_rotvec(ang * _UP).as_matrix()


def _world(ch: Character, q: np.ndarray):
    with torch.no_grad():
        fk = forward_kinematics(ch, torch.as_tensor(np.array(q, dtype=np.float64)[None]))
    return fk.R.numpy()[0], fk.p.numpy()[0]


def retarget_pose(src: Character, q_src: np.ndarray, dst: Character, q_ref: np.ndarray) -> np.ndarray:
    """A pose (n,) of ``dst`` whose segments are oriented as ``src``'s in ``q_src``, facing as
    ``dst`` does in ``q_ref``, with its feet where ``q_ref``'s are."""
    q_ref = np.asarray(q_ref, dtype=np.float64)
    if q_ref.shape != (dst.n_dofs,) or np.shape(q_src) != (src.n_dofs,):
        raise ValueError(f"retarget_pose needs a pose of {src.name!r} ({src.n_dofs}) and of {dst.name!r} "
                         f"({dst.n_dofs}), got {np.shape(q_src)} and {q_ref.shape}")
    Rs, _ = _world(src, q_src)
    C = _yaw(facing(src, src.default_q()[None])[0], facing(dst, dst.default_q()[None])[0])
    D = _yaw(C @ facing(src, np.asarray(q_src)[None])[0], facing(dst, q_ref[None])[0])
    top = {}                                  # (segment, side) -> the first source body of it
    for i, b in enumerate(src.bodies):
        top.setdefault((b.segment, b.side), i)
    wanted = {}                               # target body -> its world rotation, where matched
    for i, b in enumerate(dst.bodies):
        j = top.get((b.segment, b.side))
        if j is not None:
            wanted[i] = D @ C @ Rs[j] @ C.T
    parents = dst.parents
    R = np.zeros((dst.n_bodies, 3, 3))
    q = q_ref.copy()
    for i, (b, s) in enumerate(zip(dst.bodies, dst.q_start[:-1])):
        Rp = R[parents[i]] if parents[i] >= 0 else np.eye(3)
        target = wanted.get(i)
        if target is None:
            child = next((c for c in range(dst.n_bodies) if parents[c] == i and c in wanted), None)
            target = Rp if child is None else \
                Rp @ Rotation.from_rotvec(0.5 * Rotation.from_matrix(Rp.T @ wanted[child]).as_rotvec()).as_matrix()
        local = Rp.T @ target
        j = b.joint
        if j.type in ("free", "ball"):
            u = matrix_to_quat(local)
            if j.type == "ball" and quat_angle(u, [1.0, 0.0, 0.0, 0.0]) > j.max_angle:   # onto its cone
                axis = u[1:] / max(np.linalg.norm(u[1:]), 1e-12)
                u = np.concatenate([[np.cos(0.5 * j.max_angle)], np.sin(0.5 * j.max_angle) * axis])
            k = s + (3 if j.type == "free" else 0)
            q[k:k + 4] = u
            local = Rotation.from_quat(u, scalar_first=True).as_matrix()
        elif j.type == "euler":
            ang = np.clip(matrix_to_axes(local[None], j.axes)[0], j.lower, j.upper)
            q[s:s + len(ang)] = ang
            local = Rotation.from_euler(j.axes.upper(), ang).as_matrix()
        else:
            local = np.eye(3)
        R[i] = Rp @ local
    feet = [dst.body_index(n) for n in dst.bodies_of("foot")]
    if feet and dst.bodies[0].joint.type == "free":
        q[:3] += _world(dst, q_ref)[1][feet].mean(axis=0) - _world(dst, q)[1][feet].mean(axis=0)
    return q


def retarget_sketch(sketch, character: Character):
    """``sketch`` (a :class:`~sketchmotion.motion.Sketch`) for ``character``: the root's
    translation keys scaled by the ratio of the two characters' standing root heights (the
    root's height above the lowest point of the default pose), so that feet keyed on the floor stay
    on it and the motion keeps its proportions (the child's broad jump is 0.62 times as long and
    as high as the adult's); every other key as it is. Unscaled, a shorter character stood in the
    air (the adult female 2.8 cm above the floor) or, shorter still, had no contact to push off
    from (the child)."""
    from .motion import Keyframe, Sketch

    src, dst = sketch.character, character
    if src.bodies[0].joint.type != "free" or dst.bodies[0].joint.type != "free":
        raise SketchError(f"a sketch moves between characters with a free root joint; {src.name!r} or "
                          f"{dst.name!r} has none")
    old, new = src.dof_names[:3], dst.dof_names[:3]            # the root's tx, ty, tz
    scale = _stance(dst) / _stance(src)
    keys = tuple(Keyframe(k.frame, {(new[old.index(n)] if n in old else n): (v * scale if n in old else v)
                                    for n, v in k.values.items()}, k.hard) for k in sketch.keyframes)
    try:
        return Sketch(dst, sketch.n_frames, sketch.fps, keys, sketch.name, sketch.parts)
    except SketchError as e:                      # a key or part the other character lacks
        raise SketchError(f"sketch {sketch.name or '(unnamed)'!r} for character {dst.name!r}: {e}") from None


def _stance(ch: Character) -> float:
    """The root's height above the lowest surface point of the default pose (the presets stand
    on y = 0: their lowest points lie within 1e-16 of it, rounded to the nanometre so that the
    ratio of two of them is that of their root heights)."""
    from .character.geometry import surface_samples

    q = ch.default_q()
    R, p = _world(ch, q)
    lows = [float(((R[i] @ s.T).T[:, 1] + p[i, 1]).min()) for i, b in enumerate(ch.bodies)
            if len(s := surface_samples(b))]
    h = float(q[1]) - (round(min(lows), 9) if lows else 0.0)
    if not h > 0:
        raise SketchError(f"character {ch.name!r} does not stand above its lowest point in its default pose")
    return h
