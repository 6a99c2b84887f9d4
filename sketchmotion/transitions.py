"""Pose-prior features and mass points of a motion's transitions (paper, section 5.1).

A transition is a flight stage between two constrained stages: its takeoff pose is the last
frame of the stage before, its landing pose the first frame of the stage after. For each we
compute the feature vector of :mod:`pose_prior.features` and the three mass points (lower body,
upper body, arms COMs) of the takeoff and landing poses relative to the centre of support, in a
frame that removes the global transformation: x along the flight's horizontal direction (or the
character's heading for jumps in place), y up, z = x cross y.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pose_prior.features import OUTPUT_SHAPE, feature_vector

from .character.model import Character
from .detect.result import Detection
from .kinematics import body_coms, forward_kinematics, motion_momentum
from .motion import Motion

GROUPS = {"lower_body": ("pelvis", "thigh", "shank", "foot", "toes"),
          "upper_body": ("abdomen", "thorax", "head", "other"),
          "arms": ("upper_arm", "forearm", "hand")}
_UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Transition:
    takeoff: int           # frame of the takeoff pose
    landing: int           # frame of the landing pose
    features: np.ndarray   # (11,)
    mass_points: np.ndarray  # (2, 3, 3)
    support: np.ndarray    # (2, 3) world centres of support at takeoff and landing
    heading: np.ndarray    # (2, 3) the frames' x axes (world)
    stages: tuple[str, str] = ("ground", "ground")   # the kinds of the stages it leaves and reaches


def group_masses(ch: Character) -> np.ndarray:
    """(3, B) 0/1 membership of each body in the lower-body, upper-body and arms groups."""
    G = np.zeros((3, ch.n_bodies))
    for k, segs in enumerate(GROUPS.values()):
        for i, b in enumerate(ch.bodies):
            if b.segment in segs:
                G[k, i] = 1.0
    return G


def group_coms(ch: Character, q: np.ndarray) -> np.ndarray:
    """World COMs (T, 3, 3) of the three mass-point groups for poses q (T, n)."""
    with torch.no_grad():
        cb = body_coms(ch, forward_kinematics(ch, torch.as_tensor(np.array(q, dtype=float)))).numpy()
    w = group_masses(ch) * ch.masses[None]
    return np.einsum("gb,tbi->tgi", w, cb) / np.maximum(w.sum(axis=1), 1e-12)[None, :, None]


def facing(ch: Character, q: np.ndarray) -> np.ndarray:
    """Horizontal heading (T, 3) of the character: (left hip - right hip) x up, from the thighs."""
    with torch.no_grad():
        fk = forward_kinematics(ch, torch.as_tensor(np.array(q, dtype=float)))
    p = fk.p.numpy()
    left, right = ch.bodies_of("thigh", side="left"), ch.bodies_of("thigh", side="right")
    if left and right:
        across = p[:, ch.body_index(left[0])] - p[:, ch.body_index(right[0])]
    else:   # no left/right legs: the root's local x as the across direction
        across = fk.R.numpy()[:, 0, :, 0]
    f = np.cross(across, _UP)
    f[:, 1] = 0
    return f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)


def leg_joints(ch: Character, q: np.ndarray) -> dict:
    """World positions (T, 3) of the leg joints from the first body of each segment's chain (a
    rig may split a thigh): per side present, {'hip', 'knee', 'ankle'}; and 'neck' (the head's
    joint). The joints every rig has, so measures built on them compare characters, BVH rigs and
    DeepMimic clips."""
    with torch.no_grad():
        p = forward_kinematics(ch, torch.as_tensor(np.array(q, dtype=float))).p.numpy()
    seg = {b.name: b.segment for b in ch.bodies}
    par = {b.name: b.parent for b in ch.bodies}

    def top(names):
        return p[:, next(ch.body_index(n) for n in names if par[n] is None or seg[par[n]] != seg[n])]

    out = {s: {"hip": top(ch.bodies_of("thigh", side=s)), "knee": top(ch.bodies_of("shank", side=s)),
               "ankle": top(ch.bodies_of("foot", side=s))}
           for s in ("left", "right") if ch.bodies_of("thigh", side=s)}
    out["neck"] = top(ch.bodies_of("head"))
    return out


def leg_flexion(ch: Character, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Knee and hip flexion (T,) in degrees, the mean over the legs, from joint positions alone
    (:func:`leg_joints`): the knee's is the angle between the thigh (hip to knee) and the shank
    (knee to ankle); the hip's is 180 deg minus the angle between the trunk (mid-hip to the neck)
    and the thigh, so a trunk bent forward counts with the thigh raised (the trunk-thigh angle of
    jump biomechanics)."""
    j = leg_joints(ch, q)
    legs = [v for k, v in j.items() if k != "neck"]
    trunk = j["neck"] - np.mean([leg["hip"] for leg in legs], axis=0)

    def angle(a, b):
        c = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
        return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
    knee = [angle(leg["knee"] - leg["hip"], leg["ankle"] - leg["knee"]) for leg in legs]
    hip = [180.0 - angle(trunk, leg["knee"] - leg["hip"]) for leg in legs]
    return np.mean(knee, axis=0), np.mean(hip, axis=0)


def _frame(x_axis: np.ndarray) -> np.ndarray:
    """Rows: the canonical x (horizontal), y (up) and z axes."""
    x = x_axis - _UP * (x_axis @ _UP)
    x /= np.linalg.norm(x)
    return np.stack([x, _UP, np.cross(x, _UP)])


