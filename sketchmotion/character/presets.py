"""Preset characters: adult male/female (51 DOFs), child, stiff knee, three-legged creature.

The human has 18 bodies. DOFs (as in the paper's figures): root translation (3), eight
quaternion joints (pelvis, abdomen, thorax, head, shoulders, hips: 32 numbers) and sixteen Euler
angles (elbow flexion + forearm twist, wrist flexion + deviation, knee, ankle flexion + inversion,
toes, on each side) = 51.

Zero pose: standing on y = 0, facing +Z, arms hanging at the sides, left side at +X.
Masses, COMs and radii of gyration are de Leva (1996) (see :mod:`.deleva`), scaled to height and
weight; segment lengths are de Leva's mean lengths scaled to the height. Widths (hip and shoulder
joint spacing) and body-shape radii are simple fractions of height, used for geometry only. The
foot is split into foot and toes so that together they reproduce de Leva's foot exactly.
"""
from __future__ import annotations

import numpy as np

from ..errors import CharacterError
from .deleva import REFERENCE_SUBJECT, box_inertia, inertia_diag, segment, shift_inertia
from .model import Body, Box, Capsule, Character, Joint

PRESETS = ("adult-male", "adult-female", "child", "stiff-knee", "three-legged")

_TOE_MASS_FRACTION = 0.1     # share of de Leva's foot mass given to the toes body
_NECK_GAP = 0.024            # C7 above suprasternale, fraction of height
_ANKLE_HEIGHT = 0.039        # lateral malleolus height, fraction of height (Drillis & Contini)
_GROUP = {  # length/mass scaling groups used by the child
    "head": "head", "upper_trunk": "trunk", "middle_trunk": "trunk", "lower_trunk": "trunk",
    "upper_arm": "arm", "forearm": "arm", "hand": "arm", "thigh": "leg", "shank": "leg", "foot": "leg",
}


def _t(v) -> tuple[float, float, float]:
    return tuple(float(x) for x in v)


def _I(m) -> tuple[tuple[float, float, float], ...]:
    m = 0.5 * (np.asarray(m) + np.asarray(m).T)
    return tuple(_t(r) for r in m)


