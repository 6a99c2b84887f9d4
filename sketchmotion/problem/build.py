"""Build the spacetime problem of a sketch (paper, section 8): constraints from detection and
keyframes, momentum terms per stage, objective terms with default weights."""
from __future__ import annotations

import numbers

from dataclasses import replace

import numpy as np
import torch

from ..detect import Detection, detect
from ..detect.geometry import spread_subset
from ..character.geometry import contact_triangle, face_points, sole_points, surface_samples
from ..kinematics import center_of_mass, forward_kinematics, motion_interval_momentum, tables
from ..errors import SketchError
from ..motion import Sketch
from .terms import (GRAVITY, BallLimit, CenterOfPressure, ContactPoint, CurveEnd, CurveShape, DofVelocity, FlightAngularMomentum,
                    FlightCOM, FlightMomentum, FlightSpin, GroundClearance, GroundMomentum, Keyframe, MassDisplacement, Problem,
                    QuaternionNorm, SegmentRotation, SketchCloseness, SlidingPoint, StaticBalance, SupportForce, across)

# The objective's weights, per unit of each term: mass displacement per kg m^2 per frame (each
# frame's pose from the sketch's, section 7), DOF velocity per rad^2 or m^2 per frame pair,
# closeness to the sketch per rad^2 or m^2 per frame, static balance per m^2, soft keyframes,
# transition and rest poses per m^2 or rad^2, curve shape per squared momentum unit, the centre
# of pressure per m^2 outside the soles (off), a body's turn per frame per squared shortfall, a
# support's push past max_reaction per squared shortfall (a fraction of the bound's square). How
# they were chosen: docs/solver-settings.md and docs/benchmarks.md. Momentum residuals carry
# scales for the solvers: M (kg) for linear momentum, 0.1 M (kg m^2) for angular momentum, so
# that they read as m/s and about m^2/s like the positional terms' metres.
DEFAULT_WEIGHTS = {"mass_displacement": 0.1, "dof_velocity": 0.5, "sketch": 0.001, "static_balance": 10.0,
                   "keyframe": 100.0, "curve_shape": 1.0, "transition": 10.0, "rest": 3.0, "pressure": 0.0,
                   "rotation": 100.0, "reaction": 100.0}
# the default weights['rest']: a motion begins and ends in the sketch's pose (see build_problem)
REST_WEIGHT = DEFAULT_WEIGHTS["rest"]
G = float(-GRAVITY[1])       # m/s^2: a body weight per kilogram (max_reaction's unit)
SWING_CLEARANCE = 0.02     # m: a foot the sketch lifts in a ground stage stays this high (_swing_margin)


# Knot times (fractions of a ground stage) of figure 6's curve. A takeoff from rest stores
# momentum late and peaks just before leaving the ground (the push of a countermovement jump
# lasts about a third of a second); a landing into rest absorbs at once and settles; a hop
# between two flights does both: absorbs at once, peaks just before the takeoff. Even thirds
# would hold the peak momentum for a takeoff's last third, a rise no planted leg can make, and
# between flights they ask the falling body to fall faster for a third of the stage: the twist
# jumps' middle stage then misses p2 < p1 by 2.6 m/s (shape penalty 17.6 of an objective of 55,
# not settled in 40 steps; with these knots 0.6 of 27.2, measured with straight steps).
KNOTS = {(True, True): (0.0, 0.07, 0.93, 1.0), (False, True): (0.0, 0.6, 0.93, 1.0),
         (True, False): (0.0, 0.07, 0.4, 1.0), (False, False): (0.0, 1 / 3, 2 / 3, 1.0)}


def segment_speeds(ch, segment_speed) -> np.ndarray | None:
    """(B,) the fastest each body of ``ch`` may turn (rad/s; inf: no bound) from ``segment_speed``
    as :func:`build_problem` takes it, or None for no bound at all."""
    if segment_speed is None:
        return None
    if isinstance(segment_speed, dict):
        known = set(ch.body_names) | {b.segment for b in ch.bodies} | {"default"}
        bad = sorted(set(segment_speed) - known)
        if bad:
            raise ValueError(f"segment_speed names {bad[0]!r}, which is neither a body of {ch.name!r} nor a "
                             f"segment kind it has (nor 'default')")
        speeds = [segment_speed.get(b.name, segment_speed.get(b.segment, segment_speed.get("default", np.inf)))
                  for b in ch.bodies]
    else:
        speeds = [segment_speed] * ch.n_bodies
    if not all(isinstance(v, numbers.Real) and not isinstance(v, bool) and v > 0 for v in speeds):
        raise ValueError(f"segment_speed must be positive numbers of rad/s, got {segment_speed!r}")
    return np.array(speeds, dtype=np.float64)


