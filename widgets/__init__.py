"""ipywidgets front ends of sketchmotion: a keyframe sketcher, a transition-pose editor and a
motion viewer. Each object shows itself when it is a notebook cell's value, and its actions are
plain methods too (``set_key``, ``move``, ``accept``, ``synthesize``), so scripts and tests drive
them without a browser."""
from .sketcher import KeyframeSketcher
from .transition import TransitionPoseWidget
from .viewer import MotionViewer

__all__ = ["KeyframeSketcher", "MotionViewer", "TransitionPoseWidget"]
