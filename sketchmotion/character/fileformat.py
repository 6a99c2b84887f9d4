"""Readable character files (JSON, or TOML for reading) with schema errors naming the field.

Schema (``format = "sketchmotion-character"``, ``version = 1``)::

    {"format": "sketchmotion-character", "version": 1, "name": "my-robot",
     "meta": {"source": "..."},
     "bodies": [
       {"name": "pelvis", "parent": null, "joint": {"type": "free"},
        "offset": [0, 1, 0], "mass": 10.0, "com": [0, 0.1, 0],
        "inertia": [[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]],      # or [ixx, iyy, izz]
        "shapes": [{"capsule": {"p0": [0,0,0], "p1": [0,0.2,0], "radius": 0.1}},
                   {"box": {"center": [0,0,0], "half": [0.1,0.1,0.1]}}],
        "sites": {"head_top": [0, 0.3, 0]}, "segment": "pelvis", "side": "center"},
       {"name": "l_shank", "parent": "l_thigh",
        "joint": {"type": "euler", "axes": "x", "lower": [0], "upper": [2.6]}, ...}]}

Units are SI (metres, kilograms, radians). The root must be first and have a free joint.
"""
from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CharacterError, CharacterFileError
from ..limits import total_mass_problem
from .model import JOINT_TYPES, SEGMENT_KINDS, Body, Box, Capsule, Character, Joint

FORMAT = "sketchmotion-character"
VERSION = 1


def character_to_dict(ch: Character) -> dict:
    def shape(s):
        if isinstance(s, Capsule):
            return {"capsule": {"p0": list(s.p0), "p1": list(s.p1), "radius": s.radius}}
        return {"box": {"center": list(s.center), "half": list(s.half)}}

    bodies = []
    for b in ch.bodies:
        j: dict[str, Any] = {"type": b.joint.type}
        if b.joint.type == "euler":
            j.update(axes=b.joint.axes, lower=list(b.joint.lower), upper=list(b.joint.upper))
        elif b.joint.type in ("ball", "free"):
            j["max_angle"] = b.joint.max_angle
        bodies.append({
            "name": b.name, "parent": b.parent, "joint": j, "offset": list(b.offset),
            "mass": b.mass, "com": list(b.com), "inertia": [list(r) for r in b.inertia],
            "shapes": [shape(s) for s in b.shapes], "sites": {n: list(p) for n, p in b.sites},
            "segment": b.segment, "side": b.side, "rotation_order": b.rotation_order,
        })
    return {"format": FORMAT, "version": VERSION, "name": ch.name, "meta": dict(ch.meta),
            "bodies": bodies}


def save_character(ch: Character, path: str | os.PathLike) -> None:
    """Write a character as JSON (atomically: a temporary file renamed into place) to a
    ``.json`` path (TOML is read only; another suffix would not load back)."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise CharacterError(f"{path}: characters are written as JSON, so give a .json path (TOML is read only)")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(character_to_dict(ch), indent=1))
    os.replace(tmp, path)


def load_character(path: str | os.PathLike) -> Character:
    """Read a character file (.json or .toml); schema errors name the file and the field."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise CharacterFileError(f"cannot read: {e.strerror}", path=str(path)) from None
    if not raw.strip():
        raise CharacterFileError("the file is empty (a character is a JSON or TOML object)", path=str(path))
    try:
        if path.suffix.lower() == ".toml":
            data = tomllib.loads(raw.decode("utf-8"))
        else:
            data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        raise CharacterFileError(f"not valid {path.suffix.lstrip('.') or 'JSON'}: {e}", path=str(path)) from None
    except RecursionError:
        raise CharacterFileError("not a character: its values are nested too deeply", path=str(path)) from None
    return character_from_dict(data, path=str(path))


