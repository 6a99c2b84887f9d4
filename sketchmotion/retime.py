"""The relative timing of a sketch's phases (paper, section 9: "the animator can also change the
relative timing between each phase"): stretch or shrink detected stages before the solve.

A stage over frames ``first..last`` lasts ``(last - first + 1) / fps`` seconds: it spans the
half-frames either side of its frames, so the stages tile the motion. Retiming maps time
piecewise linearly, each stage's span onto its new length, and moves every keyframe with it
(rounded to a frame); the keys' values stay as they are. The stages then found on the retimed
sketch are the old ones with their new lengths (to a frame: detection reads the new
interpolation), and a flight's new duration sets its height (physics: the rise is g T^2 / 8).
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from .detect import Detection
from .errors import SketchError
from .motion import Keyframe, Sketch


def stage_durations(detection: Detection) -> list[float]:
    """Each stage's length in seconds (see the module docstring)."""
    return [(s.last - s.first + 1) / detection.fps for s in detection.stages]


def parse_durations(items) -> dict[int, float]:
    """``K=SECONDS`` strings (the CLI's ``--stage-duration``) as {stage index: seconds};
    ValueError naming the item that is not one."""
    out = {}
    for item in items or ():
        k, sep, v = str(item).partition("=")
        try:
            if not sep:
                raise ValueError
            out[int(k)] = float(v)
        except ValueError:
            raise ValueError(f"--stage-duration {item!r}: write STAGE=SECONDS, e.g. 1=0.4 for the second stage") from None
    return out


def retime_sketch(sketch: Sketch, detection: Detection, durations: dict[int, float]) -> Sketch:
    """``sketch`` with stage ``k`` of ``detection`` (its stages, in order from 0) lasting
    ``durations[k]`` seconds, the other stages as they are. SketchError for a stage that does not
    exist, a duration that is not a positive number of at least one frame, or two keyframes that
    would fall on one frame."""
    stages = detection.stages
    fps = sketch.fps
    for k, sec in durations.items():
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or not 0 <= k < len(stages):
            raise SketchError(f"sketch {sketch.name!r}: no stage {k!r} to retime; its stages are "
                              + ", ".join(f"{i} {s.kind} ({(s.last - s.first + 1) / fps:.3g} s)" for i, s in enumerate(stages)))
        if isinstance(sec, bool) or not isinstance(sec, numbers.Real) or not math.isfinite(sec) or sec * fps < 1 - 1e-9:
            raise SketchError(f"sketch {sketch.name!r}: stage {k} ({stages[k].kind}) needs a duration of at least one "
                              f"frame ({1 / fps:.3g} s), got {sec!r}")
    # the stages' spans in frame time (half-frames either side) and their new lengths
    old = np.array([s.first - 0.5 for s in stages] + [stages[-1].last + 0.5])
    lengths = np.diff(old)
    new_lengths = np.array([durations.get(k, lengths[k] / fps) * fps for k in range(len(stages))])
    new = np.concatenate([[old[0]], old[0] + np.cumsum(new_lengths)])
    n_frames = int(round(new[-1] + 0.5))
    frames = [int(round(float(np.interp(k.frame, old, new)))) for k in sketch.keyframes]
    for (a, ka), (b, kb) in zip(zip(frames, sketch.keyframes), zip(frames[1:], sketch.keyframes[1:])):
        if a == b:
            raise SketchError(f"sketch {sketch.name!r}: retimed, the keyframes at frames {ka.frame} and {kb.frame} "
                              f"both fall on frame {a}; give their stage more time")
    keys = tuple(Keyframe(min(f, n_frames - 1), k.values, k.hard) for f, k in zip(frames, sketch.keyframes))
    return Sketch(sketch.character, n_frames, fps, keys, sketch.name, sketch.parts, sketch.character_ref,
                  sketch.segment_speed)
