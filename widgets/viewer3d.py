"""The 3D motion viewer: the character's real shapes (the model's capsules and boxes) in three.js,
with the floor, raised planes and bars the detection found, contact markers, the COM, its path
and optional momentum arrows; orbit (drag), pan (right drag) and zoom (wheel); a timeline that
plays at the motion's fps inside the browser. Several motions show side by side or overlaid
(the sketch faded under its result).

It is an anywidget module: the JavaScript (``widgets/static/viewer3d.js``, three.js bundled from
npm by ``make js``) ships inside the package, so nothing is fetched at run time. Every frame's
body poses travel to the browser once, when the motions are set; playing and scrubbing never
call back into the kernel (the kernel hears of the frame when playback stops)."""
from __future__ import annotations

from pathlib import Path

import anywidget
import numpy as np
import traitlets
from scipy.spatial.transform import Rotation

from sketchmotion.character.model import Box, Capsule
from sketchmotion.errors import SketchmotionError
from sketchmotion.kinematics.chunked import com_path, world_states
from sketchmotion.motion import Motion
from sketchmotion.render.stick import travel_axis

BUNDLE = Path(__file__).with_name("static") / "viewer3d.js"
LAYOUTS = ("side", "overlay")
SPACING = 1.2                  # m between motions shown side by side (across the travel)
COLORS = (0x222222, 0x1f77b4, 0x9467bd, 0x8c564b)     # each motion's COM path


class ViewerBundleMissing(SketchmotionError, RuntimeError):
    """The viewer's JavaScript bundle was not built (a source checkout before ``make js``)."""


def _bundle() -> str:
    if not BUNDLE.exists():
        raise ViewerBundleMissing(f"the 3D viewer's JavaScript is missing ({BUNDLE}); build it with `make js` "
                                  "(npm install and esbuild in widgets/js), or install a built package")
    return BUNDLE.read_text()


def _round(a, digits: int = 5) -> list:
    # 1e-5 m and 1e-5 of a quaternion: invisible, and the JSON a third of full precision
    return np.round(np.asarray(a, dtype=np.float64), digits).ravel().tolist()


def body_shapes(ch) -> list[dict]:
    """The character's bodies as the front end draws them: name, side, shapes (body frame)."""
    out = []
    for b in ch.bodies:
        shapes = []
        for s in b.shapes:
            if isinstance(s, Capsule):
                shapes.append({"type": "capsule", "p0": list(map(float, s.p0)), "p1": list(map(float, s.p1)),
                               "radius": float(s.radius)})
            elif isinstance(s, Box):
                shapes.append({"type": "box", "center": list(map(float, s.center)), "half": list(map(float, s.half))})
        out.append({"name": b.name, "side": b.side, "shapes": shapes})
    return out


def motion_frames(motion: Motion, detection=None) -> dict:
    """One motion's frames for the front end: per frame and body the world position and
    rotation (x, y, z, qx, qy, qz, qw), the COM path, the COM velocity (central differences),
    and the detection's contacts as world points over their frames."""
    ch, q = motion.character, np.asarray(motion.q, dtype=np.float64)
    R, p = world_states(ch, q)
    T, B = R.shape[:2]
    quat = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(T, B, 4)
    com = com_path(ch, q)
    velocity = np.gradient(com, 1.0 / motion.fps, axis=0) if T > 1 else np.zeros_like(com)
    contacts = []
    for c in (detection.contacts if detection is not None else ()):
        b = ch.body_index(c.body)
        frames = np.arange(c.first, min(c.last, T - 1) + 1)
        pts = np.einsum("tij,j->ti", R[frames, b], np.asarray(c.local_point)) + p[frames, b]
        contacts.append({"first": int(c.first), "last": int(frames[-1]), "category": c.category, "points": _round(pts)})
    return {"frames": _round(np.concatenate([p, quat], axis=-1)), "com": _round(com), "velocity": _round(velocity, 4),
            "contacts": contacts}


