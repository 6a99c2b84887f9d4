"""sketchmotion: realistic, physics-respecting character motion from rough keyframed animation.

An implementation of Liu & Popovic, "Synthesis of Complex Dynamic Character Motion from Simple
Animations" (SIGGRAPH 2002). Conventions: SI units, Y up, quaternions (w, x, y, z), float64.

The package loads its parts on first use (``sm.preset``, ``sm.synthesize``...): importing it is
quick, so the command line answers ``--help`` and Ctrl-C at once.
"""
import importlib

from .errors import (BVHError, CharacterError, CharacterFileError, RenderError, SketchError,
                     SketchmotionError)

__version__ = "0.1.0"

_LAZY = {
    "character": ("PRESETS", "Character", "load_character", "preset", "resolve_character", "save_character"),
    "motion": ("Keyframe", "Motion", "Sketch", "load_keyframes", "load_sketch", "sketch_from_dict"),
    "synthesis": ("refine", "synthesize"),
    "solve": ("Solution", "SolveOptions", "SolveReport"),
    "explain": ("unmet_keys",),
}
_WHERE = {name: module for module, names in _LAZY.items() for name in names}


def __getattr__(name):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    try:                                  # a subpackage or module: sm.kinematics, sm.io ...
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as e:
        if e.name != f"{__name__}.{name}":
            raise
    raise AttributeError(f"module 'sketchmotion' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_WHERE))


__all__ = ["PRESETS", "BVHError", "Character", "CharacterError", "CharacterFileError", "Keyframe",
           "Motion", "RenderError", "Sketch", "SketchError", "SketchmotionError", "load_character",
           "load_keyframes", "load_sketch", "preset", "refine", "resolve_character", "save_character",
           "sketch_from_dict", "synthesize", "unmet_keys",
           "Solution", "SolveOptions", "SolveReport"]
