"""A captured clip made physical: the capture is its own sketch.

Every frame of the clip is a soft key: the objective is the mass displacement (kg m^2) of each
frame's pose from the captured one plus a small closeness of every DOF to its captured value
(section 7's terms, measured from the capture). The constraints are the clip's own:

- its supporting contacts, one per leg at a time (:func:`capture_contacts`), each held where
  the performer held it: its points at the rigid placement nearest their mean captured
  positions over the contact, at their captured height (no foot skate);
- its flights whose COM falls at g (:func:`~sketchmotion.detect.fall.free_flights_only`): the
  COM on a parabola under gravity and the angular momentum constant, read between frames too
  (the synthesis terms, :func:`~sketchmotion.problem.build.add_flight_terms`).

Ground stages carry no momentum curves: the performer's own push is the evidence, not figure
6's shape. No joint limits or clearance rows either: the capture's range is the performer's,
and its rigs' soles lie millimetres (Bandai, CMU) to centimetres (Character Creator) below the
detected floor where they stand, which a clearance row would fix by turning the feet.

The problem is separable: without a DOF-velocity term the only terms coupling frames are the
flights' (over each flight and the frame either side), so the clip is solved in windows cut
in the middle of ground stages (:func:`windows`), exactly the same problem as one solve and
linear in the clip's length. The light joints of a rig (:func:`~.clip.reduced`) stay as
captured. The cleaned clip is written on the clip's skeleton and names, in its length unit.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from tqdm.auto import tqdm

from ..detect.fall import com_heights, fitted_fall, free_flights_only
from ..errors import SketchmotionError
from ..kinematics import center_of_mass, motion_interval_momentum, tables
from ..kinematics.between import between_frames
from ..kinematics.chunked import world_states
from ..motion import Motion
from ..problem.build import add_flight_terms, contact_local_points, initial_params
from ..problem.terms import ContactPoint, CorrectionVelocity, MassDisplacement, Problem, QuaternionNorm, SketchCloseness
from .clip import reduced, resample
from .sketch_from import clip_detection

MIN_CONTACT = 0.1          # s: a captured contact shorter than this is the foot's flicker, not a stance
WINDOW = 90                # frames per solve at most, where ground stages allow the cut
# per kg m^2 and per rad^2 (or m^2) per frame, and per rad^2 (m^2) of a frame-to-frame change
# of the correction (off: on CMU 05_13's jete, weights 1, 10, 100, 1000 took the largest jump of
# a joint's correction between two frames from 4.39 cm to 4.34, 3.95, 3.76, 4.38 and the joints'
# RMS from 0.58 cm to 0.60, 0.64, 0.79, 1.35; it also couples the windows, whose cuts are then
# no longer exact)
WEIGHTS = {"mass_displacement": 1.0, "sketch": 0.01, "correction_velocity": 0.0}


@dataclass
class Cleaned:
    """The result of :func:`clean_clip`: ``motion`` on the clip's whole skeleton at the solve's
    frame rate; ``reduced`` the solved motion of the reduced character and ``capture`` its
    captured poses; ``contacts`` and ``stages`` what was enforced; ``report`` (see
    :func:`clean_report`); ``solves`` the solver's report per window."""

    motion: Motion
    reduced: Motion
    capture: Motion
    contacts: list
    stages: list
    solves: list
    report: dict = field(default_factory=dict)

    @property
    def statuses(self) -> list[str]:
        return [r.status for r in self.solves]


def _legs(ch) -> dict:
    """Body name -> its leg (the foot's name) for every foot and the toes below it."""
    out = {}
    for f in ch.bodies_of("foot"):
        out[f] = f
        for t in ch.bodies_of("toes"):
            if ch.body(t).parent == f:
                out[t] = f
    return out


