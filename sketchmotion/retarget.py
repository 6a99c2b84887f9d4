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
from .errors import SketchError, SketchmotionError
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
    if not (stands(src) and stands(dst)):
        raise SketchmotionError(f"retargeting carries turns away from the zero pose, and the zero pose of "
                                f"{(dst if stands(src) else src).name!r} does not stand (its bones lie along "
                                "their local axes, as Bandai Namco's and Character Creator's rigs do)")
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
    q = _pose_from_world(dst, wanted, q_ref)
    feet = [dst.body_index(n) for n in dst.bodies_of("foot")]
    if feet and dst.bodies[0].joint.type == "free":
        q[:3] += _world(dst, q_ref)[1][feet].mean(axis=0) - _world(dst, q)[1][feet].mean(axis=0)
    return q


def _pose_from_world(dst: Character, wanted: dict, q_ref: np.ndarray) -> np.ndarray:
    """``q_ref`` with each body's joint turned so the body takes its ``wanted`` world rotation
    (see the module docstring for bodies without one and for the joints' projections)."""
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
    return q


_DOWN = ("thigh", "shank", "upper_arm", "forearm", "hand")     # bones that hang in a standing pose
_UPRIGHT = ("abdomen", "thorax", "head")                       # bones that rise
_LEVEL = ("foot", "toes")
STANDS_DEG = 30.0          # a zero pose whose leg and trunk bones lie this near standing stands
ARMS = ("upper_arm", "forearm", "hand")    # a T-pose stands too (CMU's zero pose)


def _bone(ch: Character, i: int) -> np.ndarray | None:
    """Body ``i``'s bone in its frame (= the world's in the zero pose): to its first child of
    another segment (else its first child), else to its first site or its shapes' far end."""
    kids = [c for c in ch.bodies if c.parent == ch.bodies[i].name]
    kid = next((c for c in kids if c.segment != ch.bodies[i].segment), kids[0] if kids else None)
    v = np.asarray(kid.offset if kid is not None else
                   (ch.bodies[i].sites[0][1] if ch.bodies[i].sites else _far_end(ch.bodies[i])), dtype=float)
    return v if np.linalg.norm(v) > 1e-6 else None


def _far_end(b) -> np.ndarray:
    from .character.model import Capsule
    pts = [np.asarray(p) for s in b.shapes for p in ((s.p0, s.p1) if isinstance(s, Capsule) else (s.center,))]
    return max(pts, key=np.linalg.norm, default=np.zeros(3))


