"""BVH import and export (own parser).

Reading handles per-joint channel orders (CMU ``ZYX``, SFU ``XYZ``, Bandai ``ZXY``, mixed files),
position channels on non-root joints (Bandai's *replace* the OFFSET, the CC rig root's *add* to
it: decided per file from frame 0), a ground-projected root that carries the real pelvis as a
translating child (Bandai ``joint_Root`` -> ``Hips``: merged into one free root), unit scale to
metres (from the pelvis height), and end sites. Rotations become quaternions (sign-continuous in
time), so Euler wrapping (Bandai's 355 degree jumps) disappears on import. Writing picks, per
frame, the Euler solution closest to the previous frame, so written curves do not wrap either.

Errors are :class:`~sketchmotion.errors.BVHError` with the line number.
"""
from __future__ import annotations

import io
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from ..character.model import Character
from ..errors import BVHError, CharacterError
from ..kinematics.chunked import frame_chunks
from ..limits import (ANGLE_RAD, BODY_SIZE_M, CLIP_FRAMES_MAX, FPS, MAX_DEPTH, POSITION_M, TOTAL_MASS_KG,
                      check_frames, warn_clip_size)
from ..motion import Motion
from ..rotations_numpy import hemisphere_continuous, matrix_to_axes, matrix_to_euler, matrix_to_quat

_CHANNELS = {"xposition": "Xposition", "yposition": "Yposition", "zposition": "Zposition",
             "xrotation": "Xrotation", "yrotation": "Yrotation", "zrotation": "Zrotation"}
# known length units, metres per file unit: m, cm, inch, CMU (cgspeed) units, mm
UNIT_CANDIDATES = {"m": 1.0, "cm": 0.01, "inch": 0.0254, "cmu": 0.056444, "mm": 0.001}
_PELVIS_HEIGHT_M = 0.95   # typical standing pelvis height used to pick the unit


@dataclass
class BVHJoint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str]
    line: int
    end_sites: list[np.ndarray] = field(default_factory=list)

    @property
    def rotation_order(self) -> str:
        return "".join(c[0] for c in self.channels if c.endswith("rotation"))

    @property
    def has_position(self) -> bool:
        return any(c.endswith("position") for c in self.channels)


@dataclass
class BVHFile:
    """The raw content of a BVH file: joints (parents first), frame time, channel values."""

    joints: list[BVHJoint]
    frame_time: float
    frames: np.ndarray          # (F, C) in file units and degrees
    path: str | None = None
    frame_lines: np.ndarray | None = None   # (F,) the file line of each frame

    @property
    def channel_start(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum([len(j.channels) for j in self.joints])]).astype(int)

    def joint_channels(self, j: int) -> np.ndarray:
        s = self.channel_start
        return self.frames[:, s[j]:s[j + 1]]


_BLOCK = 4096                 # frame lines converted to numbers at a time
_MAX_FILE_UNITS = 1e6         # an OFFSET beyond this is no bone in any length unit (m .. mm)
_MAX_POSITION_UNITS = 1e9     # nor a position channel (1e5 m in mm is 1e8)


def parse_bvh(text: str, path: str | None = None, max_frames: int | None = None) -> BVHFile:
    """Parse BVH text. Raises BVHError naming the line for every malformed input."""
    return _parse(io.StringIO(text), path, len(text), max_frames)


