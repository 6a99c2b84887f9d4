"""Motion (dense poses) and Sketch (keyframes with partial DOF assignments).

``Motion(character, q, fps)``: q is (T, n) float64 in the character's DOF layout.
``Sketch``: keyframes that each set some DOFs, e.g. a broad jump that sets only the root
translation at takeoff, peak and landing; :meth:`Sketch.interpolate` fills in the rest (PCHIP
splines for scalar DOFs, slerp for quaternion joints, holding values before the first and after
the last keyframe, the default pose for DOFs no keyframe sets).

Sketch files are JSON (``.json``) or TOML (``.toml``, read only)::

    {"format": "sketchmotion-sketch", "version": 1, "name": "broad-jump",
     "character": "adult-male", "fps": 30, "frames": 46,
     "keyframes": [{"frame": 15, "values": {"pelvis:tx": 0.0, "pelvis:ty": 0.92, "pelvis:tz": 0.0}},
                   {"frame": 26, "values": {"pelvis:quat": [1, 0, 0, 0]}}],
     "parts": ["l_foot", "r_foot"]}

``character`` is a preset name, a character file path (relative to the sketch file) or an
inline character object (see :mod:`sketchmotion.character.fileformat`).
"""
from __future__ import annotations

import difflib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.interpolate import PchipInterpolator
from scipy.spatial.transform import Rotation, Slerp

from .character import Character, character_from_dict, character_to_dict, preset, resolve_character
from .character.presets import PRESETS
from .errors import CharacterError, CharacterFileError, SketchError
from .limits import (ANGLE_RAD, FPS, POSITION_M, SKETCH_FRAMES_MAX, check_frames, fps_in_range,
                     warn_sketch_size)
from .rotations_numpy import hemisphere_continuous

SKETCH_FORMAT = "sketchmotion-sketch"
SKETCH_VERSION = 1


@dataclass(frozen=True, eq=False)
class Motion:
    """A sampled motion: ``q`` (T, n) float64 at ``fps`` frames per second."""

    character: Character
    q: np.ndarray
    fps: float
    name: str = ""

    def __post_init__(self):
        q = self.q
        # a read-only float64 array is adopted as it is (a long clip's poses are not copied)
        if not (isinstance(q, np.ndarray) and q.dtype == np.float64 and not q.flags.writeable
                and q.flags.c_contiguous):
            q = np.array(q, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != self.character.n_dofs:
            raise ValueError(f"q must have shape (T, {self.character.n_dofs}) for character "
                             f"{self.character.name!r}, got {q.shape}")
        if q.shape[0] == 0:
            raise ValueError("a motion needs at least one frame")
        if not np.all(np.isfinite(q)):
            bad = np.argwhere(~np.isfinite(q))[0]
            raise ValueError(f"q has a non-finite value at frame {bad[0]}, DOF "
                             f"{self.character.dof_names[bad[1]]!r}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be positive, got {self.fps}")
        if not fps_in_range(self.fps):
            raise ValueError(f"fps {self.fps:g} is outside {FPS[0]:g} .. {FPS[1]:,.0f} frames per second")
        q.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "fps", float(self.fps))

    @property
    def n_frames(self) -> int:
        return self.q.shape[0]

    @property
    def duration(self) -> float:
        return (self.n_frames - 1) / self.fps

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.fps

    def tensor(self, requires_grad: bool = False) -> torch.Tensor:
        return torch.tensor(self.q, dtype=torch.float64, requires_grad=requires_grad)

    def physics(self) -> dict[str, np.ndarray]:
        """COM, COM velocity, linear and angular momentum per frame (numpy, SI, world frame)."""
        from .kinematics.chunked import motion_physics

        return motion_physics(self.character, self.q, self.fps)

    def frames(self, start: int, stop: int) -> "Motion":
        return Motion(self.character, self.q[start:stop], self.fps, self.name)


@dataclass(frozen=True)
class Keyframe:
    """Values set at one frame: scalar DOFs by name ('pelvis:ty', 'l_shank:rx') and whole
    quaternion joints as 'body:quat' -> [w, x, y, z]. A ``hard`` keyframe is a constraint of the
    synthesis; a soft one (the default: the paper's sketch only guides, eq. 12 constrains the
    environment, transition poses and momentum) is a weighted objective term."""

    frame: int
    values: dict[str, Any]
    hard: bool = False


