"""Is a flight a free fall? The COM's vertical acceleration fitted over a stage.

In flight the centre of mass follows a parabola under gravity alone (paper, eq. 8), so on
captured motion a detected flight whose COM does not fall at g is held up, or pushed, by
something the kinematic detector cannot see (on the shared CMU Character Creator retargets: a
supporting foot whose captured pose lies well off the floor). On a sketch the fall is whatever
the animator drew; synthesis makes it g.
"""
from __future__ import annotations

import numpy as np

from ..kinematics.chunked import com_path

G = 9.81
MIN_FRAMES = 4             # a parabola through 3 frames fits any 3 heights
FREE_FALL_TOL = 3.0        # m/s^2 either side of -g: capture noise and the de Leva fit over 4+ frames


def com_heights(motion) -> np.ndarray:
    """(T,) the height of the whole-body COM (the character's mass model) in every frame."""
    return com_path(motion.character, motion.q)[:, 1]


def fitted_fall(y: np.ndarray, fps: float, first: int, last: int) -> float | None:
    """The second derivative (m/s^2) of the least-squares parabola through heights
    ``y[first..last]``; None for fewer than :data:`MIN_FRAMES` frames."""
    if last - first + 1 < MIN_FRAMES:
        return None
    t = np.arange(first, last + 1) / fps
    return float(2.0 * np.polyfit(t - t.mean(), y[first:last + 1], 2)[0])


def is_free_fall(fall: float, tol: float = FREE_FALL_TOL) -> bool:
    return abs(fall + G) <= tol


def not_falling_freely(stages, fps: float, min_seconds: float = 0.1) -> list:
    """The flight stages of at least ``min_seconds`` whose ``fall`` is not a free fall (shorter
    flights' parabolas rest on a few centimetres of COM travel)."""
    return [s for s in stages if s.fall is not None and (s.last - s.first + 1) / fps >= min_seconds
            and not is_free_fall(s.fall)]


def free_flights_only(detection, tol: float = FREE_FALL_TOL):
    """(detection, merged): ``detection`` with every flight whose COM does not fall at g (its
    fitted fall more than ``tol`` from -g, or too short to fit: fewer than :data:`MIN_FRAMES`)
    merged with its neighbours into one constrained stage (the kind of the stage before it, else
    after it; the bodies of both), and the merged flights as they were. Physics is the arbiter on
    captured motion: a span that the feet leave without a free fall is held up by what the
    detector cannot see (a toe captured off the floor), and a flight stage there would make the
    solve throw the body on a parabola that the performer never flew. ``detect`` still reports
    these flights (:func:`not_falling_freely`); this is the stage list that synthesis from a clip
    and cleaning use."""
    from dataclasses import replace

    from .result import Stage

    stages = list(detection.stages)
    bad = [s for s in stages if s.kind == "flight" and (s.fall is None or not is_free_fall(s.fall, tol))]
    if not bad or all(s.kind == "flight" for s in stages):
        return detection, []
    # each bad flight takes the kind of the constrained stage before it (else after it) and joins
    # it: the run of stages around it becomes one
    groups: list[list] = []
    for s in stages:
        if groups and (s in bad or groups[-1][-1] in bad):
            if s.kind == "flight" and s not in bad:
                groups.append([s])
            else:
                groups[-1].append(s)
        else:
            groups.append([s])
    out = []
    for g in groups:
        if len(g) == 1 and g[0] not in bad:
            out.append(g[0])
            continue
        kind = next((s.kind for s in g if s.kind != "flight"), None)
        if kind is None:                    # a bad flight between two good ones: keep it as it is
            out += g
            continue
        out.append(Stage(kind, g[0].first, g[-1].last, tuple(dict.fromkeys(b for s in g for b in s.bodies))))
    return replace(detection, stages=tuple(out)), bad
