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
from ..motion import Motion
from ..rotations import hemisphere_continuous, matrix_to_axes, matrix_to_euler, matrix_to_quat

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

    @property
    def channel_start(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum([len(j.channels) for j in self.joints])]).astype(int)

    def joint_channels(self, j: int) -> np.ndarray:
        s = self.channel_start
        return self.frames[:, s[j]:s[j + 1]]


def _tokens(lines: list[str], path):
    """(token, line number) for the HIERARCHY part, and the index of the MOTION line."""
    toks = []
    for i, line in enumerate(lines):
        s = line.strip()
        if s.upper() == "MOTION":
            return toks, i
        for t in s.replace("{", " { ").replace("}", " } ").split():
            toks.append((t, i + 1))
    raise BVHError("no MOTION section (file truncated?)", line=len(lines), path=path)


def parse_bvh(text: str, path: str | None = None) -> BVHFile:
    """Parse BVH text. Raises BVHError naming the line for every malformed input."""
    lines = text.splitlines()
    toks, motion_line = _tokens(lines, path)
    pos = 0

    def take(expect=None):
        nonlocal pos
        if pos >= len(toks):
            raise BVHError(f"unexpected end of HIERARCHY{f', expected {expect!r}' if expect else ''}"
                           " (a closing '}' missing?)",
                           line=motion_line + 1, path=path)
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
        return v

    joints: list[BVHJoint] = []

    def joint_body(name, parent, line):
        take("{")
        take("OFFSET")
        off = np.array([number("OFFSET") for _ in range(3)])
        j = BVHJoint(name, parent, off, [], line)
        joints.append(j)
        me = len(joints) - 1
        t, ln = take()
        if t.upper() == "CHANNELS":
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
            t, ln = take()
        elif parent == -1:
            raise BVHError(f"root joint {name!r} needs CHANNELS", line=ln, path=path)
        while t.upper() != "}":
            if t.upper() == "JOINT":
                cname, cln = take()
                if cname in ("{", "}"):
                    raise BVHError("JOINT without a name", line=cln, path=path)
                joint_body(cname, me, cln)
            elif t.upper() == "END":
                take("Site")
                take("{")
                take("OFFSET")
                joints[me].end_sites.append(np.array([number("End Site OFFSET") for _ in range(3)]))
                take("}")
            else:
                raise BVHError(f"expected JOINT, End Site or '}}', found {t!r}", line=ln, path=path)
            t, ln = take()

    if not toks or toks[0][0].upper() != "HIERARCHY":
        raise BVHError("file must start with HIERARCHY", line=toks[0][1] if toks else 1, path=path)
    pos = 1
    t, ln = take("ROOT")
    rname, rln = take()
    joint_body(rname, -1, rln)
    if pos != len(toks):
        raise BVHError(f"unexpected {toks[pos][0]!r} after the root joint's closing brace "
                       "(only one ROOT is supported)", line=toks[pos][1], path=path)
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise BVHError(f"joint name {dup!r} is used twice", line=joints[names.index(dup)].line, path=path)

    # ---- MOTION ----
    i = motion_line + 1
    rest = [(k, lines[k].strip()) for k in range(i, len(lines)) if lines[k].strip()]
    if len(rest) < 2:
        raise BVHError("MOTION needs 'Frames:' and 'Frame Time:' lines", line=len(lines), path=path)
    def header(k, text, pattern, label, kind, what):
        m = re.fullmatch(pattern + r"\s*:?\s*(\S+)", text, re.IGNORECASE)
        if not m:
            raise BVHError(f"expected '{label}: {'N' if kind is int else 't'}', found {text[:40]!r}", line=k + 1,
                           path=path)
        try:
            return kind(m.group(1))
        except ValueError:
            raise BVHError(f"{label}: expected {what}, found {m.group(1)!r}", line=k + 1, path=path) from None

    (k0, l0), (k1, l1) = rest[0], rest[1]
    n_frames = header(k0, l0, r"frames", "Frames", int, "a whole number")
    if n_frames <= 0:
        raise BVHError(f"Frames: {n_frames}: a motion needs at least one frame", line=k0 + 1, path=path)
    frame_time = header(k1, l1, r"frame\s+time", "Frame Time", float, "a number")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BVHError(f"Frame Time must be positive, found {frame_time}", line=k1 + 1, path=path)
    n_ch = sum(len(j.channels) for j in joints)
    data_lines = rest[2:]
    if len(data_lines) < n_frames:
        raise BVHError(f"Frames: says {n_frames} but only {len(data_lines)} frame lines follow (truncated?)",
                       line=len(lines), path=path)
    if len(data_lines) > n_frames:
        raise BVHError(f"Frames: says {n_frames} but {len(data_lines)} frame lines follow",
                       line=data_lines[n_frames][0] + 1, path=path)
    values = []
    for k, s in data_lines:
        parts = s.split()
        if len(parts) != n_ch:
            raise BVHError(f"frame line has {len(parts)} values, the hierarchy has {n_ch} channels",
                           line=k + 1, path=path)
        values.append(parts)
    try:
        frames = np.array(values, dtype=np.float64).reshape(n_frames, n_ch)
    except ValueError:
        for k, parts in zip((k for k, _ in data_lines), values):
            for p in parts:
                try:
                    float(p)
                except ValueError:
                    raise BVHError(f"non-numeric value {p!r}", line=k + 1, path=path) from None
        raise
    if not np.all(np.isfinite(frames)):
        r = int(np.argwhere(~np.isfinite(frames))[0][0])
        raise BVHError("non-finite value (nan/inf) in frame data", line=data_lines[r][0] + 1, path=path)
    return BVHFile(joints, frame_time, frames, path)


