"""The sketcher as an app (Voila's page, ``make app``): pick a shipped example or an empty
sketch on any preset, key it, synthesize it, pose its transitions; one sketcher on the page at a
time, with its result and its editor."""
from __future__ import annotations

import ipywidgets as W

from sketchmotion.character import PRESETS
from sketchmotion.examples import example_names

from .base import View, handler
from .sketcher import KeyframeSketcher

EMPTY = "(empty sketch)"
HOW = ("Pick a frame on the timeline, a DOF and its value, then <b>Key this value</b>; "
       "<b>Synthesize</b> solves for the physical motion (shown in 3D below, with the keys it "
       "misses and why); <b>Transition poses</b> opens the takeoff and landing poses to edit.")


class SketcherApp(View):
    """``SketcherApp("broad-jump", prior=...)``: what to do, an example picker (or an
    empty sketch on a chosen preset) and the :class:`KeyframeSketcher` of the choice."""

    def __init__(self, example: str = "broad-jump", prior="default"):
        super().__init__()
        names = example_names()
        if example not in names:
            raise ValueError(f"unknown example {example!r}; the examples are: {', '.join(names)}")
        self.prior = prior
        self.example = W.Dropdown(options=[*names, EMPTY], value=example, description="sketch")
        self.character = W.Dropdown(options=list(PRESETS), value="adult-male", description="character",
                                    disabled=True)
        self.load_button = W.Button(description="Open", icon="folder-open", layout=W.Layout(width="auto"))
        self.example.observe(lambda _: setattr(self.character, "disabled", self.example.value != EMPTY), "value")
        self.load_button.on_click(lambda _: self._open_clicked())
        self.body = W.VBox()
        self.widget = W.VBox([W.HTML(f"<p style='max-width:900px'>{HOW}</p>"),
                              W.HBox([self.example, self.character, self.load_button]), self.status, self.body],
                             layout=W.Layout(max_width="1000px"))
        self.open(example)

    def open(self, example: str | None, character: str = "adult-male") -> KeyframeSketcher:
        """The sketcher of ``example`` (None: an empty sketch of ``character``), replacing the one shown."""
        if example is None:
            self.sketcher = KeyframeSketcher(character=character, prior=self.prior)
        else:
            self.sketcher = KeyframeSketcher(example, prior=self.prior)
        self.body.children = (self.sketcher.widget,)
        return self.sketcher

    @handler
    def _open_clicked(self) -> None:
        choice = self.example.value
        self.open(None if choice == EMPTY else choice, self.character.value)
        self.say(f"opened {choice if choice != EMPTY else 'an empty sketch of ' + self.character.value}")
