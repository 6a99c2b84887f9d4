"""Constraint and stage detection on synthetic motions with known answers (paper, section 4)."""
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sketchmotion import Motion, preset
from sketchmotion.character import Body, Capsule, Character, Joint
from sketchmotion.detect import Detection, DetectionError, detect
from sketchmotion.detect.fall import not_falling_freely

FPS = 30.0


def foot_character():
    """The preset's left foot and toes on their own: a free foot with a toe hinge."""
    ch = preset("adult-male")
    f, t = ch.body("l_foot"), ch.body("l_toes")
    ankle_h = -dict(f.sites)["l_heel"][1]
    foot = Body("foot", None, Joint("free"), (0.0, ankle_h, 0.0), f.mass, f.com, f.inertia, f.shapes, f.sites,
                "foot", "left")
    toes = Body("toes", "foot", t.joint, t.offset, t.mass, t.com, t.inertia, t.shapes, t.sites, "toes", "left")
    return Character("foot", (foot, toes))


def pose(ch, R, p, toe=0.0):
    q = ch.default_q()
    q[:3] = p
    q[3:7] = Rotation.from_matrix(R).as_quat(scalar_first=True)
    q[7] = toe
    return q


def about(pivot, R, W_R, W_p):
    """Rotate the transform (W_R, W_p) by R about the world point pivot."""
    return R @ W_R, pivot + R @ (W_p - pivot)


def heel_toe_roll():
    ch = foot_character()
    p0 = np.array(ch.default_q()[:3])
    R0 = np.eye(3)
    toes = ch.body("toes")
    mtp = p0 + np.array(toes.offset)                    # toe joint, world
    tip = mtp + np.array(dict(toes.sites)["l_toe_tip"])  # toe tip on the floor
    qs = []
    for k in range(10):                                  # flat
        qs.append(pose(ch, R0, p0))
    th_end = 0.6
    for k in range(1, 11):                               # heel rises: rotation about the toe joint axis
        th = th_end * k / 10
        R, p = about(mtp, Rotation.from_euler("x", th).as_matrix(), R0, p0)
        qs.append(pose(ch, R, p, toe=-th))
    R1, p1 = R, p
    for k in range(1, 11):                               # up on the toe tip, pivoting: axes through it
        a, b = 1.0 * k / 10, 0.4 * np.sin(2 * np.pi * k / 10)
        Rk = Rotation.from_euler("xy", [a, b]).as_matrix()
        R, p = about(tip, Rk, R1, p1)
        qs.append(pose(ch, R, p, toe=-th_end))
    return Motion(ch, np.array(qs), FPS), tip


def find(det, body, shape=None, category="positional"):
    return [c for c in det.contacts if c.body == body and c.category == category
            and (shape is None or c.shape == shape)]


def test_foot_planted_for_20_frames():
    ch = preset("adult-male")
    T = 45
    t = np.arange(T) / FPS
    q = np.tile(ch.default_q(), (T, 1))
    fly = np.clip(t - 19 / FPS, 0, None)
    q[:, 1] += np.maximum(2.0 * fly - 0.5 * 9.81 * fly ** 2, 0)
    q[:, 2] += 0.8 * np.clip(fly, 0, 0.4)
    det = detect(Motion(ch, q, FPS), parts=["l_foot"])
    planted = find(det, "l_foot")
    assert [(c.shape, c.first, c.last) for c in planted][0] == ("plane", 0, 19)
    assert planted[0].residual < 1e-9 and planted[0].support
    assert det.stages[0].kind == "ground" and (det.stages[0].first, det.stages[0].last) == (0, 19)
    assert det.stages[1].kind == "flight"


def test_heel_toe_roll_plane_line_point():
    motion, tip = heel_toe_roll()
    det = detect(motion, parts=["foot", "toes"], n=4, e=0.005)
    foot = [(c.shape, c.first, c.last) for c in find(det, "foot")]
    toes = [(c.shape, c.first, c.last) for c in find(det, "toes")]
    assert foot == [("plane", 0, 9), ("line", 9, 19)], foot
    assert toes == [("plane", 0, 19), ("point", 19, 29)], toes
    line = find(det, "foot", "line")[0]
    assert abs(abs(line.world_axis[0]) - 1) < 1e-6            # the toe-joint axis, across the foot
    point = find(det, "toes", "point")[0]
    np.testing.assert_allclose(point.world_point, tip, atol=2e-3)  # on the toe tip
    assert [s.kind for s in det.stages] == ["ground"]


