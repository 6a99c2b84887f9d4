"""The sparse sketch an animator would have drawn of a captured clip, on a preset character.

``keys='root'`` (the paper's broad jump): the root's translation at each takeoff (the last
ground frame before a flight), peak (the flight's highest root) and landing (the first ground
frame after it), and its heading there when the clip turns by more than :data:`TURN_DEG` over
the window. ``keys=N``: N full poses evenly spread over the window, each carried to the preset
by its segments' orientations (:func:`~sketchmotion.retarget.retarget_pose`).

Positions are carried by stance: measured from the clip's floor, scaled by the ratio of the two
characters' standing COM heights (each above its default pose's lowest point), and turned about
y so that the clip's heading at the first key is the preset's. Takeoff and landing keys hold
the root no higher than the preset stands, so the sketch's default legs reach the floor there
(the flight is the frames between them, as in the clip).
"""
from __future__ import annotations

import numpy as np

from ..character import resolve_character
from ..detect.detector import default_parts
from ..detect.fall import free_flights_only
from ..errors import SketchmotionError
from ..kinematics.chunked import com_path
from ..motion import Keyframe, Sketch
from ..retarget import _world, _yaw, retarget_pose, standing_pose
from ..rotations_numpy import matrix_to_quat
from ..transitions import facing
from .clip import pose_values, resample

TURN_DEG = 15.0            # a window turning less than this keys no heading (a straight jump)
BEFORE, AFTER = 0.8, 0.6   # s of the clip kept before the first takeoff and after the last landing
LIFT = 0.02                # m: a root-keyed flight's peak at least this above standing (the legs leave the floor)


def clip_detection(motion, detection=None):
    """``detection`` (default: :func:`~sketchmotion.detect.detect` with the floor found) once the
    clip is fit to sketch from: SketchmotionError naming the clip when its skeleton has no legs
    to stand on (no thigh, shank or foot among the joints mapped to de Leva segments) or when
    nothing in it rests on a floor."""
    from ..detect import detect

    ch = motion.character
    missing = [seg for seg in ("thigh", "shank", "foot") if not ch.bodies_of(seg)]
    if missing:
        raise SketchmotionError(f"clip {motion.name!r}: no joint of its skeleton maps to {', '.join(missing)} "
                                f"(joints: {', '.join(ch.body_names[:12])}{' ...' if ch.n_bodies > 12 else ''}), so it "
                                "has no stance to measure or carry; name the leg joints as CMU, SFU, Bandai or "
                                "Character Creator do (UpLeg/Thigh, Leg/Knee/Calf, Foot/Ankle)")
    detection = detection if detection is not None else detect(motion, ground="auto")
    if detection.params.get("ground") is None or not any(c.support for c in detection.contacts):
        raise SketchmotionError(f"clip {motion.name!r}: nothing in it rests on a floor (no part held still within "
                                f"{detection.params.get('e_used', 0.01):g} m of the lowest point), so there is no "
                                "ground to take off from or to stand on")
    return detection


def standing_com_height(ch) -> float:
    """The COM's height above the lowest surface point of ``ch`` standing
    (:func:`~sketchmotion.retarget.standing_pose`), m."""
    from ..character.geometry import surface_samples

    q = standing_pose(ch)
    R, p = _world(ch, q)
    lows = [float(((R[i] @ s.T).T[:, 1] + p[i, 1]).min()) for i, b in enumerate(ch.bodies)
            if len(s := surface_samples(b))]
    return float(com_path(ch, q[None])[0, 1]) - min(lows)


def free_flights(motion, detection) -> list:
    """The clip's flights of at least 0.1 s whose COM falls at g (the physics arbiter)."""
    stages = free_flights_only(detection)[0].stages
    return [s for s in stages if s.kind == "flight" and (s.last - s.first + 1) / motion.fps >= 0.1]


def clip_window(motion, detection=None, flight: int = 0, flights: int = 1) -> tuple[int, int, list]:
    """(first, last, flights): clip frames from :data:`BEFORE` s before flight ``flight``'s
    takeoff to :data:`AFTER` s after the landing of the ``flights``-th flight from it (within the
    clip and the ground stages either side of them), and those flights. SketchmotionError naming the clip when it has too few."""
    found = free_flights(motion, detection)
    if flight < 0 or flights < 1 or flight + flights > len(found):
        raise SketchmotionError(f"clip {motion.name!r}: asked for flights {flight}..{flight + flights - 1}, "
                                f"but it has {len(found)} flight(s) of 0.1 s or more whose COM falls at g")
    chosen = found[flight:flight + flights]
    # within the ground stages either side: no other flight enters the window half-keyed
    flights_all = [s for s in free_flights_only(detection)[0].stages if s.kind == "flight"]
    prev = [s.last for s in flights_all if s.last < chosen[0].first]
    nxt = [s.first for s in flights_all if s.first > chosen[-1].last]
    first = max(0, chosen[0].first - int(round(BEFORE * motion.fps)), prev[-1] + 1 if prev else 0)
    last = min(motion.n_frames - 1, chosen[-1].last + int(round(AFTER * motion.fps)), nxt[0] - 1 if nxt else motion.n_frames)
    return first, last, chosen


