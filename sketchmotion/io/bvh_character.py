"""A Character from a BVH hierarchy, with de Leva masses assigned by segment.

Each BVH joint becomes a body (its bone runs to its children and end sites). Bodies are mapped to
de Leva segments by name (CMU, SFU, Bandai and Character Creator conventions) and by structure:
fingers, toes and face bones inherit the class of the hand, foot or head they hang from; a 'hip'
or 'shoulder' joint is pelvis/thorax when its child is the thigh/upper arm, else the limb itself.
Spine bodies are split into abdomen (lower half of the chain) and thorax (upper half). A
segment's de Leva mass is shared among its bodies in proportion to their bone lengths; segments
with no body hand their mass to the others in proportion. Unmatched bodies inherit their parent's
class and are listed in the report.
"""
from __future__ import annotations

import re
from dataclasses import replace

import numpy as np

from ..character.deleva import inertia_diag, segment
from ..character.model import Body, Capsule, Character, Joint

_DELEVA = {"pelvis": "lower_trunk", "abdomen": "middle_trunk", "thorax": "upper_trunk",
           "head": "head_vert_c7", "upper_arm": "upper_arm", "forearm": "forearm",
           "hand": "hand_wjc_dac3", "thigh": "thigh", "shank": "shank", "foot": "foot"}
_RADIUS = {"pelvis": 0.10, "abdomen": 0.10, "thorax": 0.11, "head": 0.09, "upper_arm": 0.047,
           "forearm": 0.038, "hand": 0.03, "thigh": 0.078, "shank": 0.056, "foot": 0.035,
           "toes": 0.025, "other": 0.03}
_INHERIT = {"hand", "toes", "head"}
_RULES = [  # (class, pattern) on the lower-cased name, first match wins
    ("toes", r"toe"),
    ("foot", r"foot|ankle"),
    ("shank", r"shank|calf|shin|knee|lowerleg|lower_leg|(?<!up)(?<!upper)leg"),
    ("thigh", r"thigh|upleg|upperleg|upper_leg"),
    ("hip", r"hip"),
    ("hand", r"hand|wrist|finger|thumb|palm|index|pinky|carpal"),
    ("forearm", r"forearm|lowerarm|lower_arm|elbow"),
    ("upper_arm", r"upperarm|upper_arm|arm"),
    ("thorax", r"clavicle|collar|chest|breast|thorax"),
    ("shoulder", r"shoulder"),
    ("head", r"head|neck|skull|jaw|eye|face|teeth|tongue|nose"),
    ("spine", r"spine|back|torso|abdomen|waist|belly"),
    ("pelvis", r"pelvis|root"),
]


def _side(name: str) -> str:
    low = name.lower()
    if "left" in low or re.search(r"(^|[_.\- ])l($|[_.\- ])", low) or re.match(r"^L[A-Z]", name):
        return "left"
    if "right" in low or re.search(r"(^|[_.\- ])r($|[_.\- ])", low) or re.match(r"^R[A-Z]", name):
        return "right"
    return "center"


def _name_class(name: str) -> str | None:
    low = name.lower()
    for cls, pat in _RULES:
        if re.search(pat, low):
            return cls
    return None