def support_contacts(det: Detection, frame: int) -> list:
    """The contacts the body stands on at ``frame``: the supporting contacts on the floor when there
    are any (a standing character's still hands are not what it stands on), else all of them."""
    held = [c for c in det.contacts if c.support and c.first <= frame <= c.last]
    floor = det.params.get("ground")
    if floor is not None:
        low = [c for c in held if c.world_point[1] - floor <= det.params.get("support_tol", 0.05)]
        if low:
            return low
    return held


def _support_centre(det: Detection, frame: int, fallback: np.ndarray) -> np.ndarray:
    """Mean of the support contact points at ``frame`` (the fallback when there are none)."""
    pts = [c.world_point for c in support_contacts(det, frame)]
    return np.mean(pts, axis=0) if pts else fallback


def transitions(motion: Motion, detection: Detection) -> list[Transition]:
    """Every flight stage of ``detection`` with constrained stages on both sides."""
    ch, q, fps = motion.character, motion.q, motion.fps
    with torch.no_grad():
        mom = motion_momentum(ch, motion.tensor(), fps)
    C, V = mom.com.numpy(), mom.com_velocity.numpy()
    G = group_coms(ch, q)
    head = facing(ch, q)
    feet = {s: [ch.body_index(b) for b in ch.bodies_of("foot", side=s)] for s in ("right", "left")}
    with torch.no_grad():
        cb = body_coms(ch, forward_kinematics(ch, motion.tensor())).numpy()
    foot_speed = {s: (np.linalg.norm(np.gradient(cb[:, idx].mean(axis=1), 1.0 / fps, axis=0), axis=1)
                      if idx else np.zeros(len(q))) for s, idx in feet.items()}
    yaw = np.unwrap(np.arctan2(head[:, 0], head[:, 2]))
    out: list[Transition] = []
    prev_d = 0.0
    st = detection.stages
    for a, f, b in zip(st, st[1:], st[2:]):
        if not (a.constrained and f.kind == "flight" and b.constrained):
            continue
        t0, t1 = a.last, b.first
        dh = (C[t1] - C[t0]) * [1, 0, 1]
        D = float(np.linalg.norm(dh))
        H = float(C[t0:t1 + 1, 1].max() - C[t0, 1])
        vh0, vh1 = np.linalg.norm(V[t0] * [1, 0, 1]), np.linalg.norm(V[t1] * [1, 0, 1])
        theta = float(np.arctan2(V[t0, 1], vh0))
        phi = float(np.arctan2(-V[t1, 1], vh1))
        omega = float(yaw[t1] - yaw[t0])
        span = slice(a.first, t1 + 1)
        v = float(np.linalg.norm(V[span] * [1, 0, 1], axis=1).mean())
        x = feature_vector([D, H, prev_d, theta, phi, omega, foot_speed["right"][t0], foot_speed["left"][t0],
                            foot_speed["right"][t1], foot_speed["left"][t1], v])
        axes = dh / D if D > 0.1 else head[t0]
        mps, supports, heads = np.zeros(OUTPUT_SHAPE), [], []
        for k, t in enumerate((t0, t1)):
            fallback = np.array([C[t, 0], float(detection.params.get("ground") or 0.0), C[t, 2]])
            s = _support_centre(detection, t, fallback)
            Fr = _frame(axes if D > 0.1 else head[t])
            mps[k] = (G[t] - s) @ Fr.T
            supports.append(s)
            heads.append(Fr[0])
        out.append(Transition(t0, t1, x, mps, np.array(supports), np.array(heads), (a.kind, b.kind)))
        prev_d = D
    return out


def default_mass_points(ch: Character) -> np.ndarray:
    """The mass points (3, 3) of the character's zero pose (standing, for the presets and the
    DeepMimic character) relative to its centre of support (the mean of the feet's lowest
    points), in its own heading frame: the 'default pose' of equation 7."""
    q = ch.default_q()[None]
    with torch.no_grad():
        fk = forward_kinematics(ch, torch.as_tensor(q))
    R, p = fk.R.numpy()[0], fk.p.numpy()[0]
    from .character.geometry import surface_samples
    lows = []
    for name in ch.bodies_of("foot", "toes"):
        i = ch.body_index(name)
        w = surface_samples(ch.bodies[i]) @ R[i].T + p[i]
        lows.append(w[np.argmin(w[:, 1])])
    support = np.mean(lows, axis=0) if lows else np.array([p[0, 0], 0.0, p[0, 2]])
    return (group_coms(ch, q)[0] - support) @ _frame(facing(ch, q)[0]).T


def known_default_mass_points(ch: Character) -> np.ndarray | None:
    """:func:`default_mass_points` when the character's zero pose is a standing pose (legs and
    arms hang down within 20 degrees), else None: a BVH rig's zero pose is often a T-pose, or lies
    on its side, and equation 7 needs a standing default."""
    with torch.no_grad():
        p = forward_kinematics(ch, torch.as_tensor(ch.default_q()[None])).p.numpy()[0]
    limbs = [(a, b) for side in ("left", "right", "middle") for root, end in (("thigh", "foot"), ("upper_arm", "hand"))
             for a in ch.bodies_of(root, side=side)[:1] for b in ch.bodies_of(end, side=side)[:1]]
    if not any(a in ch.bodies_of("thigh") for a, _ in limbs):
        return None
    for a, b in limbs:
        v = p[ch.body_index(b)] - p[ch.body_index(a)]
        if -v[1] < np.cos(np.radians(20.0)) * np.linalg.norm(v):
            return None
    return default_mass_points(ch)