def read_bvh_file(path: str | os.PathLike) -> BVHFile:
    path = Path(path)
    try:
        text = path.read_text(errors="strict")
    except UnicodeDecodeError as e:
        raise BVHError(f"not a text file ({e.reason})", path=str(path)) from None
    except OSError as e:
        raise BVHError(f"cannot read: {e.strerror}", path=str(path)) from None
    return parse_bvh(text, str(path))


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


def _local_transforms(bvh: BVHFile):
    """Per joint: translation (F, 3) in file units and rotation matrices (F, 3, 3); and the
    position-channel mode of non-root joints ('replace' or 'add')."""
    F = bvh.frames.shape[0]
    votes = []
    chans = [bvh.joint_channels(j) for j in range(len(bvh.joints))]
    for j, jt in enumerate(bvh.joints):
        if j and jt.has_position:
            pos = _position_values(jt, chans[j][0])
            votes.append(bool(np.allclose(pos, jt.offset, atol=1e-3 * max(1.0, np.linalg.norm(jt.offset)))
                              and np.linalg.norm(jt.offset) > 1e-9))
    mode = "replace" if votes and sum(votes) * 2 > len(votes) else "add"
    trans, rots = [], []
    for j, jt in enumerate(bvh.joints):
        c = chans[j]
        if jt.has_position:
            pos = _position_values(jt, c)
            t = pos if (j and mode == "replace") else jt.offset + pos
        else:
            t = np.broadcast_to(jt.offset, (F, 3))
        order = jt.rotation_order
        if order:
            cols = [k for k, n in enumerate(jt.channels) if n.endswith("rotation")]
            R = Rotation.from_euler(order.upper(), c[:, cols], degrees=True).as_matrix()
        else:
            R = np.broadcast_to(np.eye(3), (F, 3, 3))
        trans.append(np.asarray(t, dtype=np.float64))
        rots.append(np.asarray(R, dtype=np.float64))
    return trans, rots, mode


def _position_values(jt: BVHJoint, c: np.ndarray) -> np.ndarray:
    out = np.zeros(c.shape[:-1] + (3,))
    for k, n in enumerate(jt.channels):
        if n.endswith("position"):
            out[..., "XYZ".index(n[0])] = c[..., k]
    return out