def test_foot_sliding_on_a_line_is_one_sliding_constraint():
    ch = foot_character()
    p0 = np.array(ch.default_q()[:3])
    d = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
    qs = [pose(ch, np.eye(3), p0 + d * 1.2 * k / FPS) for k in range(25)]
    det = detect(Motion(ch, np.array(qs), FPS), parts=["foot"])
    assert not find(det, "foot")                              # no chain of short point constraints
    slides = find(det, "foot", category="sliding")
    assert [(c.shape, c.first, c.last) for c in slides] == [("line", 0, 24)]
    assert abs(abs(np.dot(slides[0].world_axis, d)) - 1) < 1e-9
    assert [s.kind for s in det.stages] == ["ground"]


def test_a_foot_speeding_off_its_hold_is_no_sliding_support():
    """A foot held still, then pushed along the floor from rest: at 3 g (a toe leaving at a
    push-off) its hold ends where it starts to move and no sliding constraint follows, since
    friction changes a gliding point's speed by at most mu g (GLIDE_MAX_ACCEL), and the frames
    after the hold are flight; at 0.3 g the same path after the hold is a line sliding
    constraint and the motion stays on the ground."""
    from sketchmotion.detect.sliding import GLIDE_MAX_ACCEL
    ch = foot_character()
    p0 = np.array(ch.default_q()[:3])
    fps, d = 120.0, np.array([0.0, 0.0, 1.0])
    for accel, glides in ((3.0 * GLIDE_MAX_ACCEL, False), (0.3 * GLIDE_MAX_ACCEL, True)):
        t = np.clip(np.arange(48) - 20, 0, None) / fps
        qs = [pose(ch, np.eye(3), p0 + d * 0.5 * accel * s ** 2) for s in t]
        det = detect(Motion(ch, np.array(qs), fps), parts=["foot"])
        held, slides = find(det, "foot"), find(det, "foot", category="sliding")
        assert held and held[0].first == 0 and held[-1].last < 30
        if glides:
            assert [c.shape for c in slides] == ["line"] and slides[0].last == 47
            assert abs(abs(slides[0].world_axis[2]) - 1) < 1e-6
            assert [s.kind for s in det.stages] == ["ground"]
        else:
            assert not slides
            assert [s.kind for s in det.stages] == ["ground", "flight"]


def test_foot_gliding_on_a_curve_is_a_plane_sliding_constraint():
    ch = foot_character()
    p0 = np.array(ch.default_q()[:3])
    qs = []
    for k in range(30):
        a = 1.5 * k / 29
        qs.append(pose(ch, Rotation.from_euler("y", a).as_matrix(), p0 + [np.sin(a), 0, 1 - np.cos(a)]))
    det = detect(Motion(ch, np.array(qs), FPS), parts=["foot"], e=0.01)
    slides = find(det, "foot", category="sliding")
    assert [(c.shape, c.first, c.last) for c in slides] == [("plane", 0, 29)]
    assert abs(slides[0].world_axis[1]) > 0.999


def test_hand_on_a_bar_while_the_body_swings():
    ch = preset("adult-male")
    q0 = ch.default_q()
    s = ch.q_start[ch.body_index("l_upper_arm")]
    q0[s:s + 4] = Rotation.from_euler("z", np.pi).as_quat(scalar_first=True)    # left arm straight up
    q0[1] += 0.8
    from sketchmotion.kinematics import forward_kinematics
    import torch
    fk = forward_kinematics(ch, torch.tensor(q0[None]))
    h = ch.body_index("l_hand")
    grip = (fk.R[0, h].numpy() @ np.array([0, -0.04, 0])) + fk.p[0, h].numpy()   # inside the palm
    R_root, p_root = fk.R[0, 0].numpy(), fk.p[0, 0].numpy()
    qs = []
    for k in range(40):
        ang = 0.5 * np.sin(2 * np.pi * k / 40)
        Rk = Rotation.from_euler("xz", [ang, 0.3 * np.sin(2 * np.pi * k / 20)]).as_matrix()   # a conical swing
        Rw, pw = about(grip, Rk, R_root, p_root)
        q = q0.copy()
        q[:3] = pw
        q[3:7] = Rotation.from_matrix(Rw).as_quat(scalar_first=True)
        qs.append(q)
    det = detect(Motion(ch, np.array(qs), FPS), ground=0.0)
    hand = find(det, "l_hand")
    assert [(c.shape, c.first, c.last) for c in hand] == [("point", 0, 39)]
    np.testing.assert_allclose(hand[0].world_point, grip, atol=2e-3)
    assert [c.body for c in det.contacts] == ["l_hand"]           # nothing else is held
    assert [(s.kind, s.first, s.last) for s in det.stages] == [("bar", 0, 39)]


