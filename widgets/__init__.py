"""ipywidgets front ends of sketchmotion: a keyframe sketcher, a transition-pose editor, a
stick-figure motion viewer and a 3D one (three.js). Each object shows itself when it is a
notebook cell's value, and its actions are plain methods too (``set_key``, ``move``,
``accept``, ``synthesize``), so scripts and tests drive them without a browser."""
from .sketcher import KeyframeSketcher
from .transition import TransitionPoseWidget
from .viewer import MotionViewer
from .viewer3d import Viewer3D

__all__ = ["KeyframeSketcher", "MotionViewer", "TransitionPoseWidget", "Viewer3D"]
