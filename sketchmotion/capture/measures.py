"""A jump as biomechanics measures it, the same on a captured clip and a synthesized motion.

Heights are the whole-body COM's above the floor, as fractions of the character's standing COM
height (its default pose above its lowest point), so a clip and a preset of other sizes compare.
For the first flight of a motion's stages: ``flight_s`` its length (frames x frame time),
``crouch`` the lowest COM in the ground stage before it, ``dip`` the lowest in the ground stage
after it, ``rise`` the highest COM in flight less the COM at the takeoff frame, and the knee and
hip flexion (deg, :func:`~sketchmotion.transitions.leg_flexion`) at the crouch's deepest frame.
"""
from __future__ import annotations

import numpy as np

from ..errors import SketchmotionError
from ..kinematics.chunked import com_path
from ..transitions import leg_flexion
from .sketch_from import standing_com_height

FIELDS = ("flight_s", "crouch", "dip", "rise", "knee_deg", "hip_deg")


def com_height_fraction(motion, floor: float = 0.0) -> np.ndarray:
    """(T,) the COM's height above ``floor`` over the standing COM height."""
    return (com_path(motion.character, motion.q)[:, 1] - floor) / standing_com_height(motion.character)


def jump_measures(motion, stages, floor: float = 0.0) -> dict:
    """The :data:`FIELDS` of the first flight among ``stages`` that has ground on both sides."""
    k = next((i for i, s in enumerate(stages) if s.kind == "flight" and 0 < i < len(stages) - 1
              and stages[i - 1].kind != "flight" and stages[i + 1].kind != "flight"), None)
    if k is None:
        raise SketchmotionError(f"{motion.name!r}: no flight with a ground stage before and after it to measure")
    before, fl, after = stages[k - 1], stages[k], stages[k + 1]
    y = com_height_fraction(motion, floor)
    low = before.first + int(np.argmin(y[before.first:before.last + 1]))
    knee, hip = leg_flexion(motion.character, motion.q[low:low + 1])
    return {"flight_s": (fl.last - fl.first + 1) / motion.fps,
            "crouch": float(y[low]),
            "dip": float(y[after.first:after.last + 1].min()),
            "rise": float(y[fl.first:fl.last + 1].max() - y[fl.first - 1]),
            "knee_deg": float(knee[0]), "hip_deg": float(hip[0])}


def com_rms(a, b) -> float:
    """RMS difference of two (T,) height-fraction curves over their common frames."""
    n = min(len(a), len(b))
    return float(np.sqrt(np.mean((np.asarray(a[:n]) - np.asarray(b[:n])) ** 2)))