def segment_rotation_term(ch, fps: float, T: int, segment_speed=None, weight: float = 0.0) -> SegmentRotation | None:
    """The :class:`SegmentRotation` bound of :func:`segment_speeds` over every interval (the
    angle per frame capped at 170 degrees, where the row's scale still holds; soft with
    ``weight`` > 0), None without one."""
    speeds = segment_speeds(ch, segment_speed)
    if speeds is None or T < 2:
        return None
    cap = np.where(np.isfinite(speeds), np.minimum(speeds / fps, np.radians(170.0)), np.inf)
    bodies = [k for k in range(ch.n_bodies) if np.isfinite(cap[k])]
    if not bodies:
        return None
    return SegmentRotation("segment_rotation", tuple(range(T - 1)), tuple(bodies), tuple(float(cap[k]) for k in bodies),
                           weight=weight if weight > 0 else 1.0)


def heel_toe_roll(ch, detection: Detection, frames: int) -> list:
    """Support contacts with the heel-toe roll of a jump that a rigid sketch cannot show: a flat
    foot contact that ends at a takeoff (starts at a landing) while its toes stay planted ends
    ``frames`` earlier (starts later), so the foot pivots about the toe joint instead of taking
    off flat-footed with locked knees."""
    flights = [s for s in detection.stages if s.kind == "flight"]
    takeoffs, landings = {s.first - 1 for s in flights}, {s.last + 1 for s in flights}
    out = []
    for c in detection.contacts:
        if c.support and c.category == "positional" and ch.body(c.body).segment == "foot" and frames > 0:
            toes = [d for d in detection.contacts if d.support and d.category == "positional"
                    and ch.body(d.body).segment == "toes" and ch.body(d.body).parent == c.body]
            first, last = c.first, c.last
            if c.last in takeoffs and any(d.last == c.last for d in toes):
                last = c.last - frames
            if c.first in landings and any(d.first == c.first for d in toes):
                first = c.first + frames
            if last - first >= 1:
                out.append(replace(c, first=first, last=last))
            continue
        out.append(c)
    return out


def check_weights(weights: dict | None) -> None:
    """ValueError unless every weight is one of :data:`DEFAULT_WEIGHTS`' names and a finite
    number >= 0 (a misspelt name would silently leave the default; a negative one makes the
    objective unbounded)."""
    unknown = sorted(set(weights or {}) - set(DEFAULT_WEIGHTS))
    if unknown:
        raise ValueError(f"unknown objective weight {unknown[0]!r}; the weights are {', '.join(DEFAULT_WEIGHTS)}")
    bad = [(k, v) for k, v in (weights or {}).items()
           if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not np.isfinite(v) or v < 0]
    if bad:
        raise ValueError(f"weight {bad[0][0]!r} must be a finite number >= 0, got {bad[0][1]!r}")


def _pressure_term(ch, i, intervals, contacts, R, p, fps, knots, slope_in, slope_out, weight):
    """Ground stage ``i``'s soft :class:`CenterOfPressure` term: per interval, the box of the
    sole points of the bodies that support at either of its frames, posed as the sketch poses
    them (the contacts hold those bodies where the sketch has them); intervals with no support
    at either frame are left out (a touch-down's first). None when no interval has support."""
    held = [(c, ch.body_index(c.body)) for c in contacts if c.support]
    soles = {b: sole_points(ch.bodies[b]).T for _, b in held}
    kept, boxes = [], []
    for a in intervals:
        pts = [R[f, b] @ soles[b] + p[f, b][:, None] for c, b in held for f in (a, a + 1) if c.first <= f <= c.last]
        if pts:
            x = np.concatenate(pts, axis=1)
            kept.append(a)
            boxes.append((float(x[0].min()), float(x[0].max()), float(x[2].min()), float(x[2].max())))
    if not kept:
        return None
    mid = (np.asarray(intervals) + 0.5) / fps
    return CenterOfPressure(f"pressure:{i}", tuple(kept), f"ground{i}.linear", f"ground{i}.angular", tuple(boxes),
                            (float(mid[0]), float(mid[-1])), tuple(map(float, knots)), tuple(map(float, slope_in)),
                            tuple(map(float, slope_out)), weight=float(weight))


