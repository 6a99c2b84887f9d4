"""Constraint and stage detection (paper, section 4): positional and sliding constraints, stages."""
from .detector import DetectionError, default_min_frames, default_parts, detect
from .environment import Bar, Environment, Plane
from .options import DetectOptions
from .result import Contact, Detection, Stage

__all__ = ["Bar", "Contact", "DetectOptions", "Detection", "DetectionError", "Environment", "Plane", "Stage",
           "default_min_frames", "default_parts", "detect"]