@dataclass(frozen=True, eq=False)
class Sketch:
    """A rough animation: keyframes over ``n_frames`` frames at ``fps``. ``segment_speed``
    (rad/s; None: none) is the fastest a body may turn between frames that synthesis holds
    this sketch to unless told otherwise (:func:`~sketchmotion.synthesize`): the skater's fast
    arm swing at landing otherwise plays 4.96 mm off its ballistic COM path between the frames."""

    character: Character
    n_frames: int
    fps: float
    keyframes: tuple[Keyframe, ...] = ()
    name: str = ""
    parts: tuple[str, ...] = ()
    character_ref: str | None = field(default=None, compare=False)
    segment_speed: float | None = None

    def __post_init__(self):
        if isinstance(self.n_frames, bool) or not isinstance(self.n_frames, (int, np.integer)) or self.n_frames < 1:
            raise SketchError(f"frames: a sketch needs a positive whole number of frames, got {self.n_frames!r}")
        if isinstance(self.fps, bool) or not (isinstance(self.fps, (int, float)) and math.isfinite(self.fps)
                                              and self.fps > 0):
            raise SketchError(f"fps must be a positive number, got {self.fps!r}")
        if not fps_in_range(self.fps):
            raise SketchError(f"fps: {self.fps:g} is outside {FPS[0]:g} .. {FPS[1]:,.0f} frames per second")
        kfs = tuple(sorted((_check_keyframe(self.character, self.n_frames, k) for k in self.keyframes),
                           key=lambda k: k.frame))
        frames = [k.frame for k in kfs]
        if len(set(frames)) != len(frames):
            raise SketchError(f"two keyframes at frame {next(f for f in frames if frames.count(f) > 1)}; "
                              "merge their values into one keyframe")
        for p in self.parts:
            if p not in self.character.body_names:
                raise SketchError(f"parts: unknown body {p!r}; bodies: {', '.join(self.character.body_names)}")
        object.__setattr__(self, "keyframes", kfs)
        object.__setattr__(self, "parts", tuple(self.parts))
        v = self.segment_speed
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0):
            raise SketchError(f"segment_speed: the fastest a body may turn, a positive number of rad/s (or absent), "
                              f"got {v!r}")

    def interpolate(self) -> Motion:
        """The dense motion of this sketch (see the module docstring for the rules)."""
        ch = self.character
        T = self.n_frames
        q = np.tile(ch.default_q(), (T, 1))
        frames = np.arange(T, dtype=float)
        scalar: dict[str, list] = {}
        quats: dict[str, list] = {}
        for k in self.keyframes:
            for name, v in k.values.items():
                if name.endswith(":quat"):
                    quats.setdefault(name[:-5], []).append((k.frame, np.asarray(v, float)))
                else:
                    scalar.setdefault(name, []).append((k.frame, float(v)))
        for name, keys in scalar.items():
            col = ch.dof_index(name)
            f = np.array([a for a, _ in keys], float)
            v = np.array([b for _, b in keys], float)
            if len(f) == 1:
                q[:, col] = v[0]
            else:
                q[:, col] = PchipInterpolator(f, v)(np.clip(frames, f[0], f[-1]))
        for body, keys in quats.items():
            s = ch.dof_index(f"{body}:qw")
            f = np.array([a for a, _ in keys], float)
            Q = np.array([b / np.linalg.norm(b) for _, b in keys])
            if len(f) == 1:
                q[:, s:s + 4] = Q[0]
            else:
                rots = Rotation.from_quat(Q, scalar_first=True)
                out = Slerp(f, rots)(np.clip(frames, f[0], f[-1])).as_quat(scalar_first=True)
                q[:, s:s + 4] = hemisphere_continuous(out)
        return Motion(ch, q, self.fps, self.name)

    # ----- files ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        if self.character_ref is not None:
            char: Any = self.character_ref
        elif self.character.name in PRESETS and _same_as_preset(self.character):
            char = self.character.name
        else:
            char = character_to_dict(self.character)
        kfs = []
        for k in self.keyframes:
            vals = {n: (list(map(float, v)) if n.endswith(":quat") else float(v)) for n, v in k.values.items()}
            kfs.append({"frame": int(k.frame), "values": vals, **({"hard": True} if k.hard else {})})
        d = {"format": SKETCH_FORMAT, "version": SKETCH_VERSION, "name": self.name,
             "character": char, "fps": self.fps, "frames": int(self.n_frames), "keyframes": kfs}
        if self.parts:
            d["parts"] = list(self.parts)
        if self.segment_speed is not None:
            d["segment_speed"] = float(self.segment_speed)
        return d

    def save(self, path: str | os.PathLike) -> None:
        """Write the sketch as JSON (atomically) to a ``.json`` path: TOML is read only, and a
        file of another suffix would not load back."""
        path = Path(path)
        if path.suffix.lower() != ".json":
            raise SketchError(f"{path}: sketches are written as JSON, so give a .json path (TOML is read only)")
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        os.replace(tmp, path)


