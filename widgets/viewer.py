"""A viewer that plays one or more motions side by side (a sketch and its synthesized motion, say)
as stick figures, with a frame slider and Play."""
from __future__ import annotations

import html

import ipywidgets as W

from sketchmotion.motion import Motion
from sketchmotion.render.stick import Panel, png, shared_limits, stick_figure, travel_axis

from .base import View, handler, show_png


class MotionViewer(View):
    """``MotionViewer(sketch_motion, result, labels=("sketch", "synthesized"))``: the motions
    (same frame count) drawn at the slider's frame, one panel each, on one scale; with
    ``stages`` ((kind, first, last) ranges, a Solution's ``problem.stages``) the frame's stage is
    named beside the time; with a ``detection`` (a Solution's) its contacts active at the frame are
    drawn as squares (green positional, orange sliding, as in the video). Frames are drawn once
    and kept, so Play is smooth the second time."""

    def __init__(self, *motions: Motion, labels=None, axis: str | None = None, stages=(), detection=None):
        super().__init__()
        if not motions:
            raise ValueError("MotionViewer needs at least one motion")
        if any(not isinstance(m, Motion) for m in motions):
            raise TypeError("MotionViewer shows Motion objects (a Solution's .motion, a Sketch's .interpolate())")
        if len({m.n_frames for m in motions}) > 1:
            raise ValueError(f"the motions have different lengths: {[m.n_frames for m in motions]} frames")
        self.motions = motions
        self.stages = [tuple(s) for s in stages]
        self.contacts = tuple(detection.contacts) if detection is not None else ()
        self.labels = list(labels) if labels is not None else [m.name or f"motion {i + 1}" for i, m in enumerate(motions)]
        if len(self.labels) != len(motions):
            raise ValueError(f"{len(motions)} motions but {len(self.labels)} labels")
        first = motions[0]
        self.axis = axis or travel_axis(first.character, first.q)
        self.limits = shared_limits([(m.character, m.q) for m in motions], self.axis)
        self._cache: dict[int, bytes] = {}
        T = first.n_frames
        self.frame = W.IntSlider(value=0, min=0, max=T - 1, description="frame")
        self.play = W.Play(value=0, min=0, max=T - 1, interval=max(int(1000 / first.fps), 100), description="play")
        W.link((self.play, "value"), (self.frame, "value"))
        self.time = W.Label()
        self.image = W.Image(format="png")
        self.frame.observe(lambda _: self.show(self.frame.value), "value")
        self.widget = W.VBox([W.HBox([self.play, self.frame, self.time]), self.image, self.status])
        self.show(0)

    def picture(self, frame: int) -> bytes:
        """The PNG of ``frame`` (every motion's panel)."""
        if frame not in self._cache:
            on = tuple(c for c in self.contacts if c.first <= frame <= c.last)
            panels = [Panel(m.character, m.q[frame], label, limits=self.limits, contacts=on)
                      for m, label in zip(self.motions, self.labels)]
            self._cache[frame] = png(stick_figure(panels, self.axis, width=4.2, height=3.8))
        return self._cache[frame]

    @handler
    def show(self, frame: int) -> None:
        T = self.motions[0].n_frames
        if not 0 <= int(frame) < T:
            raise ValueError(f"frame {frame} is outside the motion (0..{T - 1})")
        show_png(self.image, self.picture(int(frame)))
        kind = next((k for k, a, b in self.stages if a <= frame <= b), None)
        self.time.value = f"t = {frame / self.motions[0].fps:.2f} s" + (f", {kind}" if kind else "")


def solution_viewer(sketch_motion: Motion, sol) -> MotionViewer:
    """The viewer of a synthesis: the sketch beside the Solution's motion, its stages named."""
    return MotionViewer(sketch_motion, sol.motion, labels=("sketch", f"synthesized ({sol.report.status})"),
                        stages=sol.problem.stages, detection=sol.detection)


def result_tabs(sketch_motion: Motion, sol, viewer: MotionViewer) -> W.Widget:
    """A synthesis shown two ways: the 3D viewer (the sketch faded under the result) and the
    frame-by-frame stick figures; the stick figures alone where the 3D viewer's JavaScript
    is not built."""
    from .viewer3d import BUNDLE, solution_viewer_3d
    if not BUNDLE.exists():
        return viewer.widget
    tabs = W.Tab(children=[solution_viewer_3d(sketch_motion, sol, width=900, height=420), viewer.widget])
    tabs.titles = ("3D", "frames")
    return tabs


def misses_html(sol) -> str:
    """The keys a Solution does not meet, and why (:func:`sketchmotion.explain.unmet_keys`)."""
    from sketchmotion.explain import TOL_DEG, TOL_M, describe, unmet_keys
    misses = unmet_keys(sol)
    tol = f"{100 * TOL_M:g} cm, {TOL_DEG:g} deg"
    if not misses:
        return f"<i>every key met ({tol})</i>"
    rows = "".join(f"<li>{html.escape(describe(m))}</li>" for m in misses)
    return f"<b>keys not met</b> ({tol}):<ul style='margin:2px 0'>{rows}</ul>"


def result_view(sketch_motion: Motion, sol, viewer: MotionViewer) -> tuple[W.Widget, W.HTML]:
    """What a widget's result box shows after a synthesis: :func:`result_tabs` and, below them,
    the keys not met (:func:`misses_html`)."""
    return result_tabs(sketch_motion, sol, viewer), W.HTML(misses_html(sol))
