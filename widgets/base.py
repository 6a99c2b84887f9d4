"""What the widgets share: the ipywidgets box they show, a status line, and handlers that report
a user's mistake there instead of raising into the notebook's log."""
from __future__ import annotations

import functools
import html
import math
import struct
from contextlib import contextmanager

import ipywidgets as W

from sketchmotion.errors import SketchmotionError

# the mistakes a user can make in a widget (a bad value, an impossible sketch): shown, not raised
USER_ERRORS = (SketchmotionError, ValueError, RuntimeError)


class View:
    """A widget made of ipywidgets: ``self.widget`` (set by the subclass) is what a notebook
    shows when the object is the cell's value; ``self.status`` says what happened last."""

    widget: W.Widget

    def __init__(self):
        self.status = W.HTML("")
        self.error: str | None = None          # the last handler's error message, None after a success

    def _repr_mimebundle_(self, **kwargs):
        return self.widget._repr_mimebundle_(**kwargs)

    def say_solved(self, report) -> None:
        """The status line after a synthesis: its status, steps, time and objective."""
        r = report
        self.say(f"{r.status}: {r.iterations} iterations, {r.seconds:.1f} s, objective {r.objective:.3f}",
                 error=r.status not in ("converged", "max_iterations"))

    def say(self, text: str, error: bool = False) -> None:
        self.error = text if error else None
        color = "#b00020" if error else "#2e7d32"
        self.status.value = f'<span style="color:{color}">{html.escape(text)}</span>'


def handler(fn):
    """A widget callback (button click or value change) whose user errors go to the status line."""
    @functools.wraps(fn)
    def run(self, *args, **kwargs):
        try:
            return fn(self, *args, **kwargs)
        except USER_ERRORS as e:
            self.say(str(e), error=True)
    return run


def show_png(image: W.Image, data: bytes) -> None:
    """Puts PNG ``data`` in ``image`` at its own pixel width (an Image widget otherwise stretches
    to fill the cell, and a stick figure blurs)."""
    image.value = data
    image.width = str(struct.unpack(">I", data[16:20])[0])        # the IHDR chunk's width


@contextmanager
def solving(box: W.Box):
    """``box``'s result hidden behind a note while a solve runs, shown again if the solve fails."""
    before = box.children
    box.children = (W.HTML("<i>solving: the previous result is hidden until this one is done</i>"),)
    try:
        yield
    except BaseException:
        box.children = before
        raise


def solve_progress(bar: W.FloatProgress, options=None, then=None):
    """The solver callback that moves ``bar`` with the solve itself, not against its step cap:
    half the penalty continuation (log mu from mu0 to mu_max), half the constraint violation's
    fall from the first step's to 1e-6 (log scale), never backwards, below 95% until the solve
    returns; its label says the violation. ``then`` (a caller's callback) is called after."""
    from sketchmotion.solve import SolveOptions
    opt = options or SolveOptions()
    bar.value, bar.bar_style, bar.description = 0.0, "", "solve"
    first: dict = {}

    def step(info):
        v = max(float(info["violation"]), 1e-12)
        v0 = first.setdefault("violation", max(v, 1e-5))
        stage = (math.log(max(info["mu"], opt.mu0) / opt.mu0) / math.log(opt.mu_max / opt.mu0)
                 if opt.mu_max > opt.mu0 else 1.0)
        fall = math.log(v0 / v) / math.log(v0 / 1e-6)
        bar.value = max(bar.value, 0.95 * min(max(0.5 * stage + 0.5 * fall, 0.0), 1.0))
        bar.description = f"viol {v:.0e}"
        return then(info) if then is not None else None
    return step


def solved(bar: W.FloatProgress, report) -> None:
    """``bar`` full, green when the solve converged, amber otherwise."""
    bar.value = 1.0
    bar.bar_style = "success" if report.status == "converged" else "warning"
    bar.description = report.status