def _same_as_preset(ch: Character) -> bool:
    return character_to_dict(ch) == character_to_dict(preset(ch.name))


def _check_keyframe(ch: Character, n_frames: int, k: Keyframe) -> Keyframe:
    if not isinstance(k.frame, (int, np.integer)) or isinstance(k.frame, bool):
        raise SketchError(f"keyframe frame must be a whole number, got {k.frame!r}")
    if not 0 <= k.frame < n_frames:
        raise SketchError(f"keyframe at frame {k.frame} lies outside the motion (frames 0..{n_frames - 1})")
    if not isinstance(k.values, dict):
        raise SketchError(f"keyframe at frame {k.frame}: values must be an object of DOF name: value "
                          f"(e.g. {{\"pelvis:ty\": 0.9}}), got {type(k.values).__name__} {_short(k.values)}")
    if not k.values:
        raise SketchError(f"keyframe at frame {k.frame} sets no values")
    out = {}
    for name, v in k.values.items():
        if not isinstance(name, str):
            raise SketchError(f"keyframe {k.frame}: DOF names must be strings, got {name!r}")
        if name.endswith(":quat"):
            body = name[:-5]
            if body not in ch.body_names or ch.body(body).joint.type not in ("ball", "free"):
                raise SketchError(f"keyframe {k.frame}: {name!r}: no quaternion joint on body {body!r}"
                                  + _suggest(body, ch.body_names))
            arr = np.asarray(v, dtype=object)
            if arr.shape != (4,) or not all(_finite(x) for x in arr):
                raise SketchError(f"keyframe {k.frame}: {name!r} must be 4 finite numbers [w, x, y, z]")
            if np.linalg.norm(np.asarray(v, float)) < 1e-9:
                raise SketchError(f"keyframe {k.frame}: {name!r} is a zero quaternion")
            out[name] = tuple(float(x) for x in v)
            continue
        if name not in ch.dof_names:
            raise SketchError(f"keyframe {k.frame}: unknown DOF {name!r}" + _suggest(name, ch.dof_names))
        if name.split(":")[1] in ("qw", "qx", "qy", "qz"):
            raise SketchError(f"keyframe {k.frame}: {name!r} is part of a quaternion; set the whole "
                              f"joint as '{name.split(':')[0]}:quat': [w, x, y, z]")
        if not _finite(v):
            raise SketchError(f"keyframe {k.frame}: {name!r} must be a finite number, got {v!r}")
        translation = name.split(":")[1] in ("tx", "ty", "tz")
        bound = POSITION_M if translation else ANGLE_RAD
        if abs(v) > bound:
            raise SketchError(f"keyframe {k.frame}: {name!r} = {v:g} is beyond {bound:g} "
                              f"{'m' if translation else 'rad'}")
        out[name] = float(v)
    if not isinstance(k.hard, bool):
        raise SketchError(f"keyframe {k.frame}: 'hard' must be true or false, got {k.hard!r}")
    return Keyframe(int(k.frame), out, k.hard)


def _short(x) -> str:
    r = repr(x)
    return r if len(r) <= 40 else r[:37] + "..."


def _finite(x) -> bool:
    return isinstance(x, (int, float, np.floating, np.integer)) and not isinstance(x, bool) and math.isfinite(x)


def _suggest(name: str, options) -> str:
    close = difflib.get_close_matches(name, list(options), n=3)
    return f"; did you mean {', '.join(map(repr, close))}?" if close else ""