def _turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction a onto b; near a half turn (past 170 deg), a half
    turn about the axis across a nearest x, then the smallest rest (a leg laid along the spine
    swings down about its hip's lateral axis, so its knee still bends about x)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    if a @ b < -0.985:
        x = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
        perp = x - a * (a @ x)
        half = Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_matrix()
        return _turn(half @ a, b) @ half
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    if s < 1e-12:
        return np.eye(3)
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def stands(ch: Character) -> bool:
    """Whether ``ch``'s zero pose stands (:func:`standing_rotations` is the identity)."""
    return bool(np.allclose(standing_rotations(ch), np.eye(3)))


def standing_rotations(ch: Character) -> np.ndarray:
    """(B, 3, 3) the bodies' world rotations in a standing pose of ``ch``: the identity when its
    zero pose stands (legs' and trunk's bones within :data:`STANDS_DEG` of down and up, the arms
    as they are: the presets, CMU's T-pose, SFU, DeepMimic); else the root turned so the trunk
    rises and the hips lie along x, and each body turned the least from its parent's rotation
    that hangs its limbs, raises its spine and lays its feet and clavicles level (a rig whose
    zero rotations lay the bones along their local axes: Bandai Namco's, Character Creator's).
    The standing pose's COM height measures any rig's stance (:mod:`sketchmotion.capture`);
    each bone's twist about itself is the least turn's, so a knee's hinge axis need not come
    out along x: retargeting keeps to rigs whose zero pose stands (:func:`stands`)."""
    B = ch.n_bodies
    bones = [_bone(ch, i) for i in range(B)]
    target = {"down": -_UP, "up": _UP}

    def aim(b):           # the trunk's side bodies (a clavicle, a hip bone) lie level
        return "down" if b.segment in _DOWN else "up" if b.segment in _UPRIGHT and b.side == "center" else None
    off = [np.degrees(np.arccos(np.clip(v @ target[aim(b)] / np.linalg.norm(v), -1, 1)))
           for b, v in zip(ch.bodies, bones) if v is not None and aim(b) and b.segment not in ARMS]
    if not off or max(off) <= STANDS_DEG:
        return np.tile(np.eye(3), (B, 1, 1))
    W = np.zeros((B, 3, 3))
    trunk = next((c for c in ch.bodies if c.parent == ch.bodies[0].name and c.segment in _UPRIGHT), None)
    up = np.asarray(trunk.offset, float) if trunk is not None else _UP
    thighs = [ch.body_index(n) for n in ch.bodies_of("thigh")]
    left = [i for i in thighs if ch.bodies[i].side == "left"]
    right = [i for i in thighs if ch.bodies[i].side == "right"]
    W[0] = _turn(up, _UP)
    if left and right:
        # the root turned whole: trunk up and the hips' right-to-left direction along x, as the
        # presets stand, so a straight-limbed zero pose bends its knees about x as they do
        p = _positions(ch, np.tile(np.eye(3), (B, 1, 1)))
        W[0] = _onto(p[left[0]] - p[right[0]], up, np.array([1.0, 0.0, 0.0]), _UP)
    across = np.array([1.0, 0.0, 0.0])
    for i in range(1, B):
        b, Wp, v = ch.bodies[i], W[ch.parents[i]], bones[i]
        W[i] = Wp
        if v is None:
            continue
        d = Wp @ v
        if aim(b):
            W[i] = _turn(d, target[aim(b)]) @ Wp
        elif b.segment in _LEVEL or (b.segment in _UPRIGHT + ("pelvis",) and b.side != "center"):
            # feet level, and a clavicle or hip bone across the body
            flat = d - _UP * (d @ _UP)
            if np.linalg.norm(flat) < 0.3 * np.linalg.norm(d):
                # along the leg or the spine: a foot points forward (the hips' across direction
                # crossed with up), a clavicle out to its side
                flat = np.cross(across, _UP) if b.segment in _LEVEL else across * (1 if b.side == "left" else -1)
            if np.linalg.norm(flat) > 1e-9:
                W[i] = _turn(d, flat) @ Wp
    return W


def _onto(a, b, x, y) -> np.ndarray:
    """The rotation taking direction b onto y and a (made perpendicular to b) onto x."""
    def frame(u, v):
        v = v / np.linalg.norm(v)
        u = u - v * (u @ v)
        u = u / np.linalg.norm(u)
        return np.stack([u, v, np.cross(u, v)], axis=1)
    return frame(x, y) @ frame(a, b).T


def _positions(ch: Character, W: np.ndarray) -> np.ndarray:
    """World positions of the bodies with world rotations ``W`` (the root at the origin)."""
    p = np.zeros((ch.n_bodies, 3))
    for i in range(1, ch.n_bodies):
        p[i] = p[ch.parents[i]] + W[ch.parents[i]] @ np.asarray(ch.bodies[i].offset, float)
    return p


def standing_pose(ch: Character) -> np.ndarray:
    """The pose (n,) of :func:`standing_rotations`, the root where the default pose has it."""
    W = standing_rotations(ch)
    if np.allclose(W, np.eye(3)):
        return ch.default_q()
    return _pose_from_world(ch, dict(enumerate(W)), ch.default_q())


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
        return Sketch(dst, sketch.n_frames, sketch.fps, keys, sketch.name, sketch.parts,
                      segment_speed=sketch.segment_speed)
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