def read_bvh_file(path: str | os.PathLike, max_frames: int | None = None) -> BVHFile:
    """Read a BVH file line by line (memory: the frame values, about the file's size)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, encoding="utf-8", errors="strict", newline=None) as f:
            return _parse(f, str(path), size, max_frames)
    except UnicodeDecodeError as e:
        raise BVHError(f"not a text file ({e.reason})", path=str(path)) from None
    except OSError as e:
        raise BVHError(f"cannot read: {e.strerror}", path=str(path)) from None


def _parse(stream, path, size, max_frames) -> BVHFile:
    toks, motion_line, n_lines = [], None, 0
    for line in stream:
        n_lines += 1
        s = line.strip()
        if s.upper() == "MOTION":
            motion_line = n_lines
            break
        for t in s.replace("{", " { ").replace("}", " } ").split():
            toks.append((t, n_lines))
    if motion_line is None:
        raise BVHError("no MOTION section (file truncated?)", line=n_lines, path=path)
    joints = _hierarchy(toks, motion_line, path)
    n_ch = sum(len(j.channels) for j in joints)
    header = []
    ln = motion_line
    for line in stream:
        ln += 1
        if line.strip():
            header.append((ln, line.strip()))
            if len(header) == 2:
                break
    if len(header) < 2:
        raise BVHError("MOTION needs 'Frames:' and 'Frame Time:' lines", line=ln, path=path)
    (k0, l0), (k1, l1) = header
    n_frames = _header(k0, l0, r"frames", "Frames", int, "a whole number", path)
    if n_frames <= 0:
        raise BVHError(f"Frames: {n_frames}: a motion needs at least one frame", line=k0, path=path)
    try:
        check_frames(n_frames, max_frames, CLIP_FRAMES_MAX, "the clip", "max_frames (--max-frames)")
    except ValueError as e:
        raise BVHError(str(e), line=k0, path=path) from None
    if size is not None and n_frames * max(n_ch, 1) * 2 > size:
        raise BVHError(f"Frames: says {n_frames} but the file ({size:,} bytes) has room for at most "
                       f"{size // (2 * max(n_ch, 1)):,} frames of {n_ch} values (truncated?)", line=k0, path=path)
    frame_time = _header(k1, l1, r"frame\s+time", "Frame Time", float, "a number", path)
    lo, hi = 1.0 / FPS[1], 1.0 / FPS[0]
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BVHError(f"Frame Time must be positive, found {frame_time}", line=k1, path=path)
    if not lo <= frame_time <= hi:
        raise BVHError(f"Frame Time must be between {lo:g} and {hi:g} s ({FPS[0]:g} to {FPS[1]:,.0f} fps), "
                       f"found {frame_time:g}", line=k1, path=path)
    warn_clip_size(n_frames, n_ch, path or "BVH")
    frames = np.empty((n_frames, n_ch))
    lines_at = np.empty(n_frames, np.int64)
    bounds = _channel_bounds(joints)
    block: list = []
    count = 0
    for line in stream:
        ln += 1
        parts = line.split()
        if not parts:
            continue
        if count + len(block) >= n_frames:
            raise BVHError(f"Frames: says {n_frames} but more frame lines follow", line=ln, path=path)
        if len(parts) != n_ch:
            raise BVHError(f"frame line has {len(parts)} values, the hierarchy has {n_ch} channels", line=ln, path=path)
        lines_at[count + len(block)] = ln
        block.append(parts)
        if len(block) == _BLOCK:
            _fill(frames, count, block, lines_at, bounds, path)
            count += len(block)
            block = []
    if block:
        _fill(frames, count, block, lines_at, bounds, path)
        count += len(block)
    if count < n_frames:
        raise BVHError(f"Frames: says {n_frames} but only {count} frame lines follow (truncated?)", line=ln, path=path)
    return BVHFile(joints, frame_time, frames, path, lines_at)


def _header(k, text, pattern, label, kind, what, path):
    m = re.fullmatch(pattern + r"\s*:?\s*(\S+)", text, re.IGNORECASE)
    if not m:
        raise BVHError(f"expected '{label}: {'N' if kind is int else 't'}', found {text[:40]!r}", line=k, path=path)
    try:
        return kind(m.group(1))
    except ValueError:
        raise BVHError(f"{label}: expected {what}, found {m.group(1)!r}", line=k, path=path) from None


def _channel_bounds(joints) -> np.ndarray:
    """Per channel, the largest magnitude a value may have (degrees, or file units)."""
    return np.array([np.degrees(ANGLE_RAD) if c.endswith("rotation") else _MAX_POSITION_UNITS
                     for j in joints for c in j.channels])


def _fill(frames, start, block, lines_at, bounds, path) -> None:
    """Frame lines (lists of strings) as numbers into ``frames[start:]``, checked."""
    try:
        vals = np.array(block, dtype=np.float64)
    except ValueError:
        for k, parts in enumerate(block):
            for p in parts:
                try:
                    float(p)
                except ValueError:
                    raise BVHError(f"non-numeric value {p!r}", line=int(lines_at[start + k]), path=path) from None
        raise
    bad = ~np.isfinite(vals)
    if bad.any():
        r = int(np.argwhere(bad)[0][0])
        raise BVHError("non-finite value (nan/inf) in frame data", line=int(lines_at[start + r]), path=path)
    over = np.abs(vals) > bounds
    if over.any():
        r, c = (int(x) for x in np.argwhere(over)[0])
        unit = "degrees" if bounds[c] < _MAX_POSITION_UNITS else "file units"
        raise BVHError(f"channel {c + 1}: value {vals[r, c]:g} is beyond {bounds[c]:g} {unit}",
                       line=int(lines_at[start + r]), path=path)
    frames[start:start + len(vals)] = vals


def _hierarchy(toks, motion_line, path) -> list[BVHJoint]:
    """The joints of the HIERARCHY tokens, parents first (iterative: no recursion limit; nesting
    deeper than :data:`~sketchmotion.limits.MAX_DEPTH` is refused)."""
    pos = 0

    def take(expect=None):
        nonlocal pos
        if pos >= len(toks):
            raise BVHError(f"unexpected end of HIERARCHY{f', expected {expect!r}' if expect else ''}"
                           " (a closing '}' missing?)", line=motion_line, path=path)
        t, ln = toks[pos]
        pos += 1
        if expect is not None and t.upper() != expect.upper():
            raise BVHError(f"expected {expect!r}, found {t!r}", line=ln, path=path)
        return t, ln

    def number(what):
        t, ln = take()
        try:
            v = float(t)
        except ValueError:
            raise BVHError(f"{what}: expected a number, found {t!r}", line=ln, path=path) from None
        if not np.isfinite(v):
            raise BVHError(f"{what}: value {t!r} is not finite", line=ln, path=path)
        if abs(v) > _MAX_FILE_UNITS:
            raise BVHError(f"{what}: {v:g} is beyond {_MAX_FILE_UNITS:g} file units (no bone is that long "
                           "in any length unit)", line=ln, path=path)
        return v

    joints: list[BVHJoint] = []
    stack: list[int] = []

    def open_joint(name, parent, line):
        take("{")
        take("OFFSET")
        j = BVHJoint(name, parent, np.array([number("OFFSET") for _ in range(3)]), [], line)
        joints.append(j)
        stack.append(len(joints) - 1)
        if pos < len(toks) and toks[pos][0].upper() == "CHANNELS":
            take()
            nt, nln = take()
            if not nt.isdigit():
                raise BVHError(f"CHANNELS: expected a channel count, found {nt!r}", line=nln, path=path)
            n = int(nt)
            for _ in range(n):
                c, cln = take()
                if c.lower() not in _CHANNELS:
                    if cln != nln or c in ("{", "}") or c.upper() in ("JOINT", "END", "OFFSET"):
                        raise BVHError(f"CHANNELS {n}: found only {len(j.channels)} channel names",
                                       line=nln, path=path)
                    raise BVHError(f"unknown channel {c!r} (expected X/Y/Z position/rotation)", line=cln, path=path)
                j.channels.append(_CHANNELS[c.lower()])
            if pos < len(toks) and toks[pos][1] == nln and toks[pos][0].lower() in _CHANNELS:
                raise BVHError(f"CHANNELS says {n} but lists more channel names", line=nln, path=path)
            if len(set(j.channels)) != len(j.channels):
                raise BVHError(f"joint {name!r} repeats a channel", line=nln, path=path)
        elif parent == -1:
            ln = toks[pos][1] if pos < len(toks) else motion_line
            raise BVHError(f"root joint {name!r} needs CHANNELS", line=ln, path=path)

    if not toks or toks[0][0].upper() != "HIERARCHY":
        raise BVHError("file must start with HIERARCHY", line=toks[0][1] if toks else 1, path=path)
    pos = 1
    take("ROOT")
    rname, rln = take()
    open_joint(rname, -1, rln)
    while stack:
        t, ln = take()
        if t == "}":
            stack.pop()
        elif t.upper() == "JOINT":
            cname, cln = take()
            if cname in ("{", "}"):
                raise BVHError("JOINT without a name", line=cln, path=path)
            if len(stack) >= MAX_DEPTH:
                raise BVHError(f"joint {cname!r} is nested {len(stack) + 1} levels deep, more than {MAX_DEPTH}: "
                               "not a character's hierarchy", line=cln, path=path)
            open_joint(cname, stack[-1], cln)
        elif t.upper() == "END":
            take("Site")
            take("{")
            take("OFFSET")
            joints[stack[-1]].end_sites.append(np.array([number("End Site OFFSET") for _ in range(3)]))
            take("}")
        else:
            raise BVHError(f"expected JOINT, End Site or '}}', found {t!r}", line=ln, path=path)
    if pos != len(toks):
        raise BVHError(f"unexpected {toks[pos][0]!r} after the root joint's closing brace "
                       "(only one ROOT is supported)", line=toks[pos][1], path=path)
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        seen: set = set()
        dup = next(n for n in names if n in seen or seen.add(n))
        raise BVHError(f"joint name {dup!r} is used twice", line=joints[names.index(dup)].line, path=path)
    return joints


# ---------------------------------------------------------------------------------------------
# From channels to local transforms, a character and a motion
# ---------------------------------------------------------------------------------------------
@dataclass
class ImportReport:
    """What the importer decided: units, position-channel mode, merged root, dropped channels,
    and the segment mapping of a character built from the hierarchy."""

    units: str
    scale: float
    position_mode: str
    merged_root: str | None = None
    dropped_translations: dict[str, float] = field(default_factory=dict)
    segments: dict[str, str] = field(default_factory=dict)
    unmapped: list[str] = field(default_factory=list)
    missing_segments: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class BVHImport:
    character: Character
    motion: Motion
    report: ImportReport


_CHUNK = 8192                 # frames converted at a time (bounded memory on long clips)


def _position_mode(bvh: BVHFile) -> str:
    """How position channels of non-root joints combine with their OFFSET, decided from frame
    0: 'replace' (Bandai) when most of them equal the OFFSET there, else 'add'."""
    votes = []
    for j, jt in enumerate(bvh.joints):
        if j and jt.has_position:
            pos = _position_values(jt, bvh.joint_channels(j)[0])
            votes.append(bool(np.allclose(pos, jt.offset, atol=1e-3 * max(1.0, np.linalg.norm(jt.offset)))
                              and np.linalg.norm(jt.offset) > 1e-9))
    return "replace" if votes and sum(votes) * 2 > len(votes) else "add"


def _translation(bvh: BVHFile, j: int, mode: str, rows=slice(None)) -> np.ndarray:
    """Joint j's local translation (F', 3) in file units over ``rows``."""
    jt = bvh.joints[j]
    if not jt.has_position:
        return np.broadcast_to(jt.offset, (len(bvh.frames[rows]), 3))
    pos = _position_values(jt, bvh.joint_channels(j)[rows])
    return pos if (j and mode == "replace") else jt.offset + pos


def _rotation(bvh: BVHFile, j: int, rows=slice(None)) -> np.ndarray:
    """Joint j's local rotation matrices (F', 3, 3) over ``rows``."""
    jt = bvh.joints[j]
    c = bvh.joint_channels(j)[rows]
    if not jt.rotation_order:
        return np.broadcast_to(np.eye(3), (len(c), 3, 3))
    cols = [k for k, n in enumerate(jt.channels) if n.endswith("rotation")]
    return Rotation.from_euler(jt.rotation_order.upper(), c[:, cols], degrees=True).as_matrix()


def _local_transforms(bvh: BVHFile, mode: str, rows=slice(None)):
    """Per joint: translation (F', 3) in file units and rotation matrices (F', 3, 3) over ``rows``."""
    trans = [np.asarray(_translation(bvh, j, mode, rows), dtype=np.float64) for j in range(len(bvh.joints))]
    rots = [np.asarray(_rotation(bvh, j, rows), dtype=np.float64) for j in range(len(bvh.joints))]
    return trans, rots


def _position_values(jt: BVHJoint, c: np.ndarray) -> np.ndarray:
    out = np.zeros(c.shape[:-1] + (3,))
    for k, n in enumerate(jt.channels):
        if n.endswith("position"):
            out[..., "XYZ".index(n[0])] = c[..., k]
    return out


def _ground_root(bvh: BVHFile, mode: str) -> int:
    """Bandai-style files: a ground-projected root whose only child is the pelvis with its own
    time-varying translation. Returns the joint index that becomes the free root (0 if none)."""
    kids = [k for k, j in enumerate(bvh.joints) if j.parent == 0]
    if len(kids) == 1 and bvh.joints[kids[0]].has_position and not bvh.joints[0].end_sites:
        t = _translation(bvh, kids[0], mode)
        if np.ptp(t, axis=0).max() > 1e-6 * max(1.0, np.abs(t).max()):
            return kids[0]
    return 0


def _root_path(bvh: BVHFile, mode: str, root: int, rows=slice(None)) -> np.ndarray:
    """The free root's translation (F', 3) in file units over ``rows`` (the ground-projected
    root folded in where there is one)."""
    t = _translation(bvh, root, mode, rows)
    if root:
        t = _translation(bvh, 0, mode, rows) + np.einsum("fij,fj->fi", _rotation(bvh, 0, rows), t)
    return t


def _check_root_path(bvh: BVHFile, mode: str, root: int, scale: float) -> None:
    """BVHError naming the frame's line where the root is beyond
    :data:`~sketchmotion.limits.POSITION_M` from the origin."""
    for a, b, _, _ in frame_chunks(bvh.frames.shape[0], size=_CHUNK):
        dist = np.abs(_root_path(bvh, mode, root, slice(a, b)) * scale).max(axis=1)
        if dist.max() > POSITION_M:
            f = a + int(np.argmax(dist > POSITION_M))
            line = int(bvh.frame_lines[f]) if bvh.frame_lines is not None else None
            raise BVHError(f"frame {f}: the root is {dist[f - a]:.4g} m from the origin, more than "
                           f"{POSITION_M:g} m (units read as {scale:g} m each)", line=line, path=bvh.path)


def _merge_root(trans, rots, root: int) -> None:
    """Fold the ground-projected root into the pelvis ``root`` (in place)."""
    if root:
        trans[root] = trans[0] + np.einsum("fij,fj->fi", rots[0], trans[root])
        rots[root] = rots[0] @ rots[root]


def _world_positions(bvh: BVHFile, trans, rots, root: int) -> np.ndarray:
    """World positions (F', P, 3) in file units of the joints from ``root`` on and of their end
    sites (numpy FK); the root comes first."""
    J = len(bvh.joints)
    Rw: list = [None] * J
    pw: list = [None] * J
    pts = []
    for j in range(root, J):
        if j == root:
            Rw[j], pw[j] = rots[j], trans[j]
        else:
            p = bvh.joints[j].parent
            if Rw[p] is None:
                continue
            Rw[j] = Rw[p] @ rots[j]
            pw[j] = pw[p] + np.einsum("fij,fj->fi", Rw[p], trans[j])
        pts.append(pw[j])
        pts += [pw[j] + np.einsum("fij,j->fi", Rw[j], e) for e in bvh.joints[j].end_sites]
    return np.stack(pts, axis=1)


def detect_units(bvh: BVHFile, mode: str | None = None, root: int | None = None) -> tuple[str, float]:
    """The length unit of a file, from its median pelvis height above its lowest joint (over
    about 200 evenly spread frames)."""
    mode = _position_mode(bvh) if mode is None else mode
    root = _ground_root(bvh, mode) if root is None else root
    F = bvh.frames.shape[0]
    rows = slice(None, None, max(1, F // 200))
    trans, rots = _local_transforms(bvh, mode, rows)
    _merge_root(trans, rots, root)
    pw = _world_positions(bvh, trans, rots, root)
    rootpos = pw[:, 0]
    h = float(np.median(rootpos[:, 1] - pw[:, :, 1].min(axis=1)))
    if h <= 0:  # lying or upside-down clips: fall back to the skeleton's extent
        h = float(np.median(np.ptp(pw, axis=1).max(axis=-1))) / 2
    if not h > 0:
        raise BVHError("cannot infer the length unit (all joints at one point); pass scale=", path=bvh.path)
    name = min(UNIT_CANDIDATES, key=lambda u: abs(np.log(h * UNIT_CANDIDATES[u] / _PELVIS_HEIGHT_M)))
    return name, UNIT_CANDIDATES[name]


def load_bvh(path: str | os.PathLike, character: Character | None = None, scale: float | None = None,
             weight: float = 73.0, sex: str = "male", max_frames: int | None = None) -> BVHImport:
    """Read a BVH file as a Motion.

    Without ``character`` the character is built from the hierarchy (de Leva masses assigned
    by segment, total ``weight`` kg). With one, joints are matched to bodies by name and each
    joint's rotation is expressed in that body's DOFs. ``scale`` (metres per file unit)
    overrides the unit detection. ``max_frames`` raises the limit on a clip's frames
    (:data:`~sketchmotion.limits.CLIP_FRAMES_MAX`).
    """
    bvh = read_bvh_file(path, max_frames)
    return bvh_to_motion(bvh, character, scale, weight, sex)


def bvh_to_motion(bvh: BVHFile, character: Character | None = None, scale: float | None = None,
                  weight: float = 73.0, sex: str = "male") -> BVHImport:
    if not (isinstance(weight, (int, float)) and TOTAL_MASS_KG[0] <= weight <= TOTAL_MASS_KG[1]):
        raise ValueError(f"weight must be {TOTAL_MASS_KG[0]:g} to {TOTAL_MASS_KG[1]:,.0f} kg, got {weight!r}")
    mode = _position_mode(bvh)
    root = _ground_root(bvh, mode)
    if scale is None:
        units, scale = detect_units(bvh, mode, root)
    else:
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a positive number of metres per file unit, got {scale}")
        units = "given"
    report = ImportReport(units, float(scale), mode, bvh.joints[0].name if root else None)
    keep = [root] + [j for j in range(root + 1, len(bvh.joints))]
    offsets = {}
    for j in keep[1:]:
        t = _translation(bvh, j, mode)
        dev = float(np.abs(t - t[0]).max())
        if dev > 1e-4 * max(1.0, float(np.abs(t[0]).max())):
            report.dropped_translations[bvh.joints[j].name] = dev * scale
        offsets[j] = t.mean(axis=0) if dev > 0 else t[0]
        for o, what in [(offsets[j], "OFFSET")] + [(e, "End Site OFFSET") for e in bvh.joints[j].end_sites]:
            if np.linalg.norm(o) * scale > BODY_SIZE_M:
                raise BVHError(f"joint {bvh.joints[j].name!r}: {what} {np.linalg.norm(o) * scale:.4g} m long, more "
                               f"than {BODY_SIZE_M:g} m (units read as {units}, {scale:g} m each)",
                               line=bvh.joints[j].line, path=bvh.path)
    _check_root_path(bvh, mode, root, scale)
    root_t0 = _root_path(bvh, mode, root, slice(0, 1))[0]
    built = character is None
    if built:
        from .bvh_character import character_from_bvh
        character = character_from_bvh(bvh, keep, root, {j: o * scale for j, o in offsets.items()},
                                       root_t0 * scale, weight, sex, report)
    q = _to_q(bvh, character, keep, root, mode, scale)
    if built:
        from .bvh_character import add_soles
        character = add_soles(character, q)
    fps = 1.0 / bvh.frame_time
    if abs(fps - round(fps)) < 1e-4 * fps:   # 0.0333333 s is 30 fps, printed with few digits
        fps = float(round(fps))
    name = Path(bvh.path).stem if bvh.path else ""
    q.setflags(write=False)                  # a read-only array: Motion adopts it without a copy
    return BVHImport(character, Motion(character, q, fps, name), report)


def _to_q(bvh: BVHFile, ch: Character, keep, root: int, mode: str, scale: float) -> np.ndarray:
    """The character's DOFs (F, n) from the file's channels, converted :data:`_CHUNK` frames at a
    time."""
    by_name = {bvh.joints[j].name: j for j in keep}
    missing = [b.name for b in ch.bodies if b.name not in by_name and b.joint.type != "fixed"]
    if missing:
        raise CharacterError(f"the BVH file has no joints named {missing[:5]}"
                             f"{' ...' if len(missing) > 5 else ''} for character {ch.name!r}; "
                             "read it without a character to build one from its hierarchy")
    F = bvh.frames.shape[0]
    q = np.zeros((F, ch.n_dofs))
    last: dict = {}                                    # Euler angles continue across chunks
    for start, stop, _, _ in frame_chunks(F, size=_CHUNK):
        rows = slice(start, stop)
        trans, rots = _local_transforms(bvh, mode, rows)
        _merge_root(trans, rots, root)
        root_t = trans[root] * scale
        for b, s in zip(ch.bodies, ch.q_start[:-1]):
            j = b.joint
            if j.type == "fixed":
                continue
            R = rots[by_name[b.name]]
            if j.type == "free":
                q[rows, s:s + 3] = root_t
                q[rows, s + 3:s + 7] = matrix_to_quat(R)
            elif j.type == "ball":
                q[rows, s:s + 4] = matrix_to_quat(R)
            else:
                q[rows, s:s + len(j.axes)], last[b.name] = matrix_to_axes(R, j.axes, last.get(b.name), True)
    for b, s in zip(ch.bodies, ch.q_start[:-1]):       # one sign along the whole clip
        if b.joint.type in ("free", "ball"):
            c = s + 3 if b.joint.type == "free" else s
            q[:, c:c + 4] = hemisphere_continuous(q[:, c:c + 4])
    return q


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------
def _fmt(v) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def write_bvh(motion: Motion, path: str | os.PathLike, scale: float = 1.0) -> None:
    """Write a motion of any character as BVH (degrees, lengths in units of ``scale`` metres:
    1, metres; a clip's :attr:`ImportReport.scale` writes it back in its own unit; atomically).

    Joints carry the character's body names and offsets (the same names and local frames as
    :func:`~sketchmotion.io.mjcf.character_to_mjcf`); the root has 6 channels, every other joint 3 rotation channels in
    its ``rotation_order``; leaves end in an End Site at their first site (or their tip).
    """
    from ..kinematics import local_rotations

    if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number of metres per unit, got {scale!r}")
    ch = motion.character
    with torch.no_grad():
        Rl, _ = local_rotations(ch, motion.tensor())
    Rl = Rl.numpy()
    out = ["HIERARCHY"]

    def emit(i, depth):
        b = ch.bodies[i]
        ind = "  " * depth
        if b.parent is None:
            out.append(f"ROOT {b.name}")
            out.append(ind + "{")
            out.append(ind + "  OFFSET 0 0 0")
            out.append(ind + "  CHANNELS 6 Xposition Yposition Zposition "
                       + " ".join(f"{a}rotation" for a in b.rotation_order))
        else:
            out.append(ind + f"JOINT {b.name}")
            out.append(ind + "{")
            out.append(ind + f"  OFFSET {_fmt(np.asarray(b.offset) / scale)}")
            out.append(ind + "  CHANNELS 3 " + " ".join(f"{a}rotation" for a in b.rotation_order))
        kids = [k for k, c in enumerate(ch.bodies) if c.parent == b.name]
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            tip = np.asarray(b.sites[0][1]) if b.sites else _tip(b)
            out.extend([ind + "  End Site", ind + "  {", ind + f"    OFFSET {_fmt(tip / scale)}", ind + "  }"])
        out.append(ind + "}")

    emit(0, 0)
    angles = _euler_degrees(Rl, [b.rotation_order for b in ch.bodies])
    data = np.concatenate([motion.q[:, :3] / scale] + angles, axis=1)
    _write_motion(path, out, data, motion.fps)


def _euler_degrees(R: np.ndarray, orders: list[str]) -> list:
    """Per rotation ``R[:, i]`` (F, B, 3, 3), its Euler angles (F, 3) in degrees in ``orders[i]``
    (None where the order is empty), all rotations sharing an order in one pass over the frames."""
    out: list = [None] * len(orders)
    for order in sorted(set(orders) - {""}):
        idx = [i for i, o in enumerate(orders) if o == order]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # gimbal lock is handled by the continuity choice
            e = np.degrees(matrix_to_euler(R[:, idx], order))
        for k, i in enumerate(idx):
            out[i] = e[:, k]
    return out


def _write_motion(path, hierarchy: list[str], data: np.ndarray, fps: float) -> None:
    """The file of ``hierarchy`` lines and channel rows ``data`` (F, C), atomically."""
    out = hierarchy + ["MOTION", f"Frames: {len(data)}", f"Frame Time: {1.0 / fps:.9g}"]
    out += [" ".join(f"{x:.9g}" for x in row) for row in data]
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(out) + "\n")
    os.replace(tmp, path)


def _tip(b) -> np.ndarray:
    from ..character.model import Capsule
    best = np.zeros(3)
    for s in b.shapes:
        cands = [np.asarray(s.p0), np.asarray(s.p1)] if isinstance(s, Capsule) else [np.asarray(s.center)]
        for c in cands:
            if np.linalg.norm(c) > np.linalg.norm(best):
                best = c
    return best


def write_bvh_as(motion: Motion, bvh: BVHFile, path: str | os.PathLike, scale: float) -> None:
    """Write ``motion``, of the character :func:`bvh_to_motion` built from ``bvh``, in that
    file's own hierarchy (atomically): its joints, channels, rotation orders, OFFSETs and End
    Sites as the file has them, lengths in its unit (``scale`` metres each, the import report's).
    A ground-projected root (Bandai's) stays at its OFFSET, unturned, and the pelvis carries the
    whole root motion, as the reader merges them; other joints' position channels carry their
    offsets."""
    from ..kinematics import local_rotations

    ch = motion.character
    mode = _position_mode(bvh)
    root = _ground_root(bvh, mode)
    with torch.no_grad():
        Rl = local_rotations(ch, motion.tensor())[0].numpy()
    F = motion.n_frames
    # the ground root (joints before ``root``) still and unturned, every other joint its body's rotation
    R = np.stack([np.broadcast_to(np.eye(3), (F, 3, 3)) if j < root else Rl[:, ch.body_index(jt.name)]
                  for j, jt in enumerate(bvh.joints)], axis=1)
    angles = _euler_degrees(R, [jt.rotation_order for jt in bvh.joints])
    blocks = []
    for j, jt in enumerate(bvh.joints):
        if j < root:                                       # at its OFFSET
            t = np.zeros((F, 3))
        elif j == root:
            t = motion.q[:, :3] / scale - (bvh.joints[0].offset if root else 0.0)
            t = t - (0.0 if (j and mode == "replace") else jt.offset)
        else:
            t = np.broadcast_to(np.asarray(ch.body(jt.name).offset) / scale
                                - (0.0 if mode == "replace" else jt.offset), (F, 3))
        e = angles[j]
        for n in jt.channels:
            axis = "XYZ".index(n[0].upper())
            if n.endswith("position"):
                blocks.append(t[:, axis])
            else:
                blocks.append(e[:, jt.rotation_order.index(n[0])])
    out = ["HIERARCHY"]

    def emit(j, depth):
        jt, ind = bvh.joints[j], "  " * depth
        out.append(ind + (f"ROOT {jt.name}" if jt.parent < 0 else f"JOINT {jt.name}"))
        out.extend([ind + "{", ind + f"  OFFSET {_fmt(jt.offset)}",
                    ind + f"  CHANNELS {len(jt.channels)} " + " ".join(jt.channels)])
        for k, kid in enumerate(bvh.joints):
            if kid.parent == j:
                emit(k, depth + 1)
        for site in jt.end_sites:
            out.extend([ind + "  End Site", ind + "  {", ind + f"    OFFSET {_fmt(site)}", ind + "  }"])
        out.append(ind + "}")

    emit(0, 0)
    data = np.stack(blocks, axis=1) if blocks else np.zeros((F, 0))
    _write_motion(path, out, data, motion.fps)