def build_human(name: str = "adult-male", sex: str = "male", height: float | None = None,
                weight: float | None = None, length_factors: dict | None = None,
                mass_factors: dict | None = None, stiff_left_knee: bool = False,
                third_leg: bool = False) -> Character:
    """Build a de Leva human. ``length_factors``/``mass_factors`` scale the groups 'head',
    'trunk', 'arm', 'leg' relative to adult proportions (lengths are then renormalized to the
    height, masses to the weight)."""
    if sex not in REFERENCE_SUBJECT:
        raise CharacterError(f"sex must be 'male' or 'female', got {sex!r}")
    H0, W0 = REFERENCE_SUBJECT[sex]
    H = float(height if height is not None else H0)
    W = float(weight if weight is not None else W0)
    if not (0.2 < H < 3.5) or not (1.0 < W < 400.0):
        raise CharacterError(f"implausible body size: height {H} m, weight {W} kg")
    lf = {"head": 1.0, "trunk": 1.0, "arm": 1.0, "leg": 1.0, **(length_factors or {})}
    mf = {"head": 1.0, "trunk": 1.0, "arm": 1.0, "leg": 1.0, **(mass_factors or {})}

    segs = {n: segment(n, sex) for n in _GROUP}
    segs["head"] = segment("head_vert_c7", sex)      # head + neck, C7 to vertex
    segs["hand"] = segment("hand_wjc_dac3", sex)     # wrist to fingertip
    L = {n: s.length * H / H0 * lf[_GROUP[n]] for n, s in segs.items()}
    ankle_h = _ANKLE_HEIGHT * H * lf["leg"]
    vertical = ankle_h + L["shank"] + L["thigh"] + L["lower_trunk"] + L["middle_trunk"] \
        + L["upper_trunk"] + L["head"]
    s = (H - _NECK_GAP * H) / vertical           # make the standing height exactly H
    L = {n: v * s for n, v in L.items()}
    ankle_h *= s
    neck_gap = _NECK_GAP * H

    frac = {n: segs[n].mass_fraction * mf[_GROUP[n]] for n in segs}
    n_legs = 3 if third_leg else 2
    leg_frac = frac["thigh"] + frac["shank"] + frac["foot"]
    total = frac["head"] + frac["upper_trunk"] + frac["middle_trunk"] + frac["lower_trunk"] \
        + 2 * (frac["upper_arm"] + frac["forearm"] + frac["hand"]) + n_legs * leg_frac
    mass = {n: W * f / total for n, f in frac.items()}

    hip_half, sh_half = 0.052 * H, 0.1 * H * lf["trunk"] ** 0.5
    bodies: list[Body] = []

    def trunk_body(bname, parent, seg, offset, joint, shape, sites=()):
        # trunk and head segments: COM fraction measured from the cranial (upper) end
        Ls, sg = L[seg], segs[seg]
        bodies.append(Body(
            bname, parent, joint, _t(offset), mass[seg], (0.0, (1 - sg.com_fraction) * Ls, 0.0),
            _I(inertia_diag(mass[seg], Ls, sg)), shape, tuple(sites),
            segment={"lower_trunk": "pelvis", "middle_trunk": "abdomen",
                     "upper_trunk": "thorax", "head": "head"}[seg]))

    root_y = ankle_h + L["shank"] + L["thigh"]
    Lp, La, Lt, Lh = L["lower_trunk"], L["middle_trunk"], L["upper_trunk"], L["head"]
    trunk_body("pelvis", None, "lower_trunk", (0, root_y, 0), Joint("free"),
               (Capsule((-hip_half, 0.35 * Lp, 0), (hip_half, 0.35 * Lp, 0), 0.058 * H),))
    trunk_body("abdomen", "pelvis", "middle_trunk", (0, Lp, 0), Joint("ball", max_angle=0.7),
               (Capsule((-0.045 * H, 0.5 * La, 0), (0.045 * H, 0.5 * La, 0), 0.06 * H),))
    trunk_body("thorax", "abdomen", "upper_trunk", (0, La, 0), Joint("ball", max_angle=0.6),
               (Capsule((-0.06 * H, 0.45 * Lt, 0), (0.06 * H, 0.45 * Lt, 0), 0.062 * H),))
    trunk_body("head", "thorax", "head", (0, Lt + neck_gap, 0), Joint("ball", max_angle=1.2),
               (Capsule((0, 0, 0), (0, 0.3 * Lh, 0), 0.03 * H),
                Capsule((0, 0.6 * Lh, 0.01 * H), (0, 0.6 * Lh, 0.01 * H), 0.058 * H * lf["head"])),
               sites=[("head_top", (0, Lh, 0))])

    def limb(prefix, side, parent, offset, seg, joint, radius, down=True, sites=()):
        Ls, sg = L[seg], segs[seg]
        bodies.append(Body(
            prefix + {"upper_arm": "upper_arm", "forearm": "forearm", "hand": "hand",
                      "thigh": "thigh", "shank": "shank"}[seg],
            parent, joint, _t(offset), mass[seg], (0.0, -sg.com_fraction * Ls, 0.0),
            _I(inertia_diag(mass[seg], Ls, sg)),
            (Capsule((0, 0, 0), (0, -Ls, 0), radius),) if seg != "hand" else
            (Box((0, -Ls / 2, 0), (0.009 * H, Ls / 2, 0.024 * H)),),
            tuple(sites), segment=seg, side=side))

    for side, sx in (("left", 1.0), ("right", -1.0)):
        p = side[0] + "_"
        limb(p, side, "thorax", (sx * sh_half, Lt - 0.02 * H, 0), "upper_arm",
             Joint("ball", max_angle=3.1), 0.027 * H)
        limb(p, side, p + "upper_arm", (0, -L["upper_arm"], 0), "forearm",
             Joint("euler", "xy", (-2.6, -1.5), (0.05, 1.5)), 0.022 * H)
        limb(p, side, p + "forearm", (0, -L["forearm"], 0), "hand",
             Joint("euler", "xz", (-1.2, -0.6), (1.2, 0.6)), 0.0,
             sites=[(p + "fingertip", (0, -L["hand"], 0))])

    legs = [("left", 1.0, 0.0), ("right", -1.0, 0.0)] + ([("middle", 0.0, -1.6)] if third_leg else [])
    for side, sx, sz in legs:
        p = side[0] + "_"
        limb(p, "center" if side == "middle" else side, "pelvis",
             (sx * hip_half, 0, sz * hip_half), "thigh", Joint("ball", max_angle=2.2), 0.045 * H)
        knee = Joint("fixed") if (stiff_left_knee and side == "left") else \
            Joint("euler", "x", (-0.05,), (2.6,))
        limb(p, "center" if side == "middle" else side, p + "thigh", (0, -L["thigh"], 0), "shank",
             knee, 0.032 * H)
        _foot(bodies, p, "center" if side == "middle" else side, L["shank"], L["foot"], ankle_h,
              mass["foot"], segs["foot"], H, with_toes=(side != "middle"))

    meta = (("sex", sex), ("height_m", f"{H:.6g}"), ("weight_kg", f"{W:.6g}"),
            ("source", "de Leva 1996, Table 4"))
    return Character(name, tuple(bodies), meta)