def _swing_margin(ch, b, contacts, stages, R, p, soles) -> tuple[float, ...]:
    """Per frame, how far above the floor foot or toes body ``b`` must stay: SWING_CLEARANCE on
    the frames of a ground stage where its leg (the foot and its toes) has no supporting contact
    and the sketch holds it at least twice that high (the lifted foot of a hop: without it the
    solve may rest that foot on the floor, a contact with no force); () when there is none."""
    body = ch.bodies[b]
    leg = {body.name} | {c.name for c in ch.children(body.name) if c.segment == "toes"}
    if body.segment == "toes" and body.parent is not None:
        leg.add(body.parent)
    T = len(p)
    held = np.zeros(T, bool)
    for c in contacts:
        if c.support and c.body in leg:
            held[c.first:c.last + 1] = True
    ground = np.zeros(T, bool)
    for kind, a, z in stages:
        ground[a:z + 1] = kind != "flight"
    height = (np.einsum("tj,kj->tk", R[:, b, 1], soles) + p[:, b, 1:2]).min(axis=1)
    swing = ground & ~held & (height >= 2 * SWING_CLEARANCE)
    return tuple(float(x) for x in np.where(swing, SWING_CLEARANCE, 0.0)) if swing.any() else ()


def build_problem(sketch: Sketch, detection: Detection | None = None, weights: dict | None = None,
                  roll: float = 0.1, shape: str = "soft", transition_poses: dict | None = None,
                  segment_speed=None, rigid_spin: bool = True, max_reaction: float | None = None) -> Problem:
    """The problem for a sketch: its interpolated motion, the detected contacts and stages (ground
    at y = 0), hard keyframes, flight parabola + constant angular momentum, ground momentum curves
    with their shape conditions, ground clearance of the soles, and the objective terms.
    ``roll`` (s) is the heel-toe roll at takeoffs and landings (:func:`heel_toe_roll`).
    ``transition_poses`` maps frame -> pose (n,) (section 5: from the pose prior and IK, or the
    user): the joints below the root follow it at that frame, weighted by ``weights['transition']``
    per rad^2 (the root's place and heading stay the contacts' and momentum's to decide).
    With ``weights['rest']`` > 0 (the default, :data:`REST_WEIGHT`; 0: the CLI's ``--free-ends``)
    the joints follow the sketch's pose at the first and last frame where the motion is at rest there.
    ``shape`` says whether the curves' shape conditions are 'hard' inequalities or 'soft'
    penalties (the default: with knots at fixed times the conditions can exclude every motion a
    planted foot can make, while the momentum equalities themselves stay hard).
    ``segment_speed`` (rad/s; a number, or a dict of body names or segment kinds to rad/s with
    an optional ``'default'``; None, the default: no bound) is the fastest each body may turn
    between two frames, a penalty of ``weights['rotation']`` per squared radian past it (0: a hard
    bound; :func:`segment_rotation_term`). With ``rigid_spin`` (the default) each flight frame's
    angular momentum read rigidly by central differences equals the flight's L too
    (:class:`FlightSpin`). ``max_reaction`` (body weights; None, the default: no bound) is the
    most each constrained stage's support may push between two intervals, a penalty of
    ``weights['reaction']`` per squared shortfall (0: a hard bound; :class:`SupportForce`)."""
    if shape not in ("hard", "soft"):
        raise ValueError(f"shape must be 'hard' or 'soft', got {shape!r}")
    if max_reaction is not None and (isinstance(max_reaction, bool) or not isinstance(max_reaction, numbers.Real)
                                     or not 0 < max_reaction < np.inf):
        raise ValueError(f"max_reaction is the most a support may push, a positive number of body weights (or None), "
                         f"got {max_reaction!r}")
    check_weights(weights)
    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    motion = sketch.interpolate()
    ch, fps = motion.character, motion.fps
    if detection is None:
        detection = detect(motion, parts=list(sketch.parts) or None, ground=0.0,
                           keys=[k.frame for k in sketch.keyframes])
    bars = _bars(sketch, detection)
    contacts = heel_toe_roll(ch, detection, int(round(roll * fps)))
    lo, hi = ch.dof_bounds()
    quat = tables(ch).quat_cols.numpy().reshape(-1)
    lo[quat], hi[quat] = -np.inf, np.inf      # |q| = 1 is a constraint; +-1 bounds would pin w = 1
    pb = Problem(ch, fps, motion.q.copy(), lo, hi,
                 stages=[(s.kind, s.first, s.last) for s in detection.stages])
    # keyframes: every value a keyframe sets, quaternions as the interpolated (sign-continuous) ones
    for k in sketch.keyframes:
        dofs, vals = [], []
        for name, v in k.values.items():
            if name.endswith(":quat"):
                b = name[:-5]
                s = ch.dof_index(f"{b}:qw")
                dofs += list(range(s, s + 4))
                vals += list(motion.q[k.frame, s:s + 4])
            else:
                dofs.append(ch.dof_index(name))
                vals.append(float(v))
        term = Keyframe(f"keyframe:{k.frame}", (k.frame,) * len(dofs), tuple(dofs), tuple(vals), hard=k.hard,
                        weight=1.0 if k.hard else w["keyframe"])
        (pb.equalities if k.hard else pb.objectives).append(term)
    # positional contacts that support the body: their points stay where the sketch put them
    with torch.no_grad():
        fk = forward_kinematics(ch, motion.tensor())
        mom = motion_interval_momentum(ch, motion.tensor(), fps)
    R, p = fk.R.numpy(), fk.p.numpy()
    slides = [c for c in contacts if c.category == "sliding" and c.support]
    for c in contacts:
        if c.category == "sliding" and c.support:
            # a body whose parent slides over the same frames follows it (the toes of a gliding
            # foot): its own rows would repeat the parent's where both lie flat
            parent = ch.body(c.body).parent
            if not any(d.body == parent and d.first <= c.first and c.last <= d.last for d in slides):
                pb.equalities += _sliding_terms(ch, c)
            continue
        if c.category != "positional" or not c.support:
            continue
        b = ch.body_index(c.body)
        for k, x in enumerate(contact_local_points(ch, c, R[c.first, b], bars.get((c.body, c.first)))):
            world = R[c.first, b] @ x + p[c.first, b]
            if c.surface is not None:   # on its surface, not a hair below it (clearance holds too)
                world[1] = max(world[1], c.surface)
            pb.equalities.append(ContactPoint(f"contact:{c.body}:{c.first}:{k}", b, tuple(map(float, x)),
                                              tuple(map(float, world)), tuple(range(c.first, c.last + 1))))
    # momentum per stage (section 6), over the intervals between neighbouring frames (interval t:
    # frames t, t + 1); the intervals that span a take-off or touch-down belong to the flight
    # and to the ground stage next to it (C1 continuity); between two constrained stages, to the
    # first
    M, T = ch.total_mass, motion.n_frames
    st = detection.stages
    rest = _at_rest(mom, M)
    for i, s in enumerate(st):
        frames = tuple(range(s.first, s.last + 1))
        if s.kind == "flight":
            add_flight_terms(pb, i, s.first, s.last, rigid_spin)
        elif len(frames) >= 4:
            flight_in = i > 0 and st[i - 1].kind == "flight"
            flight_out = i + 1 < len(st) and st[i + 1].kind == "flight"
            intervals = tuple(range(s.first - 1 if flight_in else s.first,
                                    s.last + 1 if i + 1 < len(st) else s.last))
            knots = KNOTS[(flight_in, flight_out)]
            for qty, slope in (("linear", M * GRAVITY), ("angular", np.zeros(3))):
                name = pb.add_param(f"ground{i}.{qty}", 12)
                momentum = GroundMomentum(f"ground_{qty}:{i}", intervals, qty, name,
                                          tuple(map(float, slope if flight_in else np.zeros(3))),
                                          tuple(map(float, slope if flight_out else np.zeros(3))),
                                          scale=M if qty == "linear" else 0.1 * M, knots=knots)
                pb.equalities.append(momentum)
                if qty == "linear" and max_reaction is not None:
                    force = SupportForce(f"support_force:{i}", momentum, M, float(max_reaction) * G, weight=w["reaction"])
                    (pb.objectives if w["reaction"] > 0 else pb.inequalities).append(force)
                # the motion's first and last stages on the ground: at rest there where the sketch is
                for end, at in (("first", i == 0 and rest[0]), ("last", i == len(st) - 1 and rest[1])):
                    if at:
                        pb.equalities.append(CurveEnd(f"at_rest:{i}:{qty}:{end}", name, end,
                                                      scale=M if qty == "linear" else 0.1 * M))
                if flight_in or flight_out:
                    term = CurveShape(f"curve_shape:{i}:{qty}", name, scale=M if qty == "linear" else 0.1 * M,
                                      weight=w["curve_shape"])
                    (pb.inequalities if shape == "hard" else pb.objectives).append(term)
            if w["pressure"] > 0:              # off by default: see DEFAULT_WEIGHTS
                cop = _pressure_term(ch, i, intervals, contacts, R, p, fps, knots, M * GRAVITY if flight_in else np.zeros(3),
                                     M * GRAVITY if flight_out else np.zeros(3), w["pressure"])
                if cop is not None:
                    pb.objectives.append(cop)
    pb.equalities.append(QuaternionNorm("quaternion_norm"))
    cols, limits = ch.ball_limits()
    if len(cols):
        pb.inequalities.append(BallLimit("ball_limit", tuple(map(int, cols)), tuple(map(float, limits))))
    joint_dofs = [d for d in range(ch.n_dofs) if d >= ch.q_start[1]] if ch.n_bodies > 1 else []
    # the sketch's pose where the motion begins and ends at rest (weights['rest'] per rad^2): it
    # settles the ends (the broad jump's last frame: knees 2 deg, 18 without); stiffer pins
    # cost figure 6's dip (the takeoff's sagittal p1 - p2: 5.0 kg m^2/s without, 3.3 at 3, 0.2
    # at 10).
    for i, f, still in ((0, 0, rest[0]), (len(st) - 1, T - 1, rest[1])):
        if still and st[i].kind != "flight" and st[i].last - st[i].first >= 3 and w["rest"] > 0:
            pb.objectives.append(Keyframe(f"rest:{f}", (f,) * len(joint_dofs), tuple(joint_dofs),
                                          tuple(float(motion.q[f, d]) for d in joint_dofs), hard=False,
                                          weight=w["rest"]))
    for f, pose in sorted((transition_poses or {}).items()):
        pose = np.asarray(pose, dtype=np.float64)
        if not 0 <= int(f) < motion.n_frames or pose.shape != (ch.n_dofs,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"transition pose at frame {f}: need a frame in 0..{motion.n_frames - 1} and "
                             f"{ch.n_dofs} finite numbers")
        pose = pose.copy()
        for cols in tables(ch).quat_cols.numpy():         # the sign nearest the sketch's quaternion
            if pose[cols] @ motion.q[int(f), cols] < 0:
                pose[cols] = -pose[cols]
        pb.objectives.append(Keyframe(f"transition:{int(f)}", (int(f),) * len(joint_dofs), tuple(joint_dofs),
                                      tuple(float(pose[d]) for d in joint_dofs), hard=False,
                                      weight=w["transition"]))
    rotation = segment_rotation_term(ch, fps, T, segment_speed, w["rotation"])
    if rotation is not None:           # soft by default: as a hard bound the solves crawl along it
        (pb.objectives if w["rotation"] > 0 else pb.inequalities).append(rotation)
    # clearance of every part that can touch the floor: the feet's soles (with their swing
    # margin), any other part's spread surface samples
    for name in dict.fromkeys(ch.bodies_of("foot", "toes") + list(detection.params.get("parts") or ())):
        b = ch.body_index(name)
        if ch.bodies[b].segment in ("foot", "toes"):
            pts = sole_points(ch.bodies[b])
            margin = _swing_margin(ch, b, contacts, pb.stages, R, p, pts)
        else:
            pts, margin = spread_subset(surface_samples(ch.bodies[b]), 8), ()
        pb.inequalities.append(GroundClearance(f"clearance:{name}", b, tuple(tuple(map(float, x)) for x in pts),
                                               margin=margin))
    # objective (section 7)
    all_dofs = tuple(range(ch.n_dofs))
    pb.objectives += [MassDisplacement("mass_displacement", w["mass_displacement"]),
                      DofVelocity("dof_velocity", w["dof_velocity"], all_dofs),
                      SketchCloseness("sketch", w["sketch"], all_dofs)]
    for i, s in enumerate(st):
        if s.kind != "flight" and ((i == 0 and rest[0]) or (i == len(st) - 1 and rest[1])):   # standing still
            sup = [c.world_point for c in detection.contacts if c.support and c.first <= s.first <= c.last]
            if sup:
                centre = np.mean(sup, axis=0)
                pb.objectives.append(StaticBalance(f"static_balance:{i}", w["static_balance"],
                                                   tuple(range(s.first, s.last + 1)), tuple(map(float, centre))))
    pb.initial_params = initial_params(pb, center_of_mass(ch, motion.tensor()).numpy(), mom)
    return pb


