"""Transition-pose adjustment (paper, section 5.2): the API the widgets call.

A :class:`TransitionEditor` holds one transition of a motion: the prior's suggestion, the current
pose and its mass points. The user can move a mass point (IK re-poses the character), set the
pose directly, change how strongly the pose should resemble the sketch's pose, and ``accept`` the
pose, which stores the transition in the prior as a user example (one transaction).
"""
from __future__ import annotations

import dataclasses
import numbers

import numpy as np

from pose_prior import Example, PosePrior

from .character.model import Character
from .detect.result import Detection
from .ik import REACH, IKJob, IKResult, solve_mass_point_ik_batch
from .motion import Motion
from .retarget import retarget_pose
from .transitions import Transition, group_coms, known_default_mass_points, support_contacts

POSE_INDEX = {"takeoff": 0, "landing": 1}
POSES = tuple(POSE_INDEX)
MASS_POINTS = ("lower_body", "upper_body", "arms")


def _pose_index(pose) -> int:
    if pose not in POSE_INDEX:
        raise ValueError(f"pose must be 'takeoff' or 'landing', got {pose!r}")
    return POSE_INDEX[pose]


def _finite(x, shape: tuple, what: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be {shape[0] if len(shape) == 1 else ' x '.join(map(str, shape))} "
                         f"finite numbers (m, transition frame), got {x!r}")
    return a


class TransitionEditor:
    """Edit the takeoff and landing poses of ``motion``'s transition number ``index``."""

    def __init__(self, motion: Motion, detection: Detection, transition: Transition, prior: PosePrior | None = None,
                 similarity: float = 1e-4):
        self.motion, self.detection, self.tr, self.prior = motion, detection, transition, prior
        self.similarity = float(similarity)
        self.frames = (transition.takeoff, transition.landing)
        self.poses = [motion.q[f].copy() for f in self.frames]
        self.targets = transition.mass_points.copy()
        self.suggestion = None
        self.fallback: dict[str, str] = {}       # pose -> why the prior does not suggest it
        if prior is not None and len(prior):
            # neighbours learned on other skeletons are rescaled to this one (equation 7)
            s = prior.suggest(transition.features, default=known_default_mass_points(motion.character))
            self.fallback = prior_fallback(transition, s)
            if not self.fallback:
                self.suggestion = s
                self.targets = s.mass_points.copy()

    def _frame(self, k: int) -> np.ndarray:
        x = self.tr.heading[k]
        return np.stack([x, [0.0, 1.0, 0.0], np.cross(x, [0.0, 1.0, 0.0])])

    def _support(self, k: int) -> list[tuple[str, np.ndarray]]:
        """The points IK holds: the support contacts at the transition frame, less the foot
        contacts whose toes are held too (the heel-toe roll of
        :func:`~sketchmotion.problem.build.heel_toe_roll`: the foot pivots about its planted toes,
        so a takeoff may rise on them)."""
        ch = self.motion.character
        held = support_contacts(self.detection, self.frames[k])
        on_toes = {ch.body(c.body).parent for c in held if ch.body(c.body).segment == "toes"}
        return [(c.body, np.asarray(c.local_point)) for c in held
                if not (ch.body(c.body).segment == "foot" and c.body in on_toes)]

    def mass_points(self, pose: str) -> np.ndarray:
        """The current pose's mass points (3, 3) in the transition frame."""
        k = _pose_index(pose)
        g = group_coms(self.motion.character, self.poses[k][None])[0]
        return (g - self.tr.support[k]) @ self._frame(k).T

    def world_points(self, pose: str, points=None) -> np.ndarray:
        """Mass points (3, 3) of ``pose`` given in the transition frame (default: the current
        pose's; ``self.targets[k]`` for its targets) in world coordinates."""
        k = _pose_index(pose)
        pts = self.mass_points(pose) if points is None else _finite(points, (3, 3), "points")
        return self.tr.support[k] + pts @ self._frame(k)

    def reset(self, pose: str) -> IKResult:
        """Targets back to the prior's suggestion (the sketch's own mass points without one), re-posed."""
        k = _pose_index(pose)
        self.targets[k] = (self.tr.mass_points if self.suggestion is None else self.suggestion.mass_points)[k]
        return self.apply_suggestion(pose)

    def ik_job(self, pose: str) -> IKJob:
        """The IK problem that poses the character to meet the current targets of ``pose``."""
        k = _pose_index(pose)
        ch, init = self.motion.character, None
        s = self.suggestion
        q_ref = self.motion.q[self.frames[k]]
        pose = None if s is None else (s.takeoff_pose if k == 0 else s.landing_pose)
        if pose is not None and s.skeleton == ch.name:
            init = pose
        elif pose is not None and (src := _skeleton(s.skeleton)) is not None and len(pose) == src.n_dofs:
            init = retarget_pose(src, pose, ch, q_ref)      # the example's pose on this skeleton
        return IKJob(self.targets[k], self.tr.support[k], self._frame(k), q_ref, init,
                     tuple(self._support(k)), self.similarity, self.detection.params.get("ground"))

    def apply_suggestion(self, pose: str) -> IKResult:
        """Pose the character to meet the current targets (the prior's suggestion at first)."""
        return apply_suggestions([(self, pose)])[0]

    def reach(self, pose: str) -> IKResult:
        """How close the character can come to the current targets of ``pose`` at all: IK with no
        pull toward the sketch's pose (similarity 0), from the current pose, which it leaves as it
        is. When this misses too, the targets are out of reach of the limbs, the joint limits
        and the planted feet; when only the posed result misses, the similarity weight holds it."""
        k = _pose_index(pose)
        job = dataclasses.replace(self.ik_job(pose), similarity=0.0, q_init=self.poses[k].copy())
        return solve_mass_point_ik_batch(self.motion.character, [job])[0]

    def move_mass_point(self, pose: str, point: str, delta) -> IKResult:
        """Drag one mass point ('lower_body', 'upper_body', 'arms') by ``delta`` (m, transition
        frame); the other two stay where they are; IK re-poses the character."""
        if point not in MASS_POINTS:
            raise ValueError(f"point must be one of {', '.join(MASS_POINTS)}, got {point!r}")
        d = np.zeros((3, 3))
        d[MASS_POINTS.index(point)] = _finite(delta, (3,), "delta")
        return self.move_mass_points(pose, d)

    def move_mass_points(self, pose: str, deltas) -> IKResult:
        """Move all three mass points by ``deltas`` (3, 3) (m, transition frame) and re-pose."""
        k = _pose_index(pose)
        self.targets[k] = self.mass_points(pose) + _finite(deltas, (3, 3), "deltas")
        return self.apply_suggestion(pose)

    def set_pose(self, pose: str, q) -> None:
        q = np.asarray(q, float)
        if q.shape != (self.motion.character.n_dofs,) or not np.all(np.isfinite(q)):
            raise ValueError(f"a pose of {self.motion.character.name!r} is {self.motion.character.n_dofs} finite numbers")
        self.poses[_pose_index(pose)] = q.copy()

    def set_similarity(self, weight: float) -> None:
        if isinstance(weight, bool) or not isinstance(weight, numbers.Real) or not (np.isfinite(weight) and weight >= 0):
            raise ValueError(f"the similarity weight must be >= 0, got {weight}")
        self.similarity = float(weight)

    def accept(self) -> int:
        """Store this transition with the current poses as a user example; returns its id."""
        if self.prior is None or self.prior.store is None:
            raise RuntimeError("no pose store to accept into")
        mp = np.stack([self.mass_points("takeoff"), self.mass_points("landing")])
        return self.prior.add(Example(self.tr.features, mp, "user", self.motion.name,
                                      self.motion.character.name, self.poses[0], self.poses[1],
                                      {"takeoff_frame": self.frames[0], "landing_frame": self.frames[1]}))


