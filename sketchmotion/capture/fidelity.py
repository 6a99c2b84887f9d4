"""How close synthesis comes to a real performer: a clip's sparse sketch synthesized and set
beside the clip, measure by measure (:mod:`.measures`), and the COM height curves' RMS."""
from __future__ import annotations

from dataclasses import replace

from ..detect.fall import free_flights_only
from .clip import resample
from .measures import FIELDS, com_height_fraction, com_rms, jump_measures
from .sketch_from import clip_detection, clip_window, sketch_from_clip


def clip_stages(motion, detection, first: int, last: int) -> list:
    """The clip's stages with physics as the arbiter, cut to frames first..last and counted from first."""
    return [replace(s, first=max(s.first, first) - first, last=min(s.last, last) - first)
            for s in free_flights_only(detection)[0].stages if s.last >= first and s.first <= last]


def compare(motion, *, character="adult-male", flight: int = 0, flights: int = 1, fps: float = 30.0,
            detection=None, **synthesis) -> dict:
    """Synthesize the root-keyed sketch of ``motion``'s flights ``flight..`` (:func:`sketch_from_clip`)
    with the ``synthesis`` options of :func:`~sketchmotion.synthesize`, and measure both: {'real',
    'synthesized' (dicts of :data:`FIELDS`), 'com_rms' (fraction of standing COM height),
    'solution', 'sketch', 'window' (first, last clip frames)}."""
    from ..synthesis import synthesize

    det = clip_detection(motion, detection)
    floor = det.params["ground"]
    first, last, _ = clip_window(motion, det, flight, flights)
    sk = sketch_from_clip(motion, det, character, "root", fps=fps, frames=(first, last))
    real = jump_measures(motion.frames(first, last + 1), clip_stages(motion, det, first, last), floor)
    sol = synthesize(sk, progress=False, **synthesis)
    syn = jump_measures(sol.motion, sol.detection.stages)
    rms = com_rms(com_height_fraction(resample(motion, fps, first, last), floor), com_height_fraction(sol.motion))
    return {"real": real, "synthesized": syn, "com_rms": rms, "solution": sol, "sketch": sk,
            "window": (first, last), "fields": FIELDS}