def contact_local_points(ch, c, R_first: np.ndarray, bar=None) -> np.ndarray:
    """The body points (k, 3) that hold positional contact ``c``: two points on its line, free
    to turn about it (a grip: along ``bar``'s direction, ``R_first`` the body's world rotation
    at the contact's first frame); a sole's triangle or another part's resting face; else its point."""
    body = ch.body(c.body)
    if bar is not None or c.shape == "line":
        a = R_first.T @ np.asarray(bar.direction) if bar is not None else np.asarray(c.local_axis)
        return np.asarray(c.local_point) + np.outer([-0.04, 0.04], a)
    if c.shape == "plane":
        return contact_triangle(sole_points(body) if body.segment in ("foot", "toes")
                                else face_points(body, c.local_point, c.local_axis))
    return np.asarray(c.local_point)[None]


def add_flight_terms(pb: Problem, i: int, first: int, last: int, rigid_spin: bool = True) -> None:
    """Flight stage ``i`` over frames ``first..last`` (eq. 8): the COM on a parabola under
    gravity, C1 with the intervals either side, constant angular momentum over its intervals and,
    with ``rigid_spin``, read rigidly at each inner frame too (:class:`FlightSpin`)."""
    M, T = pb.character.total_mass, pb.n_frames
    frames = tuple(range(first, last + 1))
    com = pb.add_param(f"flight{i}.com", 6)
    pb.equalities.append(FlightCOM(f"flight_com:{i}", frames, com))
    ends = tuple(k for k in (first - 1, last) if 0 <= k < T - 1)
    if ends:
        pb.equalities.append(FlightMomentum(f"flight_momentum:{i}", ends, first, com, scale=M))
    spans = tuple(range(max(first - 1, 0), min(last, T - 2) + 1))
    pb.equalities.append(FlightAngularMomentum(f"flight_angmom:{i}", spans, pb.add_param(f"flight{i}.L", 3),
                                               scale=0.1 * M))
    inner = tuple(f for f in frames if 0 < f < T - 1)
    if rigid_spin and inner:
        # a tenth of the angular momentum's unit: its rows are differences of two readings,
        # small with small gradients, and at 0.1 M the final projection took 21 steps
        pb.equalities.append(FlightSpin(f"flight_spin:{i}", inner, scale=0.01 * M))


