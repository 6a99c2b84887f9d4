"""What a solve returns: the motion, the solver's report, and physical quality measures computed
from the motion by the kinematics module (not from the solver's own bookkeeping)."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ..kinematics import forward_kinematics, motion_momentum
from ..kinematics.between import DEFAULT_SUBSTEPS, between_frames
from ..kinematics.pressure import pressure_outside
from ..motion import Motion
from ..character.geometry import sole_points
from ..problem import GRAVITY, ContactPoint, GroundClearance, Problem
from ..rotations_numpy import quat_angle

# statuses: converged | max_iterations | infeasible | interrupted | stopped (by a callback)
STATUSES = ("converged", "max_iterations", "infeasible", "interrupted", "stopped")


def violated(kinds: dict, tolerances: dict) -> list[str]:
    """The term kinds whose max violation is above their tolerance (1e-6 when none is given)."""
    return sorted(k for k, v in kinds.items() if v > tolerances.get(k, 1e-6))


@dataclass
class SolveReport:
    """How a solve went: ``status`` (one of :data:`STATUSES`), iterations, wall seconds, final
    objective (total and per term), max violation per term kind (physical units), the term kinds
    above tolerance, and the per-iteration history (objective, violation, penalty, step)."""
    backend: str
    status: str
    iterations: int
    seconds: float
    objective: float
    objective_terms: dict
    violations: dict
    violated: list
    tolerances: dict
    rows: dict = field(default_factory=dict)
    history: list = field(default_factory=list)
    message: str = ""
    stationarity: float = float("nan")
    projections: list = field(default_factory=list)   # feasibility projections: steps, seconds, violation, ended
    prior_examples: list = field(default_factory=list)  # per transition: the pose prior's examples used

    def to_dict(self) -> dict:
        return asdict(self)


class SolveResult(NamedTuple):
    """What a solve gives, from either backend (:func:`~sketchmotion.solve.solve`): the poses
    ``q`` (T, n), the parameters, the :class:`SolveReport`, and the torch solver's continuation
    ``state`` (pass it back as ``multipliers`` to resume; None from CasADi)."""
    q: np.ndarray
    params: np.ndarray
    report: SolveReport
    state: dict | None = None


@dataclass
class Solution:
    """A synthesized motion, the problem it solves, the final parameters and the solve report."""
    motion: Motion
    problem: Problem
    params: np.ndarray
    report: SolveReport
    state: dict | None = None          # the solver's continuation state, for warm starts
    detection: object = None
    transition_poses: dict | None = None   # frame -> pose the solve was given (prior + IK, or the caller's)
    sketch: object = None                  # the sketch solved (after any retiming), for refine

    def quality(self, substeps: int = DEFAULT_SUBSTEPS) -> dict:
        """:func:`quality` of the motion (``substeps`` samples per frame for the between-frames COM)."""
        return quality(self.problem, self.motion.q, substeps)

    def poses_figure(self):
        """A matplotlib Figure: the sketch (top row) and the synthesized motion (bottom) at the
        frames that matter (:func:`~sketchmotion.render.stick.key_frames`: crouches, takeoffs,
        peaks, landings), on one scale."""
        import torch

        from ..kinematics import center_of_mass
        from ..render.stick import key_frames, strip_figure
        pb, q = self.problem, self.motion.q
        y = center_of_mass(pb.character, torch.tensor(q)).numpy()[:, 1]
        return strip_figure([("sketch", pb.character, pb.q_sketch), ("synthesized", pb.character, q)],
                            key_frames(pb.stages, y))

    def report_dict(self) -> dict:
        """The content of ``report.json``."""
        pb, r = self.problem, self.report
        summary = pb.summary()
        return {"character": pb.character.name, "frames": pb.n_frames, "fps": pb.fps, "dofs": int(pb.q_sketch.shape[1]),
                "variables": pb.n_variables,
                "constraints": {**r.rows, "equalities": summary["equalities"],
                                "inequalities": summary["inequalities"]},
                "stages": [{"kind": k, "first": a, "last": b} for k, a, b in pb.stages],
                "backend": r.backend, "solve_seconds": r.seconds, "iterations": r.iterations,
                "status": r.status, "message": r.message, "projections": r.projections, "prior_examples": r.prior_examples,
                "objective": r.objective,
                "objective_terms": r.objective_terms, "max_violation": r.violations, "violated": r.violated,
                **self.quality()}

    def save_report(self, path) -> Path:
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.report_dict(), indent=1))
        tmp.replace(path)
        return path


def quality(pb: Problem, q, substeps: int = DEFAULT_SUBSTEPS) -> dict:
    """Physical checks of poses q (T, n) against the problem, from the kinematics module:
    flight COM acceleration error (m/s^2, second differences inside flights), angular momentum drift
    (relative to its mean magnitude, absolute in kg m^2/s when that is below 1), foot slide
    during positional contacts (m), penetration of the sole points below the floor (m), the
    worst joint-limit excess (rad or m), and how far the centre of pressure that the motion's
    momentum needs lies outside the soles the contacts hold, at worst over the ground stages'
    inner frames (m, :func:`~..kinematics.pressure.pressure_outside`). These read the frames
    as the problem does; ``between_frames`` reads them another way
    (:func:`~..kinematics.between.between_frames`: each segment's rotation per frame, the flight
    angular momentum by central differences of the rigid bodies, the COM of the motion
    interpolated C2 with ``substeps`` samples per frame against the flight's ballistic path)."""
    ch = pb.character
    qt = torch.as_tensor(np.array(q, dtype=np.float64))
    with torch.no_grad():
        mom = motion_momentum(ch, qt, pb.fps)
        fk = forward_kinematics(ch, qt)
    C, L = mom.com.numpy(), mom.angular.numpy()
    acc_err, drift = 0.0, 0.0
    for kind, a, b in pb.stages:
        if kind != "flight":
            continue
        f = np.arange(a + 1, b)              # second differences whose three frames all fly
        if len(f):
            acc = (C[f + 1] - 2 * C[f] + C[f - 1]) * pb.fps ** 2
            acc_err = max(acc_err, float(np.abs(acc - GRAVITY).max()))
        Ls = L[a:b + 1]
        mag = float(np.linalg.norm(Ls.mean(axis=0)))
        dev = float(np.linalg.norm(Ls - Ls.mean(axis=0), axis=1).max())
        drift = max(drift, dev / mag if mag >= 1.0 else dev)
    R, p = fk.R.numpy(), fk.p.numpy()
    slide = 0.0
    for t in pb.equalities:
        if isinstance(t, ContactPoint):
            f = np.asarray(t.frames)
            x = R[f, t.body] @ np.asarray(t.local) + p[f, t.body]
            slide = max(slide, float(np.linalg.norm(x - x[0], axis=1).max()))
    pen = 0.0
    for t in pb.inequalities:
        if isinstance(t, GroundClearance):
            y = np.einsum("tj,kj->tk", R[:, t.body, 1], np.asarray(t.points)) + p[:, t.body, 1:2]
            pen = max(pen, float((t.floor - y).max()))
    qn = qt.numpy()
    cols, max_angles = ch.ball_limits()
    u = qn[:, cols[:, None] + np.arange(4)]
    ball = quat_angle(u / np.linalg.norm(u, axis=-1, keepdims=True), [1.0, 0.0, 0.0, 0.0]) - max_angles \
        if len(cols) else np.zeros(1)
    limit = float(max(0.0, (pb.lower - qn).max(), (qn - pb.upper).max(), ball.max()))
    worst = ground_pressure(pb, qn)
    return {"flight_com_acceleration_error": acc_err, "flight_angular_momentum_drift": drift,
            "contact_slide": slide, "penetration": pen, "joint_limit_excess": limit,
            "pressure_outside_support": float(np.nanmax(worst)) if np.isfinite(worst).any() else 0.0,
            "between_frames": between_frames(ch, qn, pb.fps, pb.stages, substeps)}


def ground_pressure(pb: Problem, q) -> np.ndarray:
    """On the ground stages' inner frames (each between two frames of its stage), how far (m) the
    centre of pressure that the motion's momentum needs lies outside the soles of the bodies the
    problem's contacts hold there (:func:`~..kinematics.pressure.pressure_outside`; NaN where
    nothing pushes). Only weights['pressure'] puts it in the problem; the momentum rules do not
    place it (benchmarks/experiments/centre_of_pressure.py)."""
    ch = pb.character
    inner = np.concatenate([np.arange(a + 1, b) for kind, a, b in pb.stages if kind != "flight"] or [np.zeros(0, int)])
    holds = [(t.body, sole_points(ch.bodies[t.body]), t.frames) for t in pb.equalities if isinstance(t, ContactPoint)]
    if not holds:
        return np.full(len(inner), np.nan)
    return pressure_outside(ch, q, pb.fps, holds)[inner.astype(int)]
