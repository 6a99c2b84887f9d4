"""Physical and practical bounds on what sketchmotion reads, checked where input enters.

Finite is not enough: a root translation of 1e308 m or a frame time of 1e-300 s is a finite
number that overflows or underflows the numerics downstream. Each reader (BVH, sketch,
character file, the public API) refuses values outside these bounds with its own error naming
the file, the line or field and the bound. Long inputs inside the hard limits but heavy to
process warn (:class:`LimitWarning`) with the estimated memory and time; the hard frame limits
are options (``max_frames=``, ``--max-frames``) a user can raise.
"""
from __future__ import annotations

import math
import warnings

#: largest length of a body part: an offset, a COM, a shape's extent (m)
BODY_SIZE_M = 10.0
#: smallest radius or half extent of a collision shape (m)
SHAPE_MIN_M = 1e-4
#: one body's largest mass (kg)
BODY_MASS_KG = 10_000.0
#: a character's total mass (kg)
TOTAL_MASS_KG = (1.0, 10_000.0)
#: sampling rate of a motion or sketch (frames per second); a BVH Frame Time is its inverse
FPS = (1.0, 10_000.0)
#: largest distance of a position from the origin (m)
POSITION_M = 1e5
#: largest Euler angle of a DOF (rad; BVH rotation channels: the same in degrees)
ANGLE_RAD = 1e4
#: deepest joint nesting of a hierarchy (a human is about 10 deep)
MAX_DEPTH = 256
#: a sketch's frames: warn above, refuse above (the solver's memory grows with the frames)
SKETCH_FRAMES_WARN, SKETCH_FRAMES_MAX = 2_000, 20_000
#: a clip's frames (BVH): warn above, refuse above
CLIP_FRAMES_WARN, CLIP_FRAMES_MAX = 200_000, 5_000_000

# per-frame costs on the 51-DOF adult: the broad jump stretched from 60 to 240 frames adds
# 1.74 MB per frame to the solve's peak; its time grows a little faster than the frames
_SOLVE_MB_PER_FRAME, _SOLVE_S_PER_FRAME = 1.75, 0.15
# physics and detection on a long clip (benchmarks/long_clip_bench.py): peak bytes and seconds
# per channel value of the file
_CLIP_BYTES_PER_VALUE = 52.0
_CLIP_S_PER_MVALUE = 22.0


class LimitWarning(UserWarning):
    """A legitimate but heavy input: the message gives the estimated memory and time."""


def fps_in_range(fps) -> bool:
    return isinstance(fps, (int, float)) and not isinstance(fps, bool) and math.isfinite(fps) \
        and FPS[0] <= fps <= FPS[1]


def total_mass_problem(total: float) -> str | None:
    """Why a character's total mass (kg) is outside :data:`TOTAL_MASS_KG`, or None."""
    lo, hi = TOTAL_MASS_KG
    if not (math.isfinite(total) and lo <= total <= hi):
        return f"the bodies' masses add up to {total:g} kg; a character weighs {lo:g} to {hi:,.0f} kg"
    return None


def check_frames(n: int, limit: int | None, default: int, what: str, option: str) -> int:
    """The hard frame limit (``limit``, else ``default``) as an int; raises ValueError past it."""
    if limit is None:
        limit = default
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ValueError(f"{option} must be a positive whole number of frames, got {limit!r}")
    if n > limit:
        raise ValueError(f"{what} has {n:,} frames, more than the limit of {limit:,}; "
                         f"raise it with {option} if this is meant")
    return limit


def warn_sketch_size(n_frames: int, name: str) -> None:
    """A LimitWarning with the solve's estimated memory and time for a long sketch."""
    if n_frames > SKETCH_FRAMES_WARN:
        warnings.warn(f"{name}: {n_frames:,} frames: the solve needs about "
                      f"{n_frames * _SOLVE_MB_PER_FRAME / 1024:.1f} GB and {n_frames * _SOLVE_S_PER_FRAME / 60:.0f} min "
                      "or more", LimitWarning, stacklevel=3)


def warn_clip_size(n_frames: int, n_channels: int, name: str) -> None:
    """A LimitWarning with the estimated memory and time of physics or detection on a long clip."""
    if n_frames > CLIP_FRAMES_WARN:
        values = n_frames * n_channels
        warnings.warn(f"{name}: {n_frames:,} frames of {n_channels} channels: physics or detection needs about "
                      f"{values * _CLIP_BYTES_PER_VALUE / 2**30:.1f} GB and {values / 1e6 * _CLIP_S_PER_MVALUE / 60:.0f} min",
                      LimitWarning, stacklevel=3)