def _bars(sketch, detection) -> dict:
    """(hand, first frame) of each grip -> the :class:`~sketchmotion.detect.Bar` it holds;
    SketchError for a bar stage gripped by one hand (a hang needs both: which hand rotates
    about which line is otherwise the solver's guess)."""
    out = {}
    for bar in detection.environment.bars:
        if len(bar.bodies) < 2:
            raise SketchError(f"sketch {sketch.name!r}: the bar stage over frames {bar.first}..{bar.last} is gripped "
                              f"by {bar.bodies[0]!r} alone; a hanging stage needs both hands on the bar (key both "
                              "hands at one place at the start and the end of the hang)")
        out.update({(body, first): bar for body, first, _ in bar.contacts})
    return out


# a motion begins (ends) at rest where the sketch's COM moves slower than this (m/s) and its
# angular momentum is under 0.1 M times it over its first (last) interval
REST_SPEED = 0.05


def _at_rest(mom, M: float) -> tuple[bool, bool]:
    """Whether the sketch is at rest over its first and its last interval."""
    P, L = mom.linear.numpy(), mom.angular.numpy()
    still = lambda k: bool(np.linalg.norm(P[k]) < M * REST_SPEED and np.linalg.norm(L[k]) < 0.1 * M * REST_SPEED)  # noqa: E731
    return (still(0), still(-1)) if len(P) else (True, True)