def _merge_ground_root(bvh: BVHFile, trans, rots):
    """Bandai-style files: a ground-projected root whose only child is the pelvis with its own
    time-varying translation. Returns the joint index that becomes the free root."""
    kids = [k for k, j in enumerate(bvh.joints) if j.parent == 0]
    if len(kids) == 1 and bvh.joints[kids[0]].has_position and not bvh.joints[0].end_sites:
        k = kids[0]
        if np.ptp(trans[k], axis=0).max() > 1e-6 * max(1.0, np.abs(trans[k]).max()):
            trans[k] = trans[0] + np.einsum("fij,fj->fi", rots[0], trans[k])
            rots[k] = rots[0] @ rots[k]
            return k
    return 0


def _world_positions(bvh: BVHFile, trans, rots, root: int, stride: int) -> np.ndarray:
    """World positions (F', P, 3) in file units of the joints from ``root`` on and of their end
    sites (numpy FK, every ``stride``-th frame); the root comes first."""
    J = len(bvh.joints)
    sel = slice(None, None, stride)
    Rw: list = [None] * J
    pw: list = [None] * J
    pts = []
    for j in range(root, J):
        if j == root:
            Rw[j], pw[j] = rots[j][sel], trans[j][sel]
        else:
            p = bvh.joints[j].parent
            if Rw[p] is None:
                continue
            Rw[j] = Rw[p] @ rots[j][sel]
            pw[j] = pw[p] + np.einsum("fij,fj->fi", Rw[p], trans[j][sel])
        pts.append(pw[j])
        pts += [pw[j] + np.einsum("fij,j->fi", Rw[j], e) for e in bvh.joints[j].end_sites]
    return np.stack(pts, axis=1)


