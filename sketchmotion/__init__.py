"""sketchmotion: realistic, physics-respecting character motion from rough keyframed animation.

An implementation of Liu & Popovic, "Synthesis of Complex Dynamic Character Motion from Simple
Animations" (SIGGRAPH 2002). Conventions: SI units, Y up, quaternions (w, x, y, z), float64.
"""
from .character import PRESETS, Character, load_character, preset, resolve_character, save_character
from .errors import (BVHError, CharacterError, CharacterFileError, RenderError, SketchError,
                     SketchmotionError)
from .motion import Keyframe, Motion, Sketch, load_sketch, sketch_from_dict

__version__ = "0.1.0"


def __getattr__(name):          # the solver stack (torch, scipy) loads on first use
    if name == "synthesize":
        from .synthesis import synthesize
        return synthesize
    if name in ("Solution", "SolveOptions", "SolveReport"):
        from . import solve
        return getattr(solve, name)
    raise AttributeError(f"module 'sketchmotion' has no attribute {name!r}")


__all__ = ["PRESETS", "BVHError", "Character", "CharacterError", "CharacterFileError", "Keyframe",
           "Motion", "RenderError", "Sketch", "SketchError", "SketchmotionError", "load_character",
           "load_sketch", "preset", "resolve_character", "save_character", "sketch_from_dict", "synthesize",
           "Solution", "SolveOptions", "SolveReport"]
