"""Offscreen frames of a character's motion with pyrender: ground, capsules, COM, contacts and
what the contacts rest on (raised planes as boxes, bars as rods)."""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
import trimesh

from ..character.model import Box, Capsule, Character
from ..errors import RenderError
from ..kinematics import center_of_mass, forward_kinematics
from .gl import import_pyrender


@dataclass(frozen=True)
class Marker:
    """A world point shown as a small sphere during frames [first, last]."""

    point: tuple[float, float, float]
    first: int
    last: int
    color: tuple[float, float, float] = (0.1, 0.8, 0.2)


def contact_markers(detection) -> list[Marker]:
    """A detection's contacts as markers (green: positional, orange: sliding)."""
    colors = {"positional": (0.1, 0.8, 0.2), "sliding": (0.95, 0.6, 0.1)}
    return [Marker(c.world_point, c.first, c.last, colors[c.category]) for c in detection.contacts]


def body_mesh(body) -> trimesh.Trimesh | None:
    parts = []
    for s in body.shapes:
        if isinstance(s, Capsule):
            a, b = np.asarray(s.p0), np.asarray(s.p1)
            d = b - a
            L = float(np.linalg.norm(d))
            if L < 1e-9:
                m = trimesh.creation.icosphere(subdivisions=2, radius=s.radius)
                m.apply_translation(a)
            else:
                m = trimesh.creation.capsule(height=L, radius=s.radius, count=[12, 12])
                T = trimesh.geometry.align_vectors([0, 0, 1], d / L)
                T[:3, 3] = (a + b) / 2
                m.apply_transform(T)
            parts.append(m)
        elif isinstance(s, Box):
            m = trimesh.creation.box(extents=2 * np.asarray(s.half))
            m.apply_translation(s.center)
            parts.append(m)
    return trimesh.util.concatenate(parts) if parts else None


BOX_SIDE = 0.7            # m: a raised plane drawn as a box this wide about its contacts' mean point
BAR_LENGTH, BAR_RADIUS = 2.0, 0.02


def environment_meshes(env) -> list[trimesh.Trimesh]:
    """Meshes of an :class:`~sketchmotion.detect.environment.Environment`: each raised plane a box
    from the floor (or y = 0) up to its height under its contacts, each bar a rod along its line."""
    floor = env.floor if env.floor is not None else 0.0
    out = []
    for pl in env.planes:
        h = pl.height - floor
        if h > 1e-3:
            box = trimesh.creation.box(extents=(BOX_SIDE, h, BOX_SIDE))
            box.apply_translation((pl.point[0], floor + h / 2, pl.point[2]))
            out.append(box)
    for b in env.bars:
        rod = trimesh.creation.cylinder(radius=BAR_RADIUS, height=BAR_LENGTH)      # along z
        d = np.asarray(b.direction, float)
        M = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d)
        M[:3, 3] = b.point
        rod.apply_transform(M)
        out.append(rod)
    return out


def _checker(size: float = 12.0, tile: float = 0.5) -> trimesh.Trimesh:
    n = int(size / tile)
    verts, faces, colors = [], [], []
    for i in range(-n, n):
        for j in range(-n, n):
            x0, z0 = i * tile, j * tile
            k = len(verts)
            verts += [[x0, 0, z0], [x0 + tile, 0, z0], [x0 + tile, 0, z0 + tile], [x0, 0, z0 + tile]]
            faces += [[k, k + 2, k + 1], [k, k + 3, k + 2]]
            c = [200, 200, 205, 255] if (i + j) % 2 else [150, 150, 160, 255]
            colors += [c] * 4
    return trimesh.Trimesh(np.array(verts, float), np.array(faces), vertex_colors=np.array(colors, np.uint8),
                           process=False)


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = eye - target
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = x, y, z, eye
    return M


