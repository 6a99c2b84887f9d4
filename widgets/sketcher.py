"""The keyframe sketcher: a timeline with Play, a slider for the value of one scalar DOF at the
current frame (metres, or degrees for an Euler angle), keys set and removed there, the
interpolated sketch drawn as a stick figure, and Synthesize with a progress bar (the result
opens beside the sketch in a :class:`MotionViewer`).

The sketch's state is plain data (``keys``: frame -> {DOF: value}); every change goes through
:meth:`set_key` / :meth:`remove_key`, which check it as a :class:`~sketchmotion.Sketch` does and
leave the keys unchanged when it is refused. A scalar DOF (a translation, an Euler angle) has
one slider; a ball joint ('body:quat', a whole quaternion as sketches key it) has three, its
rotation vector in degrees (the axis times the angle, in the parent's frame)."""
from __future__ import annotations

import math
import os

import ipywidgets as W
import numpy as np
from scipy.spatial.transform import Rotation

from sketchmotion.character import resolve_character
from sketchmotion.errors import SketchError
from sketchmotion.motion import Keyframe, Motion, Sketch
from sketchmotion.render.stick import Panel, limits_of, png, stick_figure, travel_axis
from sketchmotion.synthesis import resolve_sketch, sketch_contacts

from .base import View, handler, show_png, solve_progress, solved, solving
from .viewer import MotionViewer, result_view, solution_viewer

TRAVEL_RANGE = 2.5           # m either side of the zero pose for a horizontal root translation
HEIGHT_RANGE = 2.0           # a vertical root translation from 0 to this times its standing height


def scalar_dofs(ch) -> list[str]:
    """The DOFs one slider can set: translations and Euler angles (not quaternion components)."""
    return [n for n in ch.dof_names if n.split(":")[1][0] in "tr"]


def _shown(dof: str) -> float:
    """Slider units per DOF unit: degrees for an Euler angle (keyed in radians), metres as they are."""
    return float(np.degrees(1.0)) if dof.split(":")[1].startswith("r") else 1.0


def slider_range(ch, dof: str) -> tuple[float, float]:
    """The value slider's span for ``dof`` in its units (m or deg): an Euler angle within its
    joint's limits, the root's height from the floor to twice its standing height, a horizontal
    translation :data:`TRAVEL_RANGE` either side of the zero pose (sub-centimetre steps on a
    560 px slider; the numeric box beside it takes any value in the span)."""
    i = ch.dof_index(dof)
    lo, hi = ch.dof_bounds()
    zero = ch.default_q()
    if np.isfinite(lo[i]) and np.isfinite(hi[i]):
        a, b = lo[i], hi[i]
    elif dof.endswith(":ty"):
        a, b = 0.0, HEIGHT_RANGE * max(zero[i], 0.5)
    else:
        a, b = zero[i] - TRAVEL_RANGE, zero[i] + TRAVEL_RANGE
    k = _shown(dof)
    return float(a) * k, float(b) * k


def key_text(dof: str, value) -> str:
    """A key's value as a person reads it: metres to the millimetre, Euler angles and quaternion
    joints (as rotation vectors) in whole-ish degrees."""
    if dof.endswith(":quat"):
        return f"{dof} = [{', '.join(f'{x:.0f}' for x in rotation_vector(value))}] deg"
    if _shown(dof) != 1.0:
        return f"{dof} = {np.degrees(float(value)):.1f} deg"
    return f"{dof} = {float(value):.3f} m"


def joint_keys(ch) -> list[str]:
    """The quaternion joints, as sketches key them: 'body:quat' -> [w, x, y, z]."""
    return [f"{b.name}:quat" for b in ch.bodies if b.joint.type in ("ball", "free")]


def rotation_vector(quat) -> np.ndarray:
    """The rotation vector (3,) in degrees of a quaternion (w, x, y, z)."""
    return np.degrees(Rotation.from_quat(np.asarray(quat, float), scalar_first=True).as_rotvec())