def _environment(detection, points: np.ndarray) -> dict:
    """Floor, raised planes (blocks sized to the contacts on them) and bars for the front end."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    env = {"floor": 0.0, "planes": [], "bars": [], "center": _round(0.5 * (lo + hi))}
    if detection is None:
        return env
    e = detection.environment
    if e.floor is not None:
        env["floor"] = float(e.floor)
    by_key = {(c.body, c.first, c.last): c for c in detection.contacts}
    for plane in e.planes:
        if abs(plane.height - env["floor"]) < 0.01:          # the floor itself
            continue
        pts = np.array([by_key[k].world_point for k in plane.contacts if k in by_key] or [plane.point], dtype=np.float64)
        a, b = pts.min(axis=0) - 0.2, pts.max(axis=0) + 0.2
        env["planes"].append({"height": float(plane.height), "center": [float((a[0] + b[0]) / 2), float((a[2] + b[2]) / 2)],
                              "size": [float(b[0] - a[0]), float(b[2] - a[2])]})
    for bar in e.bars:
        env["bars"].append({"point": list(map(float, bar.point)), "direction": list(map(float, bar.direction))})
    return env


class Viewer3D(anywidget.AnyWidget):
    """``Viewer3D(sketch_motion, result, labels=("sketch", "synthesized"), layout="side")``: the
    motions (any number, any lengths) in one 3D scene. ``layout`` 'side' puts them next to each
    other across the direction of travel, 'overlay' draws them in place, the first ones faded.
    With a ``detection`` (a Solution's) its contacts show as markers (green positional, orange
    sliding) and its raised planes and bars as blocks and rods; ``stages`` ((kind, first, last))
    names the frame's stage in the readout. ``frame`` and ``playing`` are synced both ways."""

    _esm = traitlets.Unicode(_bundle() if BUNDLE.exists() else "").tag(sync=True)
    bodies = traitlets.List().tag(sync=True)
    motions = traitlets.List().tag(sync=True)
    environment = traitlets.Dict().tag(sync=True)
    stages = traitlets.List().tag(sync=True)
    fps = traitlets.Float(30.0).tag(sync=True)
    frame = traitlets.Int(0).tag(sync=True)
    playing = traitlets.Bool(False).tag(sync=True)
    center = traitlets.List([0.0, 1.0, 0.0]).tag(sync=True)
    extent = traitlets.Float(1.0).tag(sync=True)
    width = traitlets.Int(760).tag(sync=True)
    height = traitlets.Int(440).tag(sync=True)
    show_com = traitlets.Bool(True).tag(sync=True)
    show_path = traitlets.Bool(True).tag(sync=True)
    show_contacts = traitlets.Bool(True).tag(sync=True)
    show_momentum = traitlets.Bool(False).tag(sync=True)

    def __init__(self, *motions: Motion, labels=None, layout: str = "side", detection=None, stages=(),
                 width: int = 760, height: int = 440, momentum: bool = False):
        if not BUNDLE.exists():
            _bundle()                                   # raises with what to do
        if not motions:
            raise ValueError("Viewer3D needs at least one motion")
        if any(not isinstance(m, Motion) for m in motions):
            raise TypeError("Viewer3D shows Motion objects (a Solution's .motion, a Sketch's .interpolate())")
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        if len({m.character.name for m in motions}) > 1:
            raise ValueError("Viewer3D shows motions of one character: got "
                             f"{sorted({m.character.name for m in motions})}")
        labels = list(labels) if labels is not None else [m.name or f"motion {i + 1}" for i, m in enumerate(motions)]
        if len(labels) != len(motions):
            raise ValueError(f"{len(motions)} motions but {len(labels)} labels")
        if not (200 <= int(width) <= 4000 and 150 <= int(height) <= 4000):
            raise ValueError(f"width and height are pixels (200..4000, 150..4000), got {width} x {height}")
        first = motions[0]
        across = np.array([1.0, 0.0, 0.0]) if travel_axis(first.character, first.q) == "z" else np.array([0.0, 0.0, 1.0])
        out, points = [], []
        for i, (m, label) in enumerate(zip(motions, labels)):
            data = motion_frames(m, detection if i == len(motions) - 1 else None)
            offset = across * SPACING * (i - (len(motions) - 1) / 2) if layout == "side" else np.zeros(3)
            faded = layout == "overlay" and i < len(motions) - 1
            data.update(label=str(label), offset=offset.tolist(), opacity=0.35 if faded else 1.0,
                        path_color=COLORS[i % len(COLORS)])
            out.append(data)
            points.append(np.asarray(data["frames"]).reshape(-1, 7)[:, :3] + offset)
        pts = np.concatenate(points)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        super().__init__(bodies=body_shapes(first.character), motions=out, environment=_environment(detection, pts),
                         stages=[[str(k), int(a), int(b)] for k, a, b in stages], fps=float(first.fps),
                         center=_round(0.5 * (lo + hi)), extent=float(max(0.5 * np.linalg.norm(hi - lo), 0.5)),
                         width=int(width), height=int(height), show_momentum=bool(momentum))
        self.labels = labels
        self.n_frames = max(m.n_frames for m in motions)


def solution_viewer_3d(sketch_motion: Motion, sol, layout: str = "overlay", **kw) -> Viewer3D:
    """The 3D viewer of a synthesis: the sketch faded under the Solution's motion (or beside it with
    ``layout='side'``), its contacts, planes, bars and stages."""
    return Viewer3D(sketch_motion, sol.motion, labels=("sketch", f"synthesized ({sol.report.status})"),
                    layout=layout, detection=sol.detection, stages=sol.problem.stages, **kw)