# The prior's examples are jumps: takeoffs from and landings on the feet. A transition from or
# onto another stage (a bar's release, a handstand's) has no similar example (the paper's
# handspring: "there were no handstands within the learning example database").
PRIOR_STAGES = ("ground",)
# Scaled-feature distance past which the nearest example is not similar: the seed's examples
# lie 0.37 (median) and at most 0.98 from their own nearest other.
FAR = 2.0


def beyond_reach(error: float) -> str | None:
    """Why a suggested pose that IK met only to ``error`` (m) is not used, or None."""
    if error <= REACH:
        return None
    return (f"the prior's pose is {1000 * error:.0f} mm out of reach with the supports held "
            f"(usable: within {1000 * REACH:.0f} mm)")


def prior_fallback(transition: Transition, suggestion) -> dict[str, str]:
    """pose -> why the prior's ``suggestion`` is not used for it (both poses or neither): a
    stage the prior has no example of on either side, or no example within :data:`FAR`."""
    other = [f"{side} a {kind} stage" for side, kind in zip(("leaves", "reaches"), transition.stages)
             if kind not in PRIOR_STAGES]
    nearest = float(suggestion.distances[0])
    if other:        # its features (landing angle, foot speeds) describe a flight between feet
        why = f"the prior's examples fly from the feet to the feet; this flight {' and '.join(other)}"
    elif nearest > FAR:
        why = f"the prior's nearest example is {nearest:.2f} away in scaled features (similar: under {FAR})"
    else:
        return {}
    return {pose: why for pose in POSES}


def _skeleton(name: str | None) -> Character | None:
    """The character of a skeleton id the seed examples carry (a preset, DeepMimic's humanoid),
    or None for one that cannot be rebuilt from its name (a BVH rig)."""
    from .character.presets import PRESETS, preset
    from .io.deepmimic import deepmimic_character
    if name in PRESETS:
        return preset(name)
    dm = deepmimic_character()
    return dm if name == dm.name else None


def apply_suggestions(requests: list[tuple[TransitionEditor, str]]) -> list[IKResult]:
    """:meth:`TransitionEditor.apply_suggestion` for several (editor, pose) pairs of one
    character, solved as one batched IK (a motion's transitions cost about what one does)."""
    if not requests:
        return []
    ch = requests[0][0].motion.character
    results = solve_mass_point_ik_batch(ch, [ed.ik_job(pose) for ed, pose in requests])
    for (ed, pose), res in zip(requests, results):
        ed.poses[POSE_INDEX[pose]] = res.q
    return results