def quaternion(rotvec_deg) -> list[float]:
    """The quaternion (w, x, y, z) of a rotation vector in degrees."""
    return [float(x) for x in Rotation.from_rotvec(np.radians(rotvec_deg)).as_quat(scalar_first=True)]


class KeyframeSketcher(View):
    """``KeyframeSketcher("broad-jump")`` (an example, a sketch file or a Sketch) or
    ``KeyframeSketcher(character="child", n_frames=60, fps=30)`` for an empty sketch."""

    def __init__(self, sketch=None, *, character="adult-male", n_frames: int = 60, fps: float = 30.0,
                 name: str = "sketch", prior="default"):
        super().__init__()
        sk = resolve_sketch(sketch) if sketch is not None else Sketch(resolve_character(character), n_frames, fps,
                                                                     name=name)
        self.character, self.n_frames, self.fps = sk.character, sk.n_frames, sk.fps
        self.name, self.parts, self._ref, self._speed = sk.name, sk.parts, sk.character_ref, sk.segment_speed
        self.keys: dict[int, dict] = {k.frame: dict(k.values) for k in sk.keyframes}
        self.hard = {k.frame for k in sk.keyframes if k.hard}
        self.prior = prior
        self.solution = None
        self.viewer: MotionViewer | None = None
        self.poses_editor = None
        self.dofs = scalar_dofs(self.character)
        self.joints = joint_keys(self.character)
        self._range = {n: slider_range(self.character, n) for n in self.dofs}
        self._motion: Motion | None = None
        self._cache: dict[int, bytes] = {}
        self._scale: tuple | None = None           # (axis, limits) of the current sketch's pictures

        T = self.n_frames
        self.frame = W.IntSlider(value=0, min=0, max=T - 1, description="frame")
        self.play = W.Play(value=0, min=0, max=T - 1, interval=max(int(1000 / self.fps), 100), description="play")
        W.link((self.play, "value"), (self.frame, "value"))
        first = next((n for n in ("pelvis:ty", "root:ty") if n in self.dofs), self.dofs[0])
        self.dof = W.Dropdown(options=self.dofs + self.joints, value=first, description="DOF")
        self.value = W.FloatSlider(description="value", readout=False, step=0.005,
                                   continuous_update=False, layout=W.Layout(width="560px"))
        self.value_box = W.BoundedFloatText(step=0.005, layout=W.Layout(width="110px"))
        W.link((self.value, "value"), (self.value_box, "value"))
        self.rotation = [W.FloatSlider(value=0.0, min=-180.0, max=180.0, step=1.0, description=f"r{a} (deg)",
                                       continuous_update=False) for a in "xyz"]
        self.rotation_box = W.HBox(self.rotation)
        fit = W.Layout(width="auto")         # a button as wide as its text: nothing truncated
        self.key_button = W.Button(description="Key this value", icon="key", layout=fit)
        self.remove_button = W.Button(description="Remove key", icon="trash", layout=fit)
        self.synth_button = W.Button(description="Synthesize", icon="play", button_style="primary", layout=fit)
        self.poses_button = W.Button(description="Transition poses", icon="user", layout=fit)
        self.progress = W.FloatProgress(value=0.0, min=0.0, max=1.0, description="solve")
        # section 9's edits: a stage's duration, and a later pass with the keys added since a solve
        self.stage = W.Dropdown(description="stage", layout=W.Layout(width="280px"))
        self.duration = W.BoundedFloatText(value=0.5, min=1.0 / self.fps, max=60.0, step=0.05, description="seconds",
                                           layout=W.Layout(width="200px"))
        self.retime_button = W.Button(description="Retime stage", icon="clock-o", layout=fit)
        self.refine_button = W.Button(description="Refine with new keys", icon="plus", layout=fit,
                                      tooltip="solve again from the result with the keys added since it, its contacts kept")
        self.key_list = W.HTML()
        self.image = W.Image(format="png")
        self.result = W.VBox()
        self.editor_box = W.VBox()             # the transition-pose editor, below the result it came from
        self.frame.observe(lambda _: self._refresh(), "value")
        self.dof.observe(lambda _: self._refresh(), "value")
        self.key_button.on_click(lambda _: self._key_clicked())
        self.remove_button.on_click(lambda _: self._remove_clicked())
        self.synth_button.on_click(lambda _: self._synthesize_clicked())
        self.poses_button.on_click(lambda _: self._poses_clicked())
        self.retime_button.on_click(lambda _: self._retime_clicked())
        self.refine_button.on_click(lambda _: self._refine_clicked())
        self.widget = W.VBox([W.HBox([self.play, self.frame]), W.HBox([self.dof, self.value, self.value_box]), self.rotation_box,
                              W.HBox([self.key_button, self.remove_button, self.synth_button, self.poses_button,
                                      self.progress]),
                              W.HBox([self.stage, self.duration, self.retime_button, self.refine_button]),
                              self.status, self.key_list, self.image, self.result, self.editor_box],
                             layout=W.Layout(max_width="1000px"))
        self._refresh()
        self._stages()

    # ----- the sketch as data ------------------------------------------------------------------
    def _make(self, keys: dict, hard: set) -> Sketch:
        kfs = tuple(Keyframe(f, dict(v), f in hard) for f, v in sorted(keys.items()) if v)
        return Sketch(self.character, self.n_frames, self.fps, kfs, self.name, self.parts, self._ref, self._speed)

    @property
    def sketch(self) -> Sketch:
        """The current keys as a :class:`~sketchmotion.Sketch`."""
        return self._make(self.keys, self.hard)

    @property
    def motion(self) -> Motion:
        """The sketch interpolated (kept until the keys change)."""
        if self._motion is None:
            self._motion = self.sketch.interpolate()
        return self._motion

    def value_at(self, frame: int, dof: str):
        """The sketch's value of ``dof`` at ``frame``: a number, or for 'body:quat' the quaternion (4,)."""
        ch = self.character
        if dof in self.joints:
            s = ch.dof_index(f"{dof[:-5]}:qw")             # the joint's (w, x, y, z) come in a row
            return self.motion.q[frame, s:s + 4].copy()
        return float(self.motion.q[frame, ch.dof_index(dof)])

    def set_key(self, frame: int, dof: str, value) -> None:
        """Key ``dof`` at ``frame`` to ``value`` (m or rad; for 'body:quat' a quaternion [w, x, y, z]);
        SketchError if the sketch refuses it."""
        if dof not in self.dofs and dof not in self.joints:
            raise SketchError(f"{dof!r} is not a DOF the sketcher sets; these are: {', '.join(self.dofs + self.joints)}")
        if dof in self.dofs and (isinstance(value, bool) or not isinstance(value, (int, float))
                                 or not math.isfinite(value)):
            raise SketchError(f"the value of {dof} must be a finite number, got {value!r}")
        keys = {f: dict(v) for f, v in self.keys.items()}
        keys.setdefault(frame, {})[dof] = value
        self._commit(self._make(keys, self.hard))    # checked as a Sketch checks it; raises unchanged

    def remove_key(self, frame: int, dof: str | None = None) -> None:
        """Remove the key of ``dof`` at ``frame`` (every DOF's key there when None)."""
        if frame not in self.keys or (dof is not None and dof not in self.keys[frame]):
            what = f"{dof} " if dof else ""
            raise SketchError(f"no {what}key at frame {frame} (keyed frames: {sorted(self.keys) or 'none'})")
        keys = {f: dict(v) for f, v in self.keys.items()}
        if dof is None:
            del keys[frame]
        else:
            del keys[frame][dof]
        self._commit(self._make(keys, self.hard))

    def _commit(self, sk: Sketch) -> None:
        """The keys of ``sk`` (the values as the Sketch checked them: floats, quaternion tuples)."""
        self.keys = {k.frame: dict(k.values) for k in sk.keyframes}
        self.hard &= set(self.keys)
        self._motion = None
        self._cache.clear()
        self._scale = None
        self._refresh()
        self._stages()

    def save(self, path: str | os.PathLike) -> None:
        self.sketch.save(path)

    def _stages(self) -> None:
        """The stage list of the current sketch (none while nothing touches the floor)."""
        from sketchmotion.retime import stage_durations
        try:
            self._detection = sketch_contacts(self.sketch)[1]
        except SketchError:
            self._detection = None
            self.stage.options = []
            return
        det = self._detection
        before = self.stage.value
        self.stage.options = [(f"{i} {s.kind} ({d:.2f} s)", i) for i, (s, d) in enumerate(zip(det.stages,
                                                                                             stage_durations(det)))]
        # new options leave no stage chosen: keep the one chosen before where it still exists
        self.stage.value = before if before is not None and before < len(det.stages) else 0

    def retime(self, stage: int, seconds: float) -> None:
        """Stretch or shrink detected stage ``stage`` of the sketch to ``seconds``, its keys moved
        with it (:func:`sketchmotion.retime.retime_sketch`); SketchError if it cannot be."""
        from sketchmotion.retime import retime_sketch
        if self._detection is None:
            raise SketchError("no stages to retime: the sketch must touch the floor somewhere")
        sk = retime_sketch(self.sketch, self._detection, {stage: seconds})   # the stages listed
        self.n_frames = sk.n_frames
        for w in (self.frame, self.play):
            w.max = sk.n_frames - 1
        self._commit(sk)

    def refine(self, **kwargs):
        """A later pass (:func:`sketchmotion.refine`): the keys added or changed since the last
        synthesis, solved again from its result with its contacts kept; the result replaces it."""
        import sketchmotion as sm
        if self.solution is None or self.solution.sketch is None:
            raise SketchError("synthesize first: a later pass starts from a result")
        before = {k.frame: k.values for k in self.solution.sketch.keyframes}
        new = [Keyframe(f, {n: v for n, v in vals.items() if n not in before.get(f, {}) or before[f][n] != v})
               for f, vals in sorted(self.keys.items())]
        new = [k for k in new if k.values]
        if not new:
            raise SketchError("no keys added or changed since the last synthesis")
        if self.solution.sketch.n_frames != self.n_frames:
            raise SketchError("the sketch was retimed since the last synthesis: synthesize it again first")
        options = kwargs.pop("options", None)
        step = solve_progress(self.progress, options, kwargs.pop("callback", None))
        with solving(self.result):
            sol = sm.refine(self.solution, new, progress=False, callback=step, options=options, **kwargs)
        self._show_solution(sol)
        return sol

    def _view(self) -> tuple[str, tuple]:
        """(axis, limits) of the pictures: one scale for every frame of the current sketch,
        worked out once per change of the keys."""
        if self._scale is None:
            axis = travel_axis(self.character, self.motion.q)
            self._scale = (axis, limits_of(self.character, self.motion.q, axis))
        return self._scale

    def picture(self, frame: int) -> bytes:
        """The PNG of the sketch's pose at ``frame``."""
        if frame not in self._cache:
            axis, limits = self._view()
            keyed = " (key)" if frame in self.keys else ""
            panel = Panel(self.character, self.motion.q[frame], f"sketch, frame {frame}{keyed}", limits=limits)
            self._cache[frame] = png(stick_figure([panel], axis, width=5.0, height=3.8))
        return self._cache[frame]

    def synthesize(self, **kwargs):
        """:func:`sketchmotion.synthesize` of the current sketch (the progress bar follows the
        solve, :func:`~widgets.base.solve_progress`); the result is kept in ``self.solution`` and
        shown below the sketch (3D and frame by frame), with the keys it does not meet and why."""
        import sketchmotion as sm
        kwargs.setdefault("prior", self.prior)
        step = solve_progress(self.progress, kwargs.get("options"), kwargs.pop("callback", None))
        with solving(self.result):
            sol = sm.synthesize(self.sketch, progress=False, callback=step, **kwargs)
        self._show_solution(sol)
        return sol

    def _show_solution(self, sol) -> None:
        solved(self.progress, sol.report)
        self.solution = sol
        self.viewer = solution_viewer(self.motion, sol)
        self.result.children = result_view(self.motion, sol, self.viewer)

    def transition_poses(self):
        """A :class:`~widgets.transition.TransitionPoseWidget` of the current sketch (its takeoffs
        and landings as the prior suggests them), shown below; its Synthesize uses the poses as
        edited there."""
        from .transition import TransitionPoseWidget
        self.poses_editor = TransitionPoseWidget(self.sketch, prior=self.prior)
        self.editor_box.children = (self.poses_editor.widget,)
        return self.poses_editor

    # ----- the controls ------------------------------------------------------------------------
    def _refresh(self) -> None:
        f, dof = self.frame.value, self.dof.value
        joint = dof in self.joints
        self.value.layout.display = "none" if joint else None
        self.rotation_box.layout.display = None if joint else "none"
        if joint:
            for sl, x in zip(self.rotation, rotation_vector(self.value_at(f, dof))):
                sl.value = float(np.clip(x, -180.0, 180.0))
        else:
            a, b = self._range[dof]
            k = _shown(dof)
            self.value.description = "value (deg)" if k != 1.0 else "value (m)"
            self.value.step = 0.5 if k != 1.0 else 0.005
            for w in (self.value, self.value_box):
                w.step = self.value.step
                w.min, w.max = -1e9, 1e9                            # widen first: min may not pass max
                w.min, w.max = a, b
            self.value.value = float(np.clip(self.value_at(f, dof) * k, a, b))
        show_png(self.image, self.picture(f))
        rows = [f"<b>{k}</b>: {', '.join(key_text(n, v[n]) for n in sorted(v))}{' (hard)' if k in self.hard else ''}"
                for k, v in sorted(self.keys.items())]
        self.key_list.value = "keys: " + ("; ".join(rows) if rows else "none yet")

    @handler
    def _key_clicked(self) -> None:
        f, dof = self.frame.value, self.dof.value
        if dof in self.joints:
            rv = [sl.value for sl in self.rotation]
            self.set_key(f, dof, quaternion(rv))
            self.say(f"keyed {dof} to the rotation {rv} deg at frame {f}")
        else:
            self.set_key(f, dof, self.value.value / _shown(dof))
            unit = "deg" if _shown(dof) != 1.0 else "m"
            self.say(f"keyed {dof} = {self.value.value:.3f} {unit} at frame {f}")

    @handler
    def _remove_clicked(self) -> None:
        f, dof = self.frame.value, self.dof.value
        self.remove_key(f, dof)
        self.say(f"removed the key of {dof} at frame {f}")

    @handler
    def _poses_clicked(self) -> None:
        ed = self.transition_poses()
        self.say(f"{len(ed.editors)} transition(s) posed by the prior: edit them below")

    @handler
    def _retime_clicked(self) -> None:
        k, sec = self.stage.value, self.duration.value
        self.retime(k, sec)
        self.say(f"stage {k} now lasts {sec:.2f} s; the sketch has {self.n_frames} frames")

    @handler
    def _refine_clicked(self) -> None:
        self.say("solving again with the new keys ...")
        self.say_solved(self.refine().report)

    @handler
    def _synthesize_clicked(self) -> None:
        self.say("synthesizing ...")
        self.say_solved(self.synthesize().report)