def _sliding_term(ch, c) -> SlidingPoint:
    """The :class:`SlidingPoint` of a detected sliding contact: its point on the world line or
    plane the detection fitted (on its surface, not a hair below it); SketchError for a line or
    plane without a usable axis."""
    try:
        normals = across(c.world_axis, c.shape)
    except ValueError as e:
        raise SketchError(f"sliding contact of {c.body!r} over frames {c.first}..{c.last}: {e}") from None
    origin = np.asarray(c.world_point, dtype=np.float64)
    origin[1] = max(origin[1], c.surface or 0.0)
    return SlidingPoint(f"sliding:{c.body}:{c.first}", ch.body_index(c.body), tuple(map(float, c.local_point)),
                        tuple(map(float, origin)), normals, tuple(range(c.first, c.last + 1)))


def _sliding_terms(ch, c) -> list:
    """A sliding support as the problem holds it: the body's sole flat on its surface (its
    contact triangle on the plane y = surface, as a planted foot's) and, on a line, the detected
    point kept from drifting across it (the horizontal normal's row). Held by one point alone, the sole
    could pitch and roll about it, its other points kept up by their clearance rows only: the
    skater's final projection then took 197 steps instead of 6."""
    term = _sliding_term(ch, c)
    b = ch.bodies[term.body]
    sole = contact_triangle(sole_points(b))
    frames = term.frames
    out = [SlidingPoint(f"sliding:{c.body}:{c.first}:{k}", term.body, tuple(map(float, x)),
                        (0.0, c.surface or 0.0, 0.0), ((0.0, 1.0, 0.0),), frames) for k, x in enumerate(sole)]
    if c.shape == "line":
        out.append(replace(term, normals=term.normals[1:]))        # the first normal is the vertical one
    return out