def test_still_hands_grip_only_above_a_hanging_body_and_feet_rest_on_raised_surfaces():
    """Standing still with the arms at the sides or raised: the hands hold nothing up (feet
    support, and a grip needs the body hanging from it); the same stance 30 cm up on a box:
    the feet rest on a raised surface at its height, which the environment lists."""
    ch = preset("adult-male")
    q = ch.default_q()
    T = 20
    down = detect(Motion(ch, np.tile(q, (T, 1)), FPS), ground=0.0)
    up = q.copy()
    for b in ("l_upper_arm", "r_upper_arm"):
        s = ch.q_start[ch.body_index(b)]
        up[s:s + 4] = Rotation.from_euler("x", np.pi).as_quat(scalar_first=True)
    raised = detect(Motion(ch, np.tile(up, (T, 1)), FPS), ground=0.0)
    for det in (down, raised):
        assert {c.body for c in det.contacts if c.support} == {"l_foot", "l_toes", "r_foot", "r_toes"}
        assert [(s.kind, s.first, s.last) for s in det.stages] == [("ground", 0, T - 1)]
        assert not det.environment.bars and [p.height for p in det.environment.planes] == [0.0]
    box = q.copy()
    box[1] += 0.3
    det = detect(Motion(ch, np.tile(box, (T, 1)), FPS), ground=0.0)
    assert {(c.body, round(c.surface, 9)) for c in det.contacts if c.support} == \
        {(b, 0.3) for b in ("l_foot", "l_toes", "r_foot", "r_toes")}
    assert [(s.kind, s.first, s.last) for s in det.stages] == [("ground", 0, T - 1)]
    assert [p.height for p in det.environment.planes] == [pytest.approx(0.3, abs=1e-9)]
    # a foot held in the air, pointed (its sole not level), is not on a surface: no support
    tilt = box.copy()
    s = ch.q_start[ch.body_index("l_foot")]
    tilt[s] = 0.6
    det = detect(Motion(ch, np.tile(tilt, (T, 1)), FPS), ground=0.0, parts=["l_foot"])
    assert [c.support for c in det.contacts] == [False]


def test_hands_at_one_place_at_consecutive_keys_are_held_between_them():
    """A body turning about a hand grip above it, keyed at three angles and interpolated as a
    sketch would (the root slerped and its translation spline, so the hand leaves the grip by
    centimetres in between): with ``keys`` the grip holds from the first key to the last."""
    ch = preset("adult-male")
    q0 = ch.default_q()
    s = ch.q_start[ch.body_index("l_upper_arm")]
    q0[s:s + 4] = Rotation.from_euler("x", np.pi).as_quat(scalar_first=True)
    q0[1] += 0.6
    from sketchmotion.kinematics import forward_kinematics
    import torch
    fk = forward_kinematics(ch, torch.tensor(q0[None]))
    h = ch.body_index("l_hand")
    grip = fk.R[0, h].numpy() @ np.array([0.0, -0.09, 0.0]) + fk.p[0, h].numpy()
    keys = {0: 30.0, 12: 0.0, 24: -40.0}
    from scipy.interpolate import PchipInterpolator
    from scipy.spatial.transform import Slerp
    R_root, p_root = fk.R[0, 0].numpy(), fk.p[0, 0].numpy()
    poses = {f: about(grip, Rotation.from_euler("x", a, degrees=True).as_matrix(), R_root, p_root) for f, a in keys.items()}
    f = np.array(sorted(keys), float)
    t = np.arange(25, dtype=float)
    rot = Slerp(f, Rotation.from_matrix([poses[k][0] for k in sorted(keys)]))(t)
    pos = PchipInterpolator(f, np.array([poses[k][1] for k in sorted(keys)]))(t)
    q = np.tile(q0, (25, 1))
    q[:, :3], q[:, 3:7] = pos, rot.as_quat(scalar_first=True)
    m = Motion(ch, q, FPS)
    plain = detect(m, parts=["l_hand"], ground=0.0)
    assert not any(c.first == 0 and c.last == 24 for c in plain.contacts)
    det = detect(m, parts=["l_hand"], ground=0.0, keys=list(keys))
    c, = det.contacts
    assert (c.first, c.last, c.support, c.surface) == (0, 24, True, None)
    np.testing.assert_allclose(c.world_point, grip, atol=0.01)
    assert [(s.kind, s.first, s.last) for s in det.stages] == [("bar", 0, 24)]


