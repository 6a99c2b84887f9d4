"""Constraint and stage detection (paper, section 4): positional and sliding constraints, stages."""
from .detector import DetectionError, default_min_frames, default_parts, detect
from .result import Contact, Detection, Stage

__all__ = ["Contact", "Detection", "DetectionError", "Stage", "default_min_frames", "default_parts", "detect"]
