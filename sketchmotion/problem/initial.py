"""The starting point of a solve: the sketch with the crouches a jump needs (a documented
heuristic, like the paper's suggested transition poses: it only picks the basin the solver
descends into; the momentum constraints decide the motion).

A sketch that only translates the root has straight legs throughout, and from there the
nearest way to launch is a flail of the arms in the last frames. Real takeoffs store momentum
in a countermovement: the hips, knees and ankles flex, then extend. So in every ground stage
next to a flight the legs of the start are flexed by a smooth bump that peaks at the curve's
storing knot (figure 6's p2), and the root is lowered by the legs' shortening. Where the
problem has transition poses (the prior's, section 5), the joints of the start take them at their
frames, blended into the neighbouring 0.1 s (a 0.2 s blend did worse). With the mass
displacement measured from the sketch the broad jump reaches the same minimum from the sketch as
it is in as many steps (24, objective 31.63 against 31.60); with it measured between frames the
sketch start crawled 103 steps, so the crouched start stays the default.
"""
from __future__ import annotations

import numpy as np

from ..rotations_numpy import quat_multiply
from ..kinematics import tables
from .terms import GroundMomentum, Keyframe, Problem

HIP, KNEE, ANKLE = np.radians(50.0), np.radians(75.0), np.radians(-25.0)   # flat foot: ankle = hip - knee


def _bump(s: np.ndarray, a: float, peak: float, b: float) -> np.ndarray:
    """0 outside [a, b], 1 at ``peak``, smooth (sin^2) in between."""
    out = np.zeros_like(s)
    up = (s >= a) & (s <= peak)
    down = (s > peak) & (s <= b)
    out[up] = np.sin(0.5 * np.pi * (s[up] - a) / (peak - a)) ** 2
    out[down] = np.cos(0.5 * np.pi * (s[down] - peak) / (b - peak)) ** 2
    return out


def crouch_start(pb: Problem, depth: float = 1.0) -> np.ndarray:
    """q (T, n): the problem's sketch with countermovement and landing crouches in the legs, and
    its transition poses blended in (:func:`with_transition_poses`)."""
    return with_transition_poses(pb, _crouched(pb, depth))


def _crouched(pb: Problem, depth: float) -> np.ndarray:
    ch = pb.character
    q = pb.q_sketch.copy()
    T = q.shape[0]
    flex = np.zeros(T)
    for t in pb.equalities:
        if not (isinstance(t, GroundMomentum) and t.quantity == "linear"):
            continue
        # the stage's frames: its second interval starts inside it (a curve's stage has 4 frames or more)
        a, b = next((a, b) for kind, a, b in pb.stages if a <= t.intervals[1] <= b)
        f = np.arange(a, b + 1, dtype=np.float64)
        s = (f - f[0]) / max(f[-1] - f[0], 1.0)
        takeoff, landing = any(t.slope_out), any(t.slope_in)
        bump = np.zeros(len(f))
        if takeoff:
            bump = np.maximum(bump, _bump(s, max(t.knots[1] - 0.35, 0.0), t.knots[1], min(t.knots[2] + 0.03, 1.0)))
        if landing:
            bump = np.maximum(bump, _bump(s, 0.0, t.knots[2], min(t.knots[2] + 0.4, 1.0)))
        flex[a:b + 1] = np.maximum(flex[a:b + 1], depth * bump)
    if not flex.any():
        return q
    drop = np.zeros(T)
    child = lambda parent, seg: next((b for b in ch.bodies if b.parent == parent and b.segment == seg), None)  # noqa
    for th in (ch.body(name) for name in ch.bodies_of("thigh")):      # every leg: thigh -> shank -> foot
        sh = child(th.name, "shank")
        ft = child(sh.name, "foot") if sh is not None else None
        if ft is None or th.joint.type != "ball" or sh.joint.type != "euler" or "x" not in sh.joint.axes:
            continue
        i = ch.q_start[ch.body_index(th.name)]
        half = -0.5 * HIP * flex                                   # hip flexion: thigh forward (-x)
        rot = np.stack([np.cos(half), np.sin(half), 0 * half, 0 * half], axis=1)
        q[:, i:i + 4] = quat_multiply(q[:, i:i + 4], rot)
        q[:, ch.dof_index(f"{sh.name}:rx")] += KNEE * flex
        if ft.joint.type == "euler" and "x" in ft.joint.axes:
            q[:, ch.dof_index(f"{ft.name}:rx")] += ANKLE * flex
        thigh, shank = float(np.linalg.norm(sh.offset)), float(np.linalg.norm(ft.offset))
        drop = np.maximum(drop, thigh * (1 - np.cos(HIP * flex)) + shank * (1 - np.cos((KNEE - HIP) * flex)))
    q[:, 1] -= drop                                  # the root sinks by the legs' shortening
    return np.clip(q, pb.lower, pb.upper)


def with_transition_poses(pb: Problem, q: np.ndarray, blend: float = 0.1) -> np.ndarray:
    """q with the joints of the problem's transition poses (its ``transition:`` keyframe terms) at
    their frames, blended linearly into the ``blend`` seconds on either side."""
    w = int(round(blend * pb.fps))
    q = q.copy()
    T = q.shape[0]
    terms = [o for o in pb.objectives if isinstance(o, Keyframe) and o.name.startswith("transition:")]
    for o in terms:
        f, dofs, vals = o.frames[0], np.asarray(o.dofs), np.asarray(o.values)
        for t in range(max(0, f - w), min(T, f + w + 1)):
            a = 1.0 - abs(t - f) / (w + 1)
            q[t, dofs] = (1.0 - a) * q[t, dofs] + a * vals
    if terms:
        for cols in tables(pb.character).quat_cols.numpy():
            q[:, cols] /= np.linalg.norm(q[:, cols], axis=1, keepdims=True)
    return np.clip(q, pb.lower, pb.upper)