def test_free_flight_has_no_constraint():
    ch = preset("child")
    T = 20
    t = np.arange(T) / FPS
    q = np.tile(ch.default_q(), (T, 1))
    q[:, 1] += 0.3 + 2.5 * t - 0.5 * 9.81 * t ** 2
    q[:, 2] += 1.5 * t
    q[:, 3:7] = Rotation.from_euler("y", 3.0 * t[:, None]).as_quat(scalar_first=True)
    det = detect(Motion(ch, q, FPS), ground=0.0)
    assert det.contacts == ()
    assert [(s.kind, s.first, s.last) for s in det.stages] == [("flight", 0, T - 1)]
    assert det.transitions == []
    # spinning about the vertical keeps the COM's offset from the root level: it falls at g
    assert det.stages[0].fall == pytest.approx(-9.81, abs=1e-9)
    assert not_falling_freely(det.stages, FPS) == []


def test_a_flight_held_up_by_something_unseen_is_flagged():
    """A body carried forward 30 cm over the floor (as if on a prop nobody captured): no
    contact, so one flight, but its COM does not fall: the stage says so (fall 0, not -9.81)."""
    ch = preset("child")
    T = 20
    q = np.tile(ch.default_q(), (T, 1))
    q[:, 1] += 0.3
    q[:, 2] += 1.5 * np.arange(T) / FPS
    det = detect(Motion(ch, q, FPS), ground=0.0)
    assert [s.kind for s in det.stages] == ["flight"]
    assert det.stages[0].fall == pytest.approx(0.0, abs=1e-9)
    assert not_falling_freely(det.stages, FPS) == [det.stages[0]]
    assert det.stages[0] == Detection.from_dict(json.loads(json.dumps(det.to_dict()))).stages[0]


def lowest_point(ch, q, body=0):
    """Height of the lowest surface sample of a body at pose q."""
    import torch
    from sketchmotion.character.geometry import surface_samples
    from sketchmotion.kinematics import forward_kinematics
    fk = forward_kinematics(ch, torch.as_tensor(q[None]))
    R, p = fk.R[0].numpy(), fk.p[0].numpy()
    return float((surface_samples(ch.bodies[body]) @ R[body].T + p[body])[:, 1].min())


def test_a_foot_pausing_in_the_air_does_not_support():
    """A pointed foot at the top of a small hop: its ankle holds still for 5 frames while the
    foot wobbles about it, its lowest point 3 cm over the floor. That point is within the
    support tolerance (5 cm), but what the contact holds still (the ankle, higher up) is not:
    the hop stays one flight."""
    ch = foot_character()
    p0, R0 = np.array(ch.default_q()[:3]), np.eye(3)
    pitch = Rotation.from_euler("x", 1.0).as_matrix()             # toes down
    top = np.array([0.0, 0.0, 0.25])
    top[1] = 0.03 - lowest_point(ch, pose(ch, pitch, np.zeros(3)))  # the lowest point 3 cm up
    qs = [pose(ch, R0, p0) for _ in range(10)]                       # flat on the floor
    for k in range(1, 6):                                           # up and forward, toes turning down
        a = k / 5
        qs.append(pose(ch, Rotation.from_euler("x", a).as_matrix(), p0 + a * (top - p0)))
    for k in range(5):                                              # the pause: a wobble about the ankle
        R = Rotation.from_euler("xz", [0.15 * np.sin(k), 0.15 * np.cos(k)]).as_matrix() @ pitch
        qs.append(pose(ch, R, top))
    land = p0 + np.array([0.0, 0.0, 0.5])
    for k in range(1, 6):                                           # down and forward, flattening
        a = k / 5
        qs.append(pose(ch, Rotation.from_euler("x", 1.0 - a).as_matrix(), top + a * (land - top)))
    qs += [pose(ch, R0, land) for _ in range(10)]
    motion = Motion(ch, np.array(qs), FPS)
    assert lowest_point(ch, qs[17]) == pytest.approx(0.03, abs=0.005)
    det = detect(motion, parts=["foot"], n=4, ground=0.0)
    paused = [c for c in find(det, "foot") if c.first >= 14 and c.last <= 20]
    assert paused and not any(c.support for c in paused), find(det, "foot")
    assert [s.kind for s in det.stages] == ["ground", "flight", "ground"], det.stages
    flight = det.stages[1]
    assert flight.first <= 15 and flight.last >= 19