def sketch_from_clip(motion, detection=None, character="adult-male", keys="root", *, frames=None,
                     fps: float = 30.0, flight: int = 0, flights: int = 1) -> Sketch:
    """A sketch of ``motion`` (a captured clip; ``detection`` its contacts, found with the floor
    at its height; default: :func:`clip_detection`) for ``character`` (a preset name or
    Character); ``keys`` 'root' or a number of full-pose keys (see the module docstring). ``frames`` (first, last) sets the window in
    clip frames; by default it is :func:`clip_window` about flights ``flight`` onwards."""
    dst = resolve_character(character)
    detection = clip_detection(motion, detection)
    floor = detection.params["ground"]
    if frames is None:
        first, last, chosen = clip_window(motion, detection, flight, flights)
    else:
        first, last = (int(x) for x in frames)
        chosen = [s for s in free_flights(motion, detection) if s.first >= first and s.last <= last]
    if not (keys == "root" or (isinstance(keys, (int, np.integer)) and not isinstance(keys, bool) and keys >= 2)):
        raise SketchmotionError(f"keys must be 'root' or a number of full-pose keys of at least 2, got {keys!r}")
    win = resample(motion, fps, first, last)
    n = win.n_frames
    src = motion.character
    scale = standing_com_height(dst) / standing_com_height(src)
    head = facing(src, win.q)
    root = win.q[:, :3] - [0.0, floor, 0.0]
    if keys == "root":
        if not chosen:
            raise SketchmotionError(f"clip {motion.name!r} frames {first}..{last}: no flight to key the root "
                                    "at (keys='root' keys takeoffs, peaks and landings); use full-pose keys")
        y = root[:, 1]
        marks = []                                            # (sketch frame, is the flight's peak)
        for s in chosen:
            a, b = _flight_keys(s, first, motion.fps, fps)
            peak = a + 1 + int(np.argmax(y[a + 1:b]))
            marks += [(a, False), (peak, True), (b, False)]
        frames_ = sorted({f: p for f, p in marks if 0 <= f < n}.items())
        lowest = min(((y[f] * scale, f) for f, p in frames_ if p), default=(np.inf, -1))
        if lowest[0] < float(dst.default_q()[1]) + LIFT:
            raise SketchmotionError(
                f"clip {motion.name!r} frames {first}..{last}: at the peak of its flight (sketch frame {lowest[1]}) the "
                f"root is {lowest[0]:.3f} m high on {dst.name}, less than {LIFT * 100:.0f} cm above its standing "
                f"{float(dst.default_q()[1]):.3f} m: the performer's legs make this flight (a leap, a jog), so root keys "
                "alone give the sketch no flight; use full-pose keys (keys=N, --keys N)")
    else:
        frames_ = [(int(f), False) for f in np.unique(np.linspace(0, n - 1, int(keys)).round())]
    ref = frames_[0][0]
    Y = _yaw(head[ref], facing(dst, dst.default_q()[None])[0])   # the clip's heading onto the preset's
    turns = np.degrees(np.arccos(np.clip(head @ head[ref], -1, 1))).max() > TURN_DEG
    stand = float(dst.default_q()[1])
    forward = facing(dst, dst.default_q()[None])[0]
    R0 = _world(dst, dst.default_q())[0][0]                  # the preset root's own rotation
    kfs = []
    for f, peak in frames_:
        d = Y @ (root[f] - root[ref])
        pos = np.array([d[0] * scale, root[f, 1] * scale, d[2] * scale])
        yaw = _yaw(forward, Y @ head[f])
        quat = tuple(float(x) for x in matrix_to_quat(yaw @ R0))
        if keys == "root":
            if not peak:
                pos[1] = min(pos[1], stand)
            values = dict(zip(dst.dof_names[:3], map(float, pos)))
            if turns:
                values[f"{dst.bodies[0].name}:quat"] = quat
        else:
            q_ref = dst.default_q()
            q_ref[:3], q_ref[3:7] = pos, quat
            pose = retarget_pose(src, win.q[f], dst, q_ref)
            pose[:3] = pos
            values = pose_values(dst, pose)
        kfs.append(Keyframe(f, values))
    parts = tuple(b for b in default_parts(dst) if dst.body(b).segment in ("foot", "toes"))
    return Sketch(dst, n, fps, tuple(kfs), f"{motion.name}-{first}-{last}", parts,
                  character_ref=character if isinstance(character, str) else None)


def _flight_keys(s, first: int, clip_fps: float, fps: float) -> tuple[int, int]:
    """(takeoff, landing) sketch frames about clip flight ``s`` (clip frames, the window from
    ``first``): as many frames in flight as the clip's flight lasts, rounded, centred where it is
    (a frame's flight spans the half-frames either side of it)."""
    length = max(1, int(round((s.last - s.first + 1) * fps / clip_fps)))
    centre = ((s.first + s.last) / 2 - first) * fps / clip_fps
    a = int(np.floor(centre - (length - 1) / 2 + 0.5))
    return a - 1, a + length