def detect_units(bvh: BVHFile, trans=None, rots=None, root=None) -> tuple[str, float]:
    """The length unit of a file, from its median pelvis height above its lowest joint."""
    if trans is None:
        trans, rots, _ = _local_transforms(bvh)
        root = _merge_ground_root(bvh, trans, rots)
    F = bvh.frames.shape[0]
    pw = _world_positions(bvh, trans, rots, root, max(1, F // 200))
    rootpos = pw[:, 0]
    h = float(np.median(rootpos[:, 1] - pw[:, :, 1].min(axis=1)))
    if h <= 0:  # lying or upside-down clips: fall back to the skeleton's extent
        h = float(np.median(np.ptp(pw, axis=1).max(axis=-1))) / 2
    if not h > 0:
        raise BVHError("cannot infer the length unit (all joints at one point); pass scale=", path=bvh.path)
    name = min(UNIT_CANDIDATES, key=lambda u: abs(np.log(h * UNIT_CANDIDATES[u] / _PELVIS_HEIGHT_M)))
    return name, UNIT_CANDIDATES[name]


def load_bvh(path: str | os.PathLike, character: Character | None = None, scale: float | None = None,
             weight: float = 73.0, sex: str = "male") -> BVHImport:
    """Read a BVH file as a Motion.

    Without ``character`` the character is built from the hierarchy (de Leva masses assigned
    by segment, total ``weight`` kg). With one, joints are matched to bodies by name and each
    joint's rotation is expressed in that body's DOFs. ``scale`` (metres per file unit)
    overrides the unit detection.
    """
    bvh = read_bvh_file(path)
    return bvh_to_motion(bvh, character, scale, weight, sex)


def bvh_to_motion(bvh: BVHFile, character: Character | None = None, scale: float | None = None,
                  weight: float = 73.0, sex: str = "male") -> BVHImport:
    trans, rots, mode = _local_transforms(bvh)
    root = _merge_ground_root(bvh, trans, rots)
    if scale is None:
        units, scale = detect_units(bvh, trans, rots, root)
    else:
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a positive number of metres per file unit, got {scale}")
        units = "given"
    report = ImportReport(units, float(scale), mode, bvh.joints[0].name if root else None)
    keep = [root] + [j for j in range(root + 1, len(bvh.joints))]
    offsets = {}
    for j in keep[1:]:
        t = trans[j]
        dev = float(np.abs(t - t[0]).max())
        if dev > 1e-4 * max(1.0, float(np.abs(t[0]).max())):
            report.dropped_translations[bvh.joints[j].name] = dev * scale
        offsets[j] = t.mean(axis=0) if dev > 0 else t[0]
    built = character is None
    if built:
        from .bvh_character import character_from_bvh
        character = character_from_bvh(bvh, keep, root, {j: o * scale for j, o in offsets.items()},
                                       trans[root][0] * scale, weight, sex, report)
    q = _to_q(bvh, character, keep, trans[root] * scale, rots)
    if built:
        from .bvh_character import add_soles
        character = add_soles(character, q)
    fps = 1.0 / bvh.frame_time
    if abs(fps - round(fps)) < 1e-4 * fps:   # 0.0333333 s is 30 fps, printed with few digits
        fps = float(round(fps))
    name = Path(bvh.path).stem if bvh.path else ""
    return BVHImport(character, Motion(character, q, fps, name), report)


def _to_q(bvh: BVHFile, ch: Character, keep, root_t, rots) -> np.ndarray:
    by_name = {bvh.joints[j].name: j for j in keep}
    missing = [b.name for b in ch.bodies if b.name not in by_name and b.joint.type != "fixed"]
    if missing:
        raise CharacterError(f"the BVH file has no joints named {missing[:5]}"
                             f"{' ...' if len(missing) > 5 else ''} for character {ch.name!r}; "
                             "read it without a character to build one from its hierarchy")
    F = bvh.frames.shape[0]
    q = np.zeros((F, ch.n_dofs))
    for b, s in zip(ch.bodies, ch.q_start[:-1]):
        j = b.joint
        if j.type == "fixed":
            continue
        R = rots[by_name[b.name]]
        if j.type == "free":
            q[:, s:s + 3] = root_t
            q[:, s + 3:s + 7] = hemisphere_continuous(matrix_to_quat(R))
        elif j.type == "ball":
            q[:, s:s + 4] = hemisphere_continuous(matrix_to_quat(R))
        else:
            q[:, s:s + len(j.axes)] = matrix_to_axes(R, j.axes)
    return q


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------
def _fmt(v) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def write_bvh(motion: Motion, path: str | os.PathLike) -> None:
    """Write a motion of any character as BVH (metres, degrees; atomically).

    Joints carry the character's body names and offsets (the same names and local frames as
    ``Character.to_mjcf``); the root has 6 channels, every other joint 3 rotation channels in
    its ``rotation_order``; leaves end in an End Site at their first site (or their tip).
    """
    from ..kinematics import local_rotations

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
            out.append(ind + f"  OFFSET {_fmt(b.offset)}")
            out.append(ind + "  CHANNELS 3 " + " ".join(f"{a}rotation" for a in b.rotation_order))
        kids = [k for k, c in enumerate(ch.bodies) if c.parent == b.name]
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            tip = np.asarray(b.sites[0][1]) if b.sites else _tip(b)
            out.extend([ind + "  End Site", ind + "  {", ind + f"    OFFSET {_fmt(tip)}", ind + "  }"])
        out.append(ind + "}")

    emit(0, 0)
    # Euler angles for all bodies sharing a rotation order in one pass over the frames
    angles = [None] * ch.n_bodies
    for order in sorted({b.rotation_order for b in ch.bodies}):
        idx = [i for i, b in enumerate(ch.bodies) if b.rotation_order == order]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # gimbal lock is handled by the continuity choice
            e = np.degrees(matrix_to_euler(Rl[:, idx], order))
        for k, i in enumerate(idx):
            angles[i] = e[:, k]
    data = np.concatenate([motion.q[:, :3]] + angles, axis=1)
    out += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {1.0 / motion.fps:.9g}"]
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