def capture_contacts(ch, detection, min_frames: int) -> list:
    """The detection's supporting positional contacts as a clean enforces them: none shorter
    than ``min_frames``, and one per leg at a time. A captured foot rolls heel to toe and its
    detector flickers between the foot's and the toes' contacts every frame or two, sharing
    boundary frames whose two anchors disagree by millimetres; where a foot and its toes overlap,
    the foot (a sole, which holds the leg fully) keeps the frames and the toes keep the rest."""
    legs = _legs(ch)
    keep = [c for c in detection.contacts if c.support and c.category == "positional"
            and c.last - c.first + 1 >= min_frames]
    out = [c for c in keep if c.body not in legs]
    for leg in dict.fromkeys(legs.values()):
        mine = sorted((c for c in keep if legs.get(c.body) == leg), key=lambda c: (ch.body(c.body).segment != "foot", c.first))
        taken = np.zeros(detection.n_frames, bool)
        for c in mine:                      # feet first, then the toes in what the feet leave
            free = ~taken[c.first:c.last + 1]
            for run in _runs(free):
                a, b = c.first + run[0], c.first + run[1]
                if b - a + 1 >= min_frames:
                    out.append(replace(c, first=a, last=b))
                    taken[a:b + 1] = True
    return sorted(out, key=lambda c: (c.first, c.body))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) of each run of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def windows(T: int, stages, size: int = WINDOW) -> list[tuple[int, int]]:
    """(first, last) frames of each solve: at most ``size`` frames each, cut between two frames
    that no flight's terms join (a flight's frames and the frame either side, which its momentum
    terms read); a window grows past ``size`` only to hold a whole flight, or the last few frames."""
    joined = np.zeros(max(T - 1, 0), bool)              # joined[f]: frames f and f + 1 share a term
    for s in stages:
        if s.kind == "flight":
            joined[max(s.first - 2, 0):min(s.last + 2, T - 1)] = True
    out, start = [], 0
    while start < T:
        end = min(start + size - 1, T - 1)
        while start < end < T - 1 and joined[end]:
            end -= 1
        if end == start and end < T - 1 and joined[end]:        # a flight longer than the window
            end = start + int(np.argmin(joined[start:])) if not joined[start:].all() else T - 1
        out.append((start, end))
        start = end + 1
    if len(out) > 1 and out[-1][1] - out[-1][0] < 3:        # no sliver of a window at the end
        out[-2:] = [(out[-2][0], out[-1][1])]
    return out


def holds(capture: Motion, contacts) -> list[tuple]:
    """(contact, body points (k, 3), world anchors (k, 3)) of each contact: its points at the
    rigid placement nearest their mean captured positions (:func:`rigid_mean`), at the height
    the performer held them. Not raised onto the detected floor: a Character Creator retarget
    holds a stance 4.7 cm below it, and raising that foot for its stance alone made the legs
    jump 8 cm at the stance's first frame. Anchored on the whole clip before it is cut into
    windows, so a contact that spans a cut holds one place."""
    R, p = world_states(capture.character, capture.q)
    return [(c, pts, rigid_mean(pts, at)) for c in contacts for pts, at in [_contact_path(capture.character, c, R, p)]]


