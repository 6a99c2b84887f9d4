"""Detection's settings as one value, for the callers that pass them on (synthesis, the CLI)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DetectOptions:
    """Settings of :func:`~sketchmotion.detect.detect` (the paper's names, section 4).

    Attributes:
        parts: the constrainable bodies (None: the sketch's parts, else feet, toes and hands).
        n: the minimal frames of a constraint (None: 50 ms of frames, at least 2).
        e: the intersection tolerance (m, 0.01).
        support_tol: how near the floor a contact supports the body (m, 0.05).
        min_hold: how long a hand held above the floor must stay to be a bar (s, 0.3).
        smooth: Gaussian smoothing of the parts' paths before detection (frames, 0).
        noise_tol: raise ``e`` to four times the parts' measured jitter where larger (False).
    """
    parts: tuple[str, ...] | None = None
    n: int | None = None
    e: float = 0.01
    support_tol: float = 0.05
    min_hold: float = 0.3
    smooth: float = 0.0
    noise_tol: bool = False

    def __post_init__(self):
        if self.parts is not None:
            if isinstance(self.parts, str) or not all(isinstance(p, str) for p in self.parts):
                raise TypeError(f"parts must be body names, got {self.parts!r}")
            object.__setattr__(self, "parts", tuple(self.parts))

    def arguments(self, sketch_parts=()) -> dict:
        """Keyword arguments of :func:`~sketchmotion.detect.detect`: these settings, the parts
        falling back on ``sketch_parts`` (then on the default)."""
        parts = self.parts if self.parts is not None else (tuple(sketch_parts) or None)
        return {"parts": None if parts is None else list(parts), "n": self.n, "e": self.e,
                "support_tol": self.support_tol, "min_hold": self.min_hold, "smooth": self.smooth,
                "noise_tol": self.noise_tol}
