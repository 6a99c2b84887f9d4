"""Detected constraints and stages as plain, JSON-serializable data."""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import DetectionError
from .environment import Environment, environment

SHAPES = ("point", "line", "plane")
CATEGORIES = ("positional", "sliding")
STAGE_KINDS = ("ground", "hands", "bar", "flight")


@dataclass(frozen=True)
class Contact:
    """A constraint on one body over frames ``first..last`` (inclusive).

    positional: the body's ``shape`` (point, line or plane, given in the body frame by
    ``local_point`` and ``local_axis`` = line direction or plane normal) stays fixed at the
    world ``world_point``/``world_axis``. sliding: the body point ``local_point`` stays on the
    world line (``world_axis`` = direction) or plane (``world_axis`` = normal) through
    ``world_point``. ``residual`` is the largest deviation (m) over the frames; ``support``
    says whether the contact holds the body up, ``surface`` the height of the horizontal plane it
    rests on (the floor's, a step's; None for a bar grip or no support)."""

    body: str
    category: str
    shape: str
    first: int
    last: int
    local_point: tuple[float, float, float]
    local_axis: tuple[float, float, float] | None
    world_point: tuple[float, float, float]
    world_axis: tuple[float, float, float] | None
    residual: float
    support: bool = True
    surface: float | None = None

    def __post_init__(self):   # plain Python numbers, so the data is JSON as it stands
        object.__setattr__(self, "first", int(self.first))
        if self.surface is not None:
            object.__setattr__(self, "surface", float(self.surface))
        object.__setattr__(self, "last", int(self.last))
        object.__setattr__(self, "residual", float(self.residual))
        object.__setattr__(self, "support", bool(self.support))

    @property
    def frames(self) -> range:
        return range(self.first, self.last + 1)


@dataclass(frozen=True)
class Stage:
    """A constrained (``ground``, ``hands``, ``bar``) or unconstrained (``flight``) stage over
    frames ``first..last``; ``bodies`` are the constrained bodies. ``fall`` (flights of 4 frames
    or more): the vertical acceleration (m/s^2) of the parabola fitted to the motion's COM
    height over the stage; a free fall is -9.81 (:mod:`sketchmotion.detect.fall`)."""

    kind: str
    first: int
    last: int
    bodies: tuple[str, ...] = ()
    fall: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "first", int(self.first))
        object.__setattr__(self, "last", int(self.last))
        object.__setattr__(self, "bodies", tuple(str(b) for b in self.bodies))
        if self.fall is not None:
            object.__setattr__(self, "fall", float(self.fall))

    @property
    def constrained(self) -> bool:
        return self.kind != "flight"


@dataclass(frozen=True)
class Detection:
    """Result of :func:`sketchmotion.detect.detect`: contacts, stages, transitions, parameters."""

    contacts: tuple[Contact, ...]
    stages: tuple[Stage, ...]
    n_frames: int
    fps: float
    params: dict = field(default_factory=dict)

    @property
    def transitions(self) -> list[int]:
        """Frames where a stage ends and the next begins (the last frame of each stage but the last)."""
        return [s.last for s in self.stages[:-1]]

    def in_flight(self):
        """Boolean array (T,): frame lies in a flight stage."""
        import numpy as np
        out = np.zeros(self.n_frames, bool)
        for s in self.stages:
            if s.kind == "flight":
                out[s.first:s.last + 1] = True
        return out

    @property
    def environment(self) -> Environment:
        """The floor, raised planes and bars the supporting contacts rest on
        (:func:`sketchmotion.detect.environment.environment`)."""
        return environment(self)

    def stage_bands(self) -> list[tuple[str, int, int]]:
        return [(s.kind, s.first, s.last) for s in self.stages]

    def to_dict(self) -> dict:
        return {"format": "sketchmotion-detection", "version": 1, "n_frames": self.n_frames, "fps": self.fps,
                "params": self.params, "contacts": [asdict(c) for c in self.contacts],
                "stages": [asdict(s) for s in self.stages], "transitions": self.transitions,
                "environment": self.environment.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> "Detection":
        """The detection of a :meth:`to_dict` document (``detect --json``); DetectionError for
        anything else."""
        def tup(x):
            return None if x is None else tuple(x)
        if not isinstance(d, dict) or d.get("format") != "sketchmotion-detection":
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise DetectionError(f"not a sketchmotion detection (format {got!r})")
        try:
            contacts = tuple(Contact(**{**c, "local_point": tup(c["local_point"]), "local_axis": tup(c["local_axis"]),
                                        "world_point": tup(c["world_point"]), "world_axis": tup(c["world_axis"])})
                             for c in d["contacts"])
            stages = tuple(Stage(s["kind"], s["first"], s["last"], tuple(s["bodies"]), s.get("fall"))
                           for s in d["stages"])
            return cls(contacts, stages, d["n_frames"], d["fps"], d.get("params", {}))
        except (KeyError, TypeError, ValueError) as e:
            raise DetectionError(f"a damaged detection document: {type(e).__name__}: {e}") from None

    def save(self, path: str | os.PathLike) -> None:
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        os.replace(tmp, path)