def sketch_from_dict(data: Any, base_dir: str | os.PathLike | None = None, source: str = "sketch",
                     max_frames: int | None = None) -> Sketch:
    """Build a Sketch from its file form (see the module docstring); more than ``max_frames``
    frames (default :data:`~sketchmotion.limits.SKETCH_FRAMES_MAX`) are refused."""
    def fail(field, msg):
        raise SketchError(f"{source}: {field}: {msg}")

    if not isinstance(data, dict):
        raise SketchError(f"{source}: the top level must be an object")
    if data.get("format", SKETCH_FORMAT) != SKETCH_FORMAT:
        fail("format", f"expected {SKETCH_FORMAT!r}, got {data.get('format')!r}")
    if data.get("version", SKETCH_VERSION) != SKETCH_VERSION:
        fail("version", f"this sketchmotion reads version {SKETCH_VERSION}, got {data.get('version')!r}")
    char = data.get("character", "adult-male")
    ref = None
    try:
        if isinstance(char, dict):
            character = character_from_dict(char, path=f"{source} (inline character)")
        elif isinstance(char, str):
            ref = char
            if char in PRESETS:
                character = preset(char)
            else:
                p = Path(char)
                if base_dir is not None and not p.is_absolute():
                    p = Path(base_dir) / p
                character = resolve_character(str(p))
        else:
            fail("character", "expected a preset name, a character file path or an object")
    except (CharacterError, CharacterFileError) as e:
        fail("character", str(e))
    for key in ("fps", "frames"):
        if key not in data:
            fail(key, "missing")
        if isinstance(data[key], bool) or not isinstance(data[key], (int, float)):
            fail(key, f"expected a number, got {_short(data[key])}")
    if isinstance(data["frames"], int):
        try:
            check_frames(data["frames"], max_frames, SKETCH_FRAMES_MAX, "the sketch", "max_frames (--max-frames)")
        except ValueError as e:
            fail("frames", str(e))
        warn_sketch_size(data["frames"], source)
    kfs = data.get("keyframes", [])
    if not isinstance(kfs, list):
        fail("keyframes", "expected a list")
    keyframes = []
    for i, k in enumerate(kfs):
        if not isinstance(k, dict) or "frame" not in k or "values" not in k:
            fail(f"keyframes[{i}]", "expected {'frame': N, 'values': {...}}")
        keyframes.append(Keyframe(k["frame"], k["values"], k.get("hard", False)))
    parts = data.get("parts", [])
    if not isinstance(parts, list):
        fail("parts", "expected a list of body names")
    try:
        return Sketch(character, data["frames"], data["fps"], tuple(keyframes), str(data.get("name", "")),
                      tuple(parts), character_ref=ref, segment_speed=data.get("segment_speed"))
    except SketchError as e:
        raise SketchError(f"{source}: {e}") from None


def load_sketch(path: str | os.PathLike, max_frames: int | None = None) -> Sketch:
    """Read a sketch file (.json or .toml); see :func:`sketch_from_dict` for ``max_frames``."""
    path = Path(path)
    return sketch_from_dict(_read_document(path), base_dir=path.parent, source=str(path), max_frames=max_frames)


KEYS_FORMAT = "sketchmotion-keys"


def load_keyframes(path: str | os.PathLike, sketch: Sketch) -> tuple[Keyframe, ...]:
    """Read a keys file (a later pass's keyframes, :func:`sketchmotion.synthesis.refine`):
    ``{"format": "sketchmotion-keys", "version": 1, "keyframes": [...]}`` with a sketch's
    keyframe form, checked against ``sketch`` (its frames, its character's DOFs)."""
    path = Path(path)
    data = _read_document(path)
    if not isinstance(data, dict) or data.get("format") != KEYS_FORMAT:
        raise SketchError(f"{path}: not a keys file (expected an object with format {KEYS_FORMAT!r})")
    if data.get("version", 1) != 1:
        raise SketchError(f"{path}: version: this sketchmotion reads version 1, got {data.get('version')!r}")
    kfs = data.get("keyframes")
    if not isinstance(kfs, list) or not kfs:
        raise SketchError(f"{path}: keyframes: expected a non-empty list")
    keys = []
    for i, k in enumerate(kfs):
        if not isinstance(k, dict) or "frame" not in k or "values" not in k:
            raise SketchError(f"{path}: keyframes[{i}]: expected {{'frame': N, 'values': {{...}}}}")
        keys.append(Keyframe(k["frame"], k["values"], bool(k.get("hard", True))))
    try:        # the sketch's own checks: frames in range, DOF names and values
        checked = Sketch(sketch.character, sketch.n_frames, sketch.fps, tuple(keys)).keyframes
    except SketchError as e:
        raise SketchError(f"{path}: {e} (sketch {sketch.name!r}, {sketch.n_frames} frames)") from None
    return checked


def _read_document(path: Path):
    """The JSON or TOML object of a sketch or keys file; SketchError naming the file otherwise."""
    try:
        raw = path.read_bytes().decode("utf-8")
        if not raw.strip():
            raise SketchError(f"{path}: the file is empty (a sketch is a JSON or TOML object)")
        data = tomllib.loads(raw) if path.suffix.lower() == ".toml" else json.loads(raw)
    except OSError as e:
        raise SketchError(f"{path}: cannot read: {e.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        raise SketchError(f"{path}: not a valid sketch file: {e}") from None
    except RecursionError:
        raise SketchError(f"{path}: not a sketch: its values are nested too deeply") from None
    return data