def classify(names: list[str], parents: list[int], report=None) -> list[str]:
    """Segment class of every joint (parents first)."""
    n = len(names)
    raw = [_name_class(x) for x in names]
    kids = [[k for k in range(n) if parents[k] == j] for j in range(n)]
    cls: list[str] = [""] * n
    for j in range(n):
        p = parents[j]
        pc = cls[p] if p >= 0 else None
        c = raw[j]
        if p < 0:
            c = "pelvis"
        elif pc in _INHERIT and c not in ("toes",):
            c = pc
        elif pc == "toes":
            c = "toes"
        elif c == "hip":
            c = "pelvis" if any(raw[k] in ("thigh",) for k in kids[j]) else "thigh"
        elif c == "shoulder":
            c = "thorax" if any(raw[k] == "upper_arm" for k in kids[j]) else "upper_arm"
        elif c is None:
            c = pc or "other"
            if report is not None:
                report.unmapped.append(names[j])
        cls[j] = c
    # spine chain: lower half abdomen, upper half thorax
    spine = [j for j in range(n) if cls[j] == "spine"]
    for k, j in enumerate(spine):
        cls[j] = "abdomen" if (k < max(1, len(spine) // 2) or len(spine) == 1) else "thorax"
    return cls


def character_from_bvh(bvh, keep, root, offsets, root_offset, weight, sex, report) -> Character:
    """Bodies for the joints in ``keep`` (``root`` first), offsets in metres."""
    joints = bvh.joints
    idx = {j: k for k, j in enumerate(keep)}
    names = [joints[j].name for j in keep]
    parents = [-1] + [idx[joints[j].parent] for j in keep[1:]]
    cls = classify(names, parents, report)
    n = len(keep)
    scale = report.scale
    child_off = [[] for _ in range(n)]
    for k in range(1, n):
        child_off[parents[k]].append(np.asarray(offsets[keep[k]]))
    ends = [[np.asarray(e) * scale for e in joints[j].end_sites] for j in keep]
    bones = [child_off[k] + ends[k] for k in range(n)]
    length = np.array([sum(np.linalg.norm(b) for b in bb) for bb in bones])

    # de Leva mass per segment (limbs per side), shared by bone length; segments without
    # bodies pass their mass on to the others in proportion
    sides = [_side(x) for x in names]
    group = [("foot" if c == "toes" else c,
              sides[k] if c in ("upper_arm", "forearm", "hand", "thigh", "shank", "foot", "toes") else "")
             for k, c in enumerate(cls)]
    frac = {}
    for c, s in _DELEVA.items():
        # a limb on neither side (a three-legged creature's middle leg) weighs as one of a pair
        sides_c = ("",) if c in ("pelvis", "abdomen", "thorax", "head") else \
            ("left", "right") + tuple(sorted({sd for g, sd in group if g == c} - {"left", "right"}))
        for side in sides_c:
            frac[(c, side)] = segment(s, sex).mass_fraction
    present = set(group)
    report.missing_segments.extend(f"{c}{' ' + s if s else ''}" for c, s in frac if (c, s) not in present)
    frac = {g: f for g, f in frac.items() if g in present}
    total = sum(frac.values())
    mass = np.zeros(n)
    for g, f in frac.items():
        members = [k for k in range(n) if group[k] == g]
        # every body gets a share (MuJoCo rejects massless moving bodies); bones dominate
        w = length[members] + 0.05 * max(float(length[members].mean()), 1e-3)
        mass[members] = weight * f / total * w / w.sum()
    bodies = []
    for k in range(n):
        j = joints[keep[k]]
        c = cls[k]
        seg_name = _DELEVA.get("foot" if c == "toes" else c)
        main = max(bones[k], key=np.linalg.norm) if bones[k] else np.zeros(3)
        L = float(np.linalg.norm(main))
        if len(bones[k]) == 1 and seg_name and c in ("upper_arm", "forearm", "hand", "thigh", "shank", "foot"):
            com = segment(seg_name, sex).com_fraction * main
        elif bones[k]:
            com = 0.5 * np.mean(bones[k], axis=0)
        else:
            com = np.zeros(3)
        if seg_name and L > 1e-9 and mass[k] > 0:
            I_axes = inertia_diag(mass[k], L, segment(seg_name, sex))
            Q = _frame_with_y(main / L)
            inertia = Q @ I_axes @ Q.T
        elif mass[k] > 0:   # a point-like body: a solid sphere of 5 cm radius
            inertia = 0.4 * mass[k] * 0.05 ** 2 * np.eye(3)
        else:
            inertia = np.zeros((3, 3))
        rad = 0.045 if "neck" in j.name.lower() else _RADIUS.get(c, 0.03)
        shapes = tuple(Capsule((0.0, 0.0, 0.0), tuple(float(x) for x in b), rad * 0.6 if c != "head" else rad)
                       for b in bones[k] if np.linalg.norm(b) > 1e-6)
        rot_order = j.rotation_order.upper() if len(j.rotation_order) == 3 and len(set(j.rotation_order)) == 3 \
            else "ZXY"
        if k == 0:
            jt = Joint("free")
            off = tuple(float(x) for x in root_offset)
        else:
            jt = Joint("ball") if j.rotation_order else Joint("fixed")
            off = tuple(float(x) for x in offsets[keep[k]])
        sites = tuple((f"{j.name}_end{e if e else ''}", tuple(float(x) for x in s)) for e, s in enumerate(ends[k]))
        seg_kind = c if c in ("pelvis", "abdomen", "thorax", "head", "upper_arm", "forearm", "hand",
                              "thigh", "shank", "foot", "toes") else "other"
        report.segments[j.name] = seg_kind
        bodies.append(Body(j.name, None if k == 0 else names[parents[k]], jt, off, float(mass[k]),
                           tuple(float(x) for x in com), tuple(tuple(float(x) for x in r) for r in 0.5 * (inertia + inertia.T)),
                           shapes, sites, seg_kind, _side(j.name), rot_order))
    name = f"bvh:{bvh.path.rsplit('/', 1)[-1]}" if bvh.path else "bvh"
    return Character(name, tuple(bodies), (("source", "BVH hierarchy"), ("units", report.units),
                                           ("weight_kg", f"{weight:g}")))


def _frame_with_y(d: np.ndarray) -> np.ndarray:
    """A rotation whose second column is the unit vector d (long axis -> body y)."""
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(d, a)
    x /= np.linalg.norm(x)
    z = np.cross(x, d)
    return np.stack([x, d, z], axis=1)


def add_soles(character: Character, q: np.ndarray, radius: float = 0.015) -> Character:
    """Give feet and toes of a BVH character a sole that reaches the floor.

    A BVH hierarchy stops at the ankle and toe joints, several centimetres above the floor, so
    capsules around the bones never touch it and a foot pivoting on its heel or toes would have
    its pivot off the body. From the motion we take, for each foot/toes body, the frame where it
    is lowest (a standing frame), the floor (a low percentile of the lowest foot joints), and
    add a capsule from below the joint to below its child (or end site), touching the floor."""
    import torch

    from ..kinematics import forward_kinematics

    feet = [i for i, b in enumerate(character.bodies) if b.segment in ("foot", "toes")]
    if not feet or len(q) == 0:
        return character
    sel = q[:: max(1, len(q) // 400)]
    with torch.no_grad():
        fk = forward_kinematics(character, torch.as_tensor(sel))
    R, p = fk.R.numpy(), fk.p.numpy()

    def tips(i):
        b = character.bodies[i]
        kids = [np.asarray(c.offset) for c in character.children(b.name)]
        return kids + [np.asarray(s) for _, s in b.sites]

    heights = []
    for i in feet:
        pts = [np.zeros(3)] + tips(i)
        heights.append(np.min([np.einsum("tij,j->ti", R[:, i], x)[:, 1] + p[:, i, 1] for x in pts], axis=0))
    floor = float(np.percentile(np.min(heights, axis=0), 2))
    bodies = list(character.bodies)
    down = np.array([0.0, -1.0, 0.0])
    for i in feet:
        b = bodies[i]
        t = int(np.argsort(p[:, i, 1])[max(0, len(p) // 50)])    # a low (standing) frame
        d_local = R[t, i].T @ down
        ends = tips(i)
        if not ends:
            continue
        far = max(ends, key=np.linalg.norm)
        h0 = p[t, i, 1] - floor
        h1 = (R[t, i] @ far)[1] + p[t, i, 1] - floor
        if h0 <= radius and h1 <= radius:
            continue
        a = d_local * max(h0 - radius, 0.0)
        e = far + d_local * max(h1 - radius, 0.0)
        bodies[i] = replace(b, shapes=b.shapes + (Capsule(tuple(map(float, a)), tuple(map(float, e)), radius),))
    return Character(character.name, tuple(bodies), character.meta)