def _contact_path(ch, c, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(body points (k, 3), their world positions (F, k, 3) over the contact's frames) of contact
    ``c`` in the motion whose world states are R (T, B, 3, 3), p (T, B, 3)."""
    b = ch.body_index(c.body)
    pts = contact_local_points(ch, c, R[c.first, b])
    return pts, np.einsum("tij,kj->tki", R[c.first:c.last + 1, b], pts) + p[c.first:c.last + 1, b, None]


def clean_problem(capture: Motion, held, stages, weights: dict | None = None) -> Problem:
    """The problem of cleaning ``capture`` (frames of the reduced character) with the contacts
    ``held`` (:func:`holds`) and ``stages`` counted in its frames (see the module docstring)."""
    w = {**WEIGHTS, **(weights or {})}
    ch, fps, q = capture.character, capture.fps, capture.q
    inf = np.full(ch.n_dofs, np.inf)
    pb = Problem(ch, fps, q.copy(), -inf, inf.copy(), stages=[(s.kind, s.first, s.last) for s in stages])
    for c, pts, anchor in held:
        b = ch.body_index(c.body)
        for k, (x, world) in enumerate(zip(pts, anchor)):
            pb.equalities.append(ContactPoint(f"contact:{c.body}:{c.first}:{k}", b, tuple(map(float, x)),
                                              tuple(map(float, world)), tuple(range(c.first, c.last + 1))))
    for i, s in enumerate(stages):
        if s.kind == "flight":
            add_flight_terms(pb, i, s.first, s.last)
    pb.equalities.append(QuaternionNorm("quaternion_norm"))
    pb.objectives += [MassDisplacement("mass_displacement", w["mass_displacement"]),
                      SketchCloseness("sketch", w["sketch"], tuple(range(ch.n_dofs)))]
    if w["correction_velocity"] > 0 and capture.n_frames > 1:
        pb.objectives.append(CorrectionVelocity("correction_velocity", w["correction_velocity"], tuple(range(ch.n_dofs))))
    qt = torch.tensor(q)
    with torch.no_grad():
        pb.initial_params = initial_params(pb, center_of_mass(ch, qt).numpy(), motion_interval_momentum(ch, qt, fps))
    return pb


def rigid_mean(local: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The placement (k, 3) of body points ``local`` (k, 3) nearest their mean captured positions
    over frames ``at`` (F, k, 3), as one rigid body (Kabsch): the mean of a turning triangle's
    corners is a smaller triangle, which no pose of the foot can reach."""
    mean = at.mean(axis=0)
    if len(local) < 2:
        return mean
    a, b = local - local.mean(axis=0), mean - mean.mean(axis=0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(U @ Vt))
    Rm = (U @ np.diag([1.0, 1.0, d]) @ Vt).T
    return (Rm @ a.T).T + mean.mean(axis=0)


def _cut(items, a: int, b: int) -> list:
    """Stages overlapping frames a..b, cut to them and counted from a."""
    return [replace(x, first=max(x.first, a) - a, last=min(x.last, b) - a) for x in items if x.last >= a and x.first <= b]


def window_problem(capture: Motion, held, stages, a: int, b: int, weights: dict | None = None) -> Problem:
    """:func:`clean_problem` of frames a..b of ``capture``, with the contacts ``held`` over the
    whole clip (:func:`holds`) and its ``stages`` cut to the window."""
    cut = [(c2, pts, anchor) for c, pts, anchor in held for c2 in _cut([c], a, b)]
    return clean_problem(Motion(capture.character, capture.q[a:b + 1], capture.fps, capture.name), cut,
                         _cut(stages, a, b), weights)


def clean_clip(motion: Motion, *, fps: float = 30.0, frames=None, weights: dict | None = None,
               options=None, progress: bool = False) -> Cleaned:
    """``motion`` (a captured clip, read by :func:`~sketchmotion.io.load_bvh`) made physical over
    its clip frames ``frames`` (first, last; default all) at ``fps``: see the module docstring.
    SketchmotionError naming the clip when it has no legs or nothing rests on a floor."""
    from ..solve import SolveOptions, solve

    if not (np.isfinite(fps) and 0 < fps <= motion.fps):
        raise SketchmotionError(f"clip {motion.name!r}: fps must be above 0 and at most the clip's {motion.fps:g}, got {fps}")
    first, last = (0, motion.n_frames - 1) if frames is None else (int(frames[0]), int(frames[1]))
    full = resample(motion, fps, first, last)
    ch, cols = reduced(motion.character)
    capture = Motion(ch, full.q[:, cols], fps, motion.name)
    detection = clip_detection(capture)
    stages = list(free_flights_only(detection)[0].stages)
    contacts = capture_contacts(ch, detection, max(2, int(round(MIN_CONTACT * fps))))
    held = holds(capture, contacts)
    q = capture.q.copy()
    options = options or SolveOptions(progress=False)
    reports = []
    spans = windows(capture.n_frames, stages)
    for a, b in tqdm(spans, desc=f"clean {motion.name}", unit="window", disable=not progress):
        pb = window_problem(capture, held, stages, a, b, weights)
        q[a:b + 1], _, report, _ = solve(pb, "torch", pb.q_sketch, None, options)
        reports.append(report)
    out_q = full.q.copy()
    out_q[:, cols] = q
    quat = tables(motion.character).quat_cols.numpy()      # (J, 4): unit where the solve left them a hair off
    out_q[:, quat] /= np.linalg.norm(out_q[:, quat], axis=2, keepdims=True)
    cleaned = Motion(motion.character, out_q, fps, f"{motion.name}-clean")
    result = Cleaned(cleaned, Motion(ch, q, fps, cleaned.name), capture, contacts, stages, reports)
    result.report = clean_report(full, cleaned, capture, result.reduced, contacts, stages)
    result.report.update(clip=motion.name, frames=[first, last], fps=fps, windows=[list(s) for s in spans],
                         statuses=result.statuses)
    return result


def joint_displacement(before: Motion, after: Motion) -> dict:
    """Joint name -> {'rms_cm', 'max_cm'}: how far each joint's world position moved, over the frames."""
    _, p0 = world_states(before.character, before.q)
    _, p1 = world_states(after.character, after.q)
    d = np.linalg.norm(p1 - p0, axis=2) * 100.0
    return {b.name: {"rms_cm": float(np.sqrt((d[:, i] ** 2).mean())), "max_cm": float(d[:, i].max())}
            for i, b in enumerate(before.character.bodies)}


def contact_figures(motion: Motion, contacts) -> dict:
    """Over ``contacts`` in ``motion``: the largest drift (m) of a contact's points from their mean
    position over the contact ('skate_m') and the deepest a point sinks below its surface ('below_m')."""
    R, p = world_states(motion.character, motion.q)
    skate = below = 0.0
    for c in contacts:
        _, at = _contact_path(motion.character, c, R, p)
        skate = max(skate, float(np.linalg.norm(at - at.mean(axis=0), axis=2).max()))
        if c.surface is not None:
            below = max(below, float((c.surface - at[..., 1]).max()))
    return {"skate_m": skate, "below_m": below}


def physics_figures(motion: Motion, contacts, stages) -> dict:
    """The physics a clean enforces, read independently of the solver: contacts
    (:func:`contact_figures`) and, over the flights, the between-frames figures
    (:func:`~sketchmotion.kinematics.between.between_frames`: the smooth COM off its ballistic
    path, m; the rigid angular momentum's deviation from its mean) and each flight's fitted fall."""
    out = contact_figures(motion, contacts)
    bands = [(s.kind, s.first, s.last) for s in stages]
    b = between_frames(motion.character, motion.q, motion.fps, bands)
    y = com_heights(motion)
    out.update(flight_com_off_path_m=b["flight_smooth_com_off_path"],
               flight_angular_momentum_deviation=b["flight_angular_momentum_deviation"],
               flight_falls=[fitted_fall(y, motion.fps, s.first, s.last) for s in stages if s.kind == "flight"])
    return out


def clean_report(full: Motion, cleaned: Motion, capture: Motion, solved: Motion, contacts, stages) -> dict:
    """{'joints': :func:`joint_displacement` of the whole skeleton, 'before' and 'after':
    :func:`physics_figures` of the reduced character's capture and solution, 'contacts' and
    'stages' enforced (solve frames), 'flights'}."""
    return {"joints": joint_displacement(full, cleaned),
            "before": physics_figures(capture, contacts, stages),
            "after": physics_figures(solved, contacts, stages),
            "contacts": [{"body": c.body, "shape": c.shape, "first": c.first, "last": c.last} for c in contacts],
            "stages": [{"kind": s.kind, "first": s.first, "last": s.last} for s in stages],
            "flights": sum(s.kind == "flight" for s in stages)}


def report_lines(report: dict, joints: int = 8) -> list[str]:
    """The report as a person reads it: physics before and after, the joints that moved most."""
    b, a = report["before"], report["after"]
    rows = [("contact skate, mm (largest drift from its mean)", "skate_m", 1000.0),
            ("contact below its surface, mm", "below_m", 1000.0),
            ("flight COM off its ballistic path between frames, mm", "flight_com_off_path_m", 1000.0),
            ("flight angular momentum deviation (rigid reading)", "flight_angular_momentum_deviation", 1.0)]
    out = [f"{report['clip']}: frames {report['frames'][0]}..{report['frames'][1]} at {report['fps']:g} fps, "
           f"{len(report['contacts'])} contacts, {report['flights']} flights, {len(report['windows'])} solves: "
           + ", ".join(f"{n} {s}" for s, n in Counter(report["statuses"]).items()),
           f"{'':<56} {'before':>9} {'after':>9}"]
    out += [f"{label:<56} {b[k] * f:9.3f} {a[k] * f:9.3f}" for label, k, f in rows]
    falls = lambda x: " ".join(f"{v:.2f}" for v in x if v is not None) or "-"   # noqa: E731
    out += [f"flight falls, m/s^2: before {falls(b['flight_falls'])}; after {falls(a['flight_falls'])}",
            f"joints moved most (cm): {'joint':<24} {'RMS':>6} {'max':>6}"]
    top = sorted(report["joints"].items(), key=lambda kv: -kv[1]["max_cm"])[:joints]
    out += [f"{'':<24}{n:<24} {v['rms_cm']:6.2f} {v['max_cm']:6.2f}" for n, v in top]
    return out