def character_from_dict(data: Any, path: str | None = None) -> Character:
    def fail(field, msg):
        raise CharacterFileError(msg, field=field, path=path)

    def vec(v, field, n=3):
        if not isinstance(v, (list, tuple)) or len(v) != n or not all(_is_num(x) for x in v):
            fail(field, f"expected a list of {n} numbers, got {v!r}")
        return tuple(float(x) for x in v)

    def num(v, field, positive=False):
        if not _is_num(v) or (positive and v <= 0):
            fail(field, f"expected a {'positive ' if positive else ''}number, got {v!r}")
        return float(v)

    if not isinstance(data, dict):
        fail(None, "the top level must be an object")
    if data.get("format", FORMAT) != FORMAT:
        fail("format", f"expected {FORMAT!r}, got {data.get('format')!r}")
    if data.get("version", VERSION) != VERSION:
        fail("version", f"this sketchmotion reads version {VERSION}, got {data.get('version')!r}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        fail("name", "expected a non-empty string")
    bl = data.get("bodies")
    if not isinstance(bl, list) or not bl:
        fail("bodies", "expected a non-empty list of bodies")
    bodies = []
    for i, b in enumerate(bl):
        f = f"bodies[{i}]"
        if not isinstance(b, dict):
            fail(f, "expected an object")
        unknown = set(b) - {"name", "parent", "joint", "offset", "mass", "com", "inertia", "shapes",
                            "sites", "segment", "side", "rotation_order"}
        if unknown:
            fail(f"{f}.{sorted(unknown)[0]}", "unknown field")
        bname = b.get("name")
        if not isinstance(bname, str) or not bname:
            fail(f"{f}.name", "expected a non-empty string")
        parent = b.get("parent")
        if parent is not None and not isinstance(parent, str):
            fail(f"{f}.parent", "expected a body name or null")
        j = b.get("joint")
        if not isinstance(j, dict):
            fail(f"{f}.joint", "expected an object with a 'type'")
        jt = j.get("type")
        if jt not in JOINT_TYPES:
            fail(f"{f}.joint.type", f"expected one of {list(JOINT_TYPES)}, got {jt!r}")
        axes = j.get("axes", "")
        if not isinstance(axes, str):
            fail(f"{f}.joint.axes", "expected a string such as 'x' or 'zx'")
        lower = j.get("lower", ())
        upper = j.get("upper", ())
        for k, v in (("lower", lower), ("upper", upper)):
            if not isinstance(v, (list, tuple)) or not all(_is_num(x) for x in v):
                fail(f"{f}.joint.{k}", "expected a list of numbers (radians)")
        try:
            joint = Joint(jt, axes, tuple(lower), tuple(upper),
                          num(j.get("max_angle", math.pi), f"{f}.joint.max_angle", positive=True))
        except CharacterError as e:
            fail(f"{f}.joint", str(e))
        inertia = b.get("inertia", [0.0, 0.0, 0.0])
        if isinstance(inertia, list) and len(inertia) == 3 and all(_is_num(x) for x in inertia):
            inertia = np.diag([float(x) for x in inertia])
        elif isinstance(inertia, list) and len(inertia) == 3:
            inertia = np.array([vec(r, f"{f}.inertia[{k}]") for k, r in enumerate(inertia)])
        else:
            fail(f"{f}.inertia", "expected [ixx, iyy, izz] or a 3x3 list of lists (kg m^2)")
        shapes = []
        if not isinstance(b.get("shapes", []), list):
            fail(f"{f}.shapes", "expected a list of {'capsule': {...}} or {'box': {...}}")
        for k, s in enumerate(b.get("shapes", [])):
            sf = f"{f}.shapes[{k}]"
            if isinstance(s, dict) and set(s) == {"capsule"} and isinstance(s["capsule"], dict):
                c = s["capsule"]
                shapes.append(Capsule(vec(c.get("p0"), sf + ".capsule.p0"), vec(c.get("p1"), sf + ".capsule.p1"),
                                      num(c.get("radius"), sf + ".capsule.radius", positive=True)))
            elif isinstance(s, dict) and set(s) == {"box"} and isinstance(s["box"], dict):
                c = s["box"]
                shapes.append(Box(vec(c.get("center"), sf + ".box.center"), vec(c.get("half"), sf + ".box.half")))
            else:
                fail(sf, "expected {'capsule': {...}} or {'box': {...}}")
        sites = b.get("sites", {})
        if not isinstance(sites, dict):
            fail(f"{f}.sites", "expected an object of name: [x, y, z]")
        segment = b.get("segment", "other")
        if segment not in SEGMENT_KINDS:
            fail(f"{f}.segment", f"expected one of {list(SEGMENT_KINDS)}, got {segment!r}")
        side = b.get("side", "center")
        if side not in ("left", "right", "center"):
            fail(f"{f}.side", f"expected 'left', 'right' or 'center', got {side!r}")
        order = b.get("rotation_order", "ZXY")
        if not isinstance(order, str) or sorted(order.upper()) != ["X", "Y", "Z"]:
            fail(f"{f}.rotation_order", f"expected a permutation of 'XYZ', got {order!r}")
        try:
            bodies.append(Body(
                bname, parent, joint, vec(b.get("offset", [0, 0, 0]), f"{f}.offset"),
                num(b.get("mass", 0.0), f"{f}.mass"), vec(b.get("com", [0, 0, 0]), f"{f}.com"),
                tuple(tuple(float(x) for x in r) for r in inertia), tuple(shapes),
                tuple((str(n), vec(p, f"{f}.sites.{n}")) for n, p in sites.items()),
                segment, side, order.upper()))
        except CharacterError as e:
            fail(f, str(e))
    meta = data.get("meta", {})
    if not isinstance(meta, dict):
        fail("meta", "expected an object")
    problem = total_mass_problem(sum(b.mass for b in bodies))
    if problem:
        fail("bodies[*].mass", problem)
    try:
        return Character(name, tuple(bodies), tuple((str(k), str(v)) for k, v in meta.items()))
    except CharacterError as e:
        fail("bodies", str(e))


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