def test_standing_still_constrains_every_body_and_parts_filter():
    ch = preset("adult-male")
    m = Motion(ch, np.tile(ch.default_q(), (12, 1)), FPS)
    everything = detect(m, parts=list(ch.body_names))
    assert sorted({c.body for c in everything.contacts}) == sorted(ch.body_names)
    assert all(c.shape == "plane" and (c.first, c.last) == (0, 11) for c in everything.contacts)
    default = detect(m)
    assert sorted(c.body for c in default.contacts) == sorted(["l_foot", "r_foot", "l_toes", "r_toes",
                                                                "l_hand", "r_hand"])
    feet = detect(m, parts=["l_foot", "r_foot"])
    assert sorted(c.body for c in feet.contacts) == ["l_foot", "r_foot"]


def test_detection_is_plain_json_data(tmp_path):
    motion, _ = heel_toe_roll()
    det = detect(motion, parts=["foot", "toes"], n=4, e=0.005)
    det.save(tmp_path / "d.json")
    back = Detection.from_dict(json.loads((tmp_path / "d.json").read_text()))
    assert back == det
    from sketchmotion.render.scene import contact_markers
    assert len(contact_markers(det)) == len(det.contacts)
    doc = det.to_dict()
    for bad, msg in (({"format": "other"}, "not a sketchmotion detection .format 'other'"), ([], "format 'list'"),
                     ({**doc, "stages": [{"kind": "flight"}]}, "damaged detection document: KeyError")):
        with pytest.raises(DetectionError, match=msg):
            Detection.from_dict(bad)


@pytest.mark.parametrize("kwargs,msg", [
    ({"parts": ["tail"]}, "unknown body 'tail'"),
    ({"n": 1}, "n .minimal frames"),
    ({"e": 0.0}, "e .intersection tolerance"),
    ({"e": -1}, "positive"),
    ({"parts": []}, "no constrainable parts"),
])
def test_bad_parameters(kwargs, msg):
    ch = preset("adult-male")
    with pytest.raises(DetectionError, match=msg):
        detect(Motion(ch, np.tile(ch.default_q(), (5, 1)), FPS), **kwargs)


def test_bad_motions():
    ch = preset("adult-male")
    with pytest.raises(DetectionError, match="at least 2 frames"):
        detect(Motion(ch, ch.default_q()[None], FPS))
    with pytest.raises(ValueError, match="at least one frame"):
        Motion(ch, np.zeros((0, ch.n_dofs)), FPS)
    q = np.tile(ch.default_q(), (4, 1))
    q[2, 5] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        Motion(ch, q, FPS)


def test_default_parts_are_feet_toes_and_hands_with_geometry():
    """The first foot, toes and hand body of each chain; a hand that is all shape and no bone
    (DeepMimic's wrists: 8 cm spheres) counts, a zero-length helper bone does not."""
    from sketchmotion.detect import default_parts
    from sketchmotion.io.deepmimic import clip_paths, load_deepmimic
    dm = load_deepmimic(clip_paths()["jump"]).character
    assert default_parts(dm) == ["right_ankle", "right_wrist", "left_ankle", "left_wrist"]
    ch = preset("adult-male")
    assert sorted(default_parts(ch)) == sorted(b.name for b in ch.bodies if b.segment in ("foot", "toes", "hand"))
    stub = Character("stub", (Body("root", None, Joint("free"), (0, 1, 0), 10.0, (0, 0, 0), ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
                                   segment="pelvis"),
                              Body("helper", "root", Joint("ball"), (0, -0.9, 0), 0.1, (0, 0, 0),
                                   ((1e-4, 0, 0), (0, 1e-4, 0), (0, 0, 1e-4)),
                                   shapes=(Capsule((0, 0, 0), (0, 0, 0), 0.015),), segment="foot")))
    assert default_parts(stub) == []