def framing_camera(points: np.ndarray, yfov: float = np.pi / 4, side=(1.0, 0.35, 0.35)) -> np.ndarray:
    """A camera pose that keeps all ``points`` (N, 3) in view, looking from ``side``."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = (lo + hi) / 2
    radius = 0.5 * float(np.linalg.norm(hi - lo)) + 0.3
    d = np.asarray(side, float)
    d /= np.linalg.norm(d)
    dist = radius / np.tan(yfov / 2) * 1.05
    return look_at(center + dist * d, center)


class MotionRenderer:
    """Renders poses of one character; reuse it for all frames of a motion."""

    def __init__(self, character: Character, width: int = 640, height: int = 480,
                 show_com: bool = True, camera_pose: np.ndarray | None = None, environment=None):
        pyrender = import_pyrender()
        self.pyrender = pyrender
        self.character = character
        self.scene = pyrender.Scene(bg_color=[0.93, 0.95, 1.0, 1.0], ambient_light=[0.35, 0.35, 0.35])
        self.scene.add(pyrender.Mesh.from_trimesh(_checker(), smooth=False))
        grey = pyrender.MetallicRoughnessMaterial(baseColorFactor=[0.55, 0.5, 0.45, 1.0], roughnessFactor=0.8)
        for m in environment_meshes(environment) if environment is not None else ():
            self.scene.add(pyrender.Mesh.from_trimesh(m, material=grey))
        mat = pyrender.MetallicRoughnessMaterial(baseColorFactor=[0.25, 0.45, 0.85, 1.0], metallicFactor=0.1,
                                                 roughnessFactor=0.7)
        self.nodes = []
        for b in character.bodies:
            m = body_mesh(b)
            self.nodes.append(None if m is None else self.scene.add(pyrender.Mesh.from_trimesh(m, material=mat)))
        self.com_node = None
        if show_com:
            sph = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
            red = pyrender.MetallicRoughnessMaterial(baseColorFactor=[0.9, 0.1, 0.1, 1.0])
            self.com_node = self.scene.add(pyrender.Mesh.from_trimesh(sph, material=red))
        self._marker_mesh = {}
        self._marker_nodes = []
        self.camera = pyrender.PerspectiveCamera(yfov=np.pi / 4, aspectRatio=width / height)
        self.cam_node = self.scene.add(self.camera, pose=camera_pose if camera_pose is not None else np.eye(4))
        self.scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=3.0),
                       pose=look_at([2.0, 5.0, 3.0], [0, 0, 0]))
        try:
            self.renderer = pyrender.OffscreenRenderer(width, height)
        except Exception as e:
            raise RenderError(f"cannot create an offscreen OpenGL context: {e}. With no EGL available, "
                              "install libosmesa6 and PyOpenGL>=3.1.5 and set PYOPENGL_PLATFORM=osmesa") from e

    def set_camera(self, pose: np.ndarray) -> None:
        self.scene.set_pose(self.cam_node, pose)

    def render(self, R: np.ndarray, p: np.ndarray, com: np.ndarray | None = None,
               markers: Sequence[Marker] = ()) -> np.ndarray:
        """One frame (H, W, 3) uint8 from body rotations R (B, 3, 3) and positions p (B, 3)."""
        for node, Ri, pi in zip(self.nodes, R, p):
            if node is not None:
                M = np.eye(4)
                M[:3, :3], M[:3, 3] = Ri, pi
                self.scene.set_pose(node, M)
        if self.com_node is not None and com is not None:
            M = np.eye(4)
            M[:3, 3] = com
            self.scene.set_pose(self.com_node, M)
        for n in self._marker_nodes:
            self.scene.remove_node(n)
        self._marker_nodes = []
        for mk in markers:
            mesh = self._marker_mesh.get(mk.color)
            if mesh is None:
                sph = trimesh.creation.icosphere(subdivisions=1, radius=0.03)
                mat = self.pyrender.MetallicRoughnessMaterial(baseColorFactor=list(mk.color) + [1.0])
                mesh = self._marker_mesh[mk.color] = self.pyrender.Mesh.from_trimesh(sph, material=mat)
            M = np.eye(4)
            M[:3, 3] = mk.point
            self._marker_nodes.append(self.scene.add(mesh, pose=M))
        color, _ = self.renderer.render(self.scene)
        return color

    def close(self) -> None:
        self.renderer.delete()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def render_motion(motion, width: int = 640, height: int = 480, frames: Iterable[int] | None = None,
                  show_com: bool = True, markers: Sequence[Marker] = (), progress: bool = True,
                  environment=None) -> np.ndarray:
    """Frames (N, H, W, 3) uint8 of a Motion (all frames, or those in ``frames``), with the
    boxes and bars of ``environment`` (a detection's :attr:`~sketchmotion.detect.Detection.environment`)."""
    from tqdm.auto import tqdm

    ch = motion.character
    idx = np.arange(motion.n_frames) if frames is None else np.asarray(list(frames), dtype=int)
    with torch.no_grad():
        q = motion.tensor()[idx]
        fk = forward_kinematics(ch, q)
        com = center_of_mass(ch, q).numpy()
    R, p = fk.R.numpy(), fk.p.numpy()
    cam = framing_camera(np.concatenate([p.reshape(-1, 3), com]))
    out = np.empty((len(idx), height, width, 3), np.uint8)
    with MotionRenderer(ch, width, height, show_com, cam, environment) as r:
        for k, f in enumerate(tqdm(idx, desc="render", unit="frame", disable=not progress)):
            shown = [m for m in markers if m.first <= f <= m.last]
            out[k] = r.render(R[k], p[k], com[k], shown)
    return out
