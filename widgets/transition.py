"""The transition-pose editor (paper, section 5.2): the pose the prior suggests at a takeoff or
landing, its three mass points (lower body, upper body, arms) and their targets drawn on it;
move a mass point and IK re-poses the character, change how closely the pose keeps to the
sketch's, reset to the suggestion, accept the pose into the prior, or synthesize the motion with
the poses as they are now. Built on :class:`sketchmotion.posing.TransitionEditor`."""
from __future__ import annotations

import ipywidgets as W
import numpy as np

from sketchmotion.errors import SketchError
from sketchmotion.posing import MASS_POINTS, POSE_INDEX, TransitionEditor, apply_suggestions
from sketchmotion.render.stick import Panel, limits_of, png, stick_figure, travel_axis
from sketchmotion.synthesis import resolve_prior, resolve_sketch, sketch_contacts
from sketchmotion.transitions import transitions

from .base import View, handler, show_png, solve_progress, solved, solving
from .viewer import MotionViewer, result_view, solution_viewer

POSES = tuple(POSE_INDEX)          # takeoff, landing
MET = 0.01                         # m: a mass point this close to its target meets it


class TransitionPoseWidget(View):
    """``TransitionPoseWidget("broad-jump")``: the sketch's transitions, each pose suggested by
    ``prior`` ('default', a store path or a PosePrior) and reached by IK. Mass points are
    moved in the transition's frame: x along the heading, y up, z to the side (cm)."""

    def __init__(self, sketch, prior="default", similarity: float = 1e-4):
        super().__init__()
        self.sketch = resolve_sketch(sketch)
        self.motion, self.detection = sketch_contacts(self.sketch)
        self.prior = resolve_prior(prior) if prior is not None else None
        self.editors = [TransitionEditor(self.motion, self.detection, tr, self.prior, similarity)
                        for tr in transitions(self.motion, self.detection)]
        if not self.editors:
            raise ValueError(f"the sketch {self.sketch.name!r} has no takeoff and landing to pose")
        self.results = dict(zip([(i, p) for i in range(len(self.editors)) for p in POSES],
                                apply_suggestions([(ed, p) for ed in self.editors for p in POSES])))
        self.solution = None
        self.viewer: MotionViewer | None = None
        m = self.motion
        self.axis = travel_axis(m.character, m.q)
        self._limits = limits_of(m.character, m.q, self.axis)

        labels = [(f"{i + 1}: takeoff {ed.frames[0]}, landing {ed.frames[1]}", i) for i, ed in enumerate(self.editors)]
        self.which = W.Dropdown(options=labels, value=0, description="transition")
        self.pose = W.ToggleButtons(options=POSES, value="takeoff")
        self.point = W.Dropdown(options=MASS_POINTS, value="lower_body", description="mass point")
        self.delta = [W.FloatSlider(value=0.0, min=-30.0, max=30.0, step=0.5, description=f"d{a} (cm)",
                                    continuous_update=False, layout=W.Layout(width="380px")) for a in "xyz"]
        fit = W.Layout(width="auto")         # a button as wide as its text: nothing truncated
        self.move_button = W.Button(description="Move", icon="arrows", layout=fit)
        self.similarity = W.FloatLogSlider(value=similarity, base=10, min=-7, max=-1, step=0.25,
                                           description="similarity", continuous_update=False)
        self.reset_button = W.Button(description="Reset to suggestion", icon="undo", layout=fit)
        self.accept_button = W.Button(description="Accept into prior", icon="check", layout=fit)
        self.undo_button = W.Button(description="Undo accept", icon="undo", layout=fit)
        self.accepted: list[int] = []          # ids this widget accepted, for undo
        self.synth_button = W.Button(description="Synthesize with these poses", icon="play",
                                     button_style="primary", layout=fit)
        self.progress = W.FloatProgress(value=0.0, min=0.0, max=1.0, description="solve",
                                        layout=W.Layout(width="260px"))
        self.info = W.HTML(layout=W.Layout(width="500px"))
        self.image = W.Image(format="png")
        self.result = W.VBox()
        for w in (self.which, self.pose):
            w.observe(lambda _: self._refresh(), "value")
        self.similarity.observe(lambda _: self._similarity_changed(), "value")
        self.move_button.on_click(lambda _: self._move_clicked())
        self.reset_button.on_click(lambda _: self._reset_clicked())
        self.accept_button.on_click(lambda _: self._accept_clicked())
        self.undo_button.on_click(lambda _: self._undo_clicked())
        self.synth_button.on_click(lambda _: self._synthesize_clicked())
        # controls and their feedback (status, IK's report) on the left, the pose on the right:
        # 1000 px wide, and what a click changes stays in view beside it
        self.status.layout.width = "500px"
        controls = W.VBox([self.which, self.pose, W.HBox([self.point, self.move_button]), *self.delta,
                           W.HBox([self.similarity, self.reset_button]),
                           W.HBox([self.accept_button, self.undo_button]),
                           W.HBox([self.synth_button, self.progress]), self.status, self.info],
                          layout=W.Layout(width="510px"))
        self.widget = W.VBox([W.HBox([controls, self.image]), self.result], layout=W.Layout(max_width="1000px"))
        self._refresh()

    @property
    def editor(self) -> TransitionEditor:
        return self.editors[self.which.value]

    def poses(self) -> dict[int, np.ndarray]:
        """frame -> pose of every transition as edited: ``synthesize(transition_poses=...)``."""
        return {ed.frames[k]: ed.poses[k].copy() for ed in self.editors for k in range(2)}

    # ----- actions (what the buttons do) -------------------------------------------------------
    def move(self, point: str, delta_cm) -> None:
        """Move a mass point of the selected pose by ``delta_cm`` (3,) in the transition frame."""
        key = (self.which.value, self.pose.value)
        self.results[key] = self.editor.move_mass_point(self.pose.value, point, np.asarray(delta_cm, float) / 100.0)
        self._refresh()

    def reset(self) -> None:
        """The selected pose's targets back to the suggestion, re-posed."""
        key = (self.which.value, self.pose.value)
        self.results[key] = self.editor.reset(self.pose.value)
        self._refresh()

    def accept(self) -> int:
        """The selected transition (both poses, as they are) into the prior; the example's id."""
        i = self.editor.accept()
        self.accepted.append(i)
        return i

    def undo_accept(self) -> int:
        """Remove the last example this widget accepted from its store; its id. SketchError when
        there is none to undo."""
        if not self.accepted:
            raise SketchError("nothing accepted here to undo")
        i = self.accepted.pop()
        self.prior.remove(i)
        return i

    @property
    def store_path(self) -> str:
        """Where Accept writes: the prior's store file."""
        return str(self.prior.store.path) if self.prior is not None and self.prior.store is not None else "(no store)"

    def synthesize(self, **kwargs):
        """:func:`sketchmotion.synthesize` with the poses as edited here, the progress bar following
        the solve; the result shown below (3D and frame by frame) with the keys it misses."""
        import sketchmotion as sm
        kwargs.setdefault("prior", self.prior)
        step = solve_progress(self.progress, kwargs.get("options"), kwargs.pop("callback", None))
        with solving(self.result):
            self.solution = sm.synthesize(self.sketch, transition_poses=self.poses(), progress=False, callback=step,
                                          **kwargs)
        solved(self.progress, self.solution.report)
        self.viewer = solution_viewer(self.motion, self.solution)
        self.result.children = result_view(self.motion, self.solution, self.viewer)
        return self.solution

    def reach_text(self, res) -> str:
        """IK's report as it is: met (within :data:`MET`), held off by the similarity weight, or
        out of reach (:meth:`~sketchmotion.posing.TransitionEditor.reach`)."""
        mm = 1000 * res.mass_point_error
        if res.mass_point_error <= MET:
            return f"IK meets them to {mm:.1f} mm in {res.iterations} iterations"
        free = self.editor.reach(self.pose.value)
        if free.mass_point_error <= MET:
            return (f"IK gets within {mm:.0f} mm: the similarity weight ({self.editor.similarity:.0e}) holds the pose "
                    f"near the sketch's; with none IK meets them to {1000 * free.mass_point_error:.1f} mm "
                    "(lower the similarity to follow the targets)")
        return (f"IK gets within {mm:.0f} mm: the targets are out of reach (with no pull toward the sketch's pose "
                f"the closest is {1000 * free.mass_point_error:.0f} mm: the limbs' lengths, the joint limits and "
                "the planted feet allow no closer; move the targets back)")

    def picture(self) -> bytes:
        ed, pose = self.editor, self.pose.value
        k = POSES.index(pose)
        panel = Panel(self.motion.character, ed.poses[k], f"{pose} at frame {ed.frames[k]}",
                      points=ed.world_points(pose), targets=ed.world_points(pose, ed.targets[k]),
                      limits=self._limits)
        return png(stick_figure([panel], self.axis, width=4.6, height=3.8))

    # ----- the controls ------------------------------------------------------------------------
    def _refresh(self) -> None:
        ed, pose = self.editor, self.pose.value
        res = self.results[(self.which.value, pose)]
        if ed.suggestion is not None:
            src = f"the prior's suggestion (examples {', '.join(map(str, ed.suggestion.neighbours))})"
        else:
            src = f"the sketch's pose ({ed.fallback.get(pose, 'no prior examples')})"
        self.info.value = (f"targets from {src}; {self.reach_text(res)}. Dots: mass points, crosses: targets "
                           "(green lower body, orange upper body, purple arms).")
        show_png(self.image, self.picture())

    @handler
    def _move_clicked(self) -> None:
        d = [s.value for s in self.delta]
        self.move(self.point.value, d)
        for s in self.delta:
            s.value = 0.0
        self.say(f"moved {self.point.value} by [{', '.join(f'{x:g}' for x in np.round(d, 2))}] cm")

    @handler
    def _similarity_changed(self) -> None:
        for ed in self.editors:
            ed.set_similarity(self.similarity.value)
        key = (self.which.value, self.pose.value)
        self.results[key] = self.editor.apply_suggestion(self.pose.value)      # the same targets, re-posed
        self._refresh()
        self.say(f"similarity weight {self.similarity.value:.1e}: the {self.pose.value} pose re-solved")

    @handler
    def _reset_clicked(self) -> None:
        self.reset()
        self.say("back to the suggestion")

    @handler
    def _accept_clicked(self) -> None:
        i = self.accept()
        self.say(f"stored as example {i} in {self.store_path} ({len(self.prior)} examples; Undo accept removes it)")

    @handler
    def _undo_clicked(self) -> None:
        i = self.undo_accept()
        self.say(f"removed example {i} from {self.store_path} ({len(self.prior)} examples)")

    @handler
    def _synthesize_clicked(self) -> None:
        self.say("synthesizing ...")
        self.say_solved(self.synthesize().report)