def _foot(bodies, p, side, shank_len, Lf, ankle_h, m_foot, sg, H, with_toes=True):
    """Foot (+ toes) whose combined mass, COM and inertia equal de Leva's foot in the zero pose."""
    z_heel, z_mtp, z_tip = -0.22 * Lf, 0.55 * Lf, 0.78 * Lf
    toe_h = 0.012 * H
    half_w = 0.029 * H
    com_all = np.array([0.0, -0.5 * ankle_h, z_heel + sg.com_fraction * Lf])
    I_all = inertia_diag(m_foot, Lf, sg, long_axis="z")
    ankle = Joint("euler", "xz", (-0.5, -0.4), (0.9, 0.4))
    if not with_toes:
        bodies.append(Body(
            p + "foot", p + "shank", ankle, (0, -shank_len, 0), m_foot, _t(com_all), _I(I_all),
            (Box((0, -ankle_h / 2, (z_heel + z_tip) / 2), (half_w, ankle_h / 2, (z_tip - z_heel) / 2)),),
            ((p + "heel", (0, -ankle_h, z_heel)), (p + "toe_tip", (0, -ankle_h, z_tip))),
            segment="foot", side=side))
        return
    m_toes = _TOE_MASS_FRACTION * m_foot
    m_rest = m_foot - m_toes
    toe_origin = np.array([0.0, -ankle_h + toe_h / 2, z_mtp])
    toe_half = np.array([half_w, toe_h / 2, (z_tip - z_mtp) / 2])
    toe_com_local = np.array([0.0, 0.0, toe_half[2]])
    I_toes = box_inertia(m_toes, toe_half)
    c_toes = toe_origin + toe_com_local
    c_rest = (m_foot * com_all - m_toes * c_toes) / m_rest
    # inertia of the rest about the whole-foot COM, then moved to its own COM
    I_rest_at_all = I_all - shift_inertia(I_toes, m_toes, c_toes - com_all)
    I_rest = I_rest_at_all - m_rest * (np.dot(c_rest - com_all, c_rest - com_all) * np.eye(3)
                                       - np.outer(c_rest - com_all, c_rest - com_all))
    bodies.append(Body(
        p + "foot", p + "shank", ankle, (0, -shank_len, 0), m_rest, _t(c_rest), _I(I_rest),
        (Box((0, -ankle_h / 2, (z_heel + z_mtp) / 2), (half_w, ankle_h / 2, (z_mtp - z_heel) / 2)),),
        ((p + "heel", (0, -ankle_h, z_heel)), (p + "ball", (0, -ankle_h, z_mtp))),
        segment="foot", side=side))
    bodies.append(Body(
        p + "toes", p + "foot", Joint("euler", "x", (-0.9,), (0.4,)), _t(toe_origin), m_toes,
        _t(toe_com_local), _I(I_toes), (Box(_t(toe_com_local), _t(toe_half)),),
        ((p + "toe_tip", (0, -toe_h / 2, 2 * toe_half[2])),), segment="toes", side=side))


def preset(name: str, height: float | None = None, weight: float | None = None) -> Character:
    """A preset character by its CLI name: one of :data:`PRESETS`."""
    if name == "adult-male":
        return build_human("adult-male", "male", height, weight)
    if name == "adult-female":
        return build_human("adult-female", "female", height, weight)
    if name == "child":
        # about a 7-year-old: relatively larger head and torso, shorter limbs (approximate
        # trends; de Leva's table is for adults and is reused with these adjustments)
        return build_human("child", "male", height or 1.20, weight or 23.0,
                           length_factors={"head": 1.35, "trunk": 1.06, "arm": 0.92, "leg": 0.92},
                           mass_factors={"head": 1.6, "trunk": 1.05})
    if name == "stiff-knee":
        return build_human("stiff-knee", "male", height, weight, stiff_left_knee=True)
    if name == "three-legged":
        return build_human("three-legged", "male", height, weight, third_leg=True)
    raise CharacterError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}")