def initial_params(pb: Problem, C: np.ndarray, mom) -> np.ndarray:
    """Parameters fitted to the sketch's COM C (T, 3) and :func:`interval_momentum` ``mom``:
    flight parabola by least squares, mean angular momentum, curve knots sampled from the
    sketch's momentum."""
    x = np.zeros(pb.n_params)
    P, L = mom.linear.numpy(), mom.angular.numpy()
    for t in pb.equalities:
        if isinstance(t, FlightCOM):
            f = np.asarray(t.frames)
            tau = (f - f[0]) / pb.fps
            A = np.stack([np.ones_like(tau), tau], axis=1)
            rhs = C[f] - 0.5 * GRAVITY * tau[:, None] ** 2
            sol = np.linalg.lstsq(A, rhs, rcond=None)[0]              # rows: c0, v0
            off, _ = pb.params[t.param]
            x[off:off + 6] = sol.reshape(-1)
        elif isinstance(t, FlightAngularMomentum):
            off, _ = pb.params[t.param]
            x[off:off + 3] = L[list(t.intervals)].mean(axis=0)
        elif isinstance(t, GroundMomentum):
            f = np.asarray(t.intervals)
            val = P if t.quantity == "linear" else L
            knots = [f[0] + round(k * (f[-1] - f[0]) / 3) for k in range(4)]
            off, _ = pb.params[t.param]
            x[off:off + 12] = val[knots].reshape(-1)
    return x
