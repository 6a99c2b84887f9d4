"""The constant character model: bodies in a tree, joints, DOF layout, mass and geometry.

A :class:`Character` is immutable and shared (the model of the Pinocchio/MuJoCo split); poses
and motions are separate data (:class:`sketchmotion.motion.Motion`), and the algorithms are free
functions in :mod:`sketchmotion.kinematics`.

Frames: each body's frame sits at its joint. In the zero pose every joint frame is aligned with
the world (Y up); the world transform of body i is ``W_i = W_parent @ T(offset_i) @ R_i(q)``,
which is exactly BVH's OFFSET-then-rotate rule.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..errors import CharacterError
from ..limits import BODY_MASS_KG, BODY_SIZE_M, POSITION_M, SHAPE_MIN_M

JOINT_TYPES = ("free", "ball", "euler", "fixed")
SEGMENT_KINDS = (
    "pelvis", "abdomen", "thorax", "head", "upper_arm", "forearm", "hand",
    "thigh", "shank", "foot", "toes", "other",
)
_QUAT_NAMES = ("qw", "qx", "qy", "qz")


@dataclass(frozen=True)
class Joint:
    """How a body moves relative to its parent.

    type: ``free`` (3 translations + quaternion, roots only), ``ball`` (quaternion),
    ``euler`` (angles about the intrinsic ``axes``, e.g. "x" for a hinge, "xz" for a
    universal joint), ``fixed``. Limits are radians: ``lower``/``upper`` per Euler axis,
    ``max_angle`` the largest rotation a ball joint may make from its zero pose.
    """

    type: str
    axes: str = ""
    lower: tuple[float, ...] = ()
    upper: tuple[float, ...] = ()
    max_angle: float = float(np.pi)

    def __post_init__(self):
        if self.type not in JOINT_TYPES:
            raise CharacterError(f"joint type must be one of {JOINT_TYPES}, got {self.type!r}")
        axes = self.axes.lower()
        object.__setattr__(self, "axes", axes)
        if self.type == "euler":
            if not axes or any(a not in "xyz" for a in axes) or len(axes) > 3:
                raise CharacterError(f"euler joint axes must be 1-3 letters of 'xyz', got {self.axes!r}")
            lo = tuple(float(v) for v in (self.lower or (-np.pi,) * len(axes)))
            hi = tuple(float(v) for v in (self.upper or (np.pi,) * len(axes)))
            if len(lo) != len(axes) or len(hi) != len(axes):
                raise CharacterError(f"euler joint with axes {axes!r} needs {len(axes)} lower/upper limits")
            if any(a > b for a, b in zip(lo, hi)):
                raise CharacterError(f"joint limits have lower > upper: {lo} {hi}")
            object.__setattr__(self, "lower", lo)
            object.__setattr__(self, "upper", hi)
        elif axes:
            raise CharacterError(f"only euler joints take axes (a {self.type} joint got {axes!r})")

    @property
    def nq(self) -> int:
        return {"free": 7, "ball": 4, "fixed": 0}.get(self.type, len(self.axes))

    def coord_names(self) -> tuple[str, ...]:
        if self.type == "free":
            return ("tx", "ty", "tz") + _QUAT_NAMES
        if self.type == "ball":
            return _QUAT_NAMES
        if self.type == "euler":
            return tuple("r" + a for a in self.axes)
        return ()


@dataclass(frozen=True)
class Capsule:
    """Segment ``p0``-``p1`` (body frame, metres) swept by a sphere of ``radius``."""

    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Signed distance (m) of body-frame points x (..., 3): negative inside."""
        a, b = np.asarray(self.p0), np.asarray(self.p1)
        d = b - a
        dd = float(d @ d)
        t = np.zeros(x.shape[:-1]) if dd == 0 else np.clip(((x - a) @ d) / dd, 0.0, 1.0)
        return np.linalg.norm(x - (a + t[..., None] * d), axis=-1) - self.radius


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in the body frame: ``center`` and ``half`` extents (m)."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]

    def distance(self, x: np.ndarray) -> np.ndarray:
        q = np.abs(x - np.asarray(self.center)) - np.asarray(self.half)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(np.max(q, axis=-1), 0.0)
        return outside + inside


@dataclass(frozen=True)
class Body:
    """One rigid body. Mass properties are in the body frame: ``com`` (m) and ``inertia``
    (kg m^2, 3x3, about the COM). ``segment`` says which de Leva segment it represents and
    ``side`` is ``left``/``right``/``center``; ``sites`` are named body-frame points (toe tip,
    heel, head top); ``rotation_order`` is the Euler order the BVH writer uses for it."""

    name: str
    parent: str | None
    joint: Joint
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass: float = 0.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[tuple[float, float, float], ...] = ((0.0,) * 3,) * 3
    shapes: tuple[Capsule | Box, ...] = ()
    sites: tuple[tuple[str, tuple[float, float, float]], ...] = ()
    segment: str = "other"
    side: str = "center"
    rotation_order: str = "ZXY"

    def __post_init__(self):
        if self.segment not in SEGMENT_KINDS:
            raise CharacterError(f"body {self.name!r}: segment must be one of {SEGMENT_KINDS}")
        if self.mass < 0 or not np.isfinite(self.mass):
            raise CharacterError(f"body {self.name!r}: mass must be >= 0, got {self.mass}")
        if self.mass > BODY_MASS_KG:
            raise CharacterError(f"body {self.name!r}: mass {self.mass:g} kg is more than {BODY_MASS_KG:,.0f} kg")
        # the root's offset is where the default pose stands (a position), every other a bone
        # (the largest component first: the norm of a 1e308 vector overflows)
        def within(v, bound):
            return bool(np.all(np.abs(v) <= bound) and np.linalg.norm(v) <= bound)

        root_placed = self.parent is None and within(self.offset, POSITION_M)
        for what, v in (("offset", self.offset), ("com", self.com)) + tuple((f"site {n!r}", p) for n, p in self.sites):
            if (what == "offset" and root_placed) or within(v, BODY_SIZE_M):
                continue
            raise CharacterError(f"body {self.name!r}: {what} {tuple(v)} is more than "
                                 f"{POSITION_M if what == 'offset' and self.parent is None else BODY_SIZE_M:g} m long")
        for s in self.shapes:
            size, pts = ((s.radius, (s.p0, s.p1)) if isinstance(s, Capsule) else (min(s.half), (s.center,)))
            far = max(np.linalg.norm(p) for p in pts) + (s.radius if isinstance(s, Capsule) else max(s.half))
            if not SHAPE_MIN_M <= size or not far <= BODY_SIZE_M:
                raise CharacterError(f"body {self.name!r}: a {type(s).__name__.lower()} must measure at least "
                                     f"{SHAPE_MIN_M:g} m and reach at most {BODY_SIZE_M:g} m from the joint, got {s}")
        I = np.asarray(self.inertia, dtype=float)
        if I.shape == (3, 3) and not (np.all(np.isfinite(I)) and np.abs(I).max() <= BODY_MASS_KG * BODY_SIZE_M ** 2):
            raise CharacterError(f"body {self.name!r}: inertia entries must be within "
                                 f"{BODY_MASS_KG * BODY_SIZE_M ** 2:g} kg m^2")
        if I.shape != (3, 3) or not np.allclose(I, I.T, atol=1e-12):
            raise CharacterError(f"body {self.name!r}: inertia must be a symmetric 3x3 matrix")
        if np.linalg.eigvalsh(I).min() < -1e-12:
            raise CharacterError(f"body {self.name!r}: inertia is not positive semi-definite")

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Signed distance (m) of body-frame points to the body's geometry (inf if none)."""
        x = np.asarray(x, dtype=np.float64)
        if not self.shapes:
            return np.full(x.shape[:-1], np.inf)
        return np.min([s.distance(x) for s in self.shapes], axis=0)


@dataclass(frozen=True, eq=False)
class Character:
    """An immutable articulated character. ``bodies`` are ordered parents-first."""

    name: str
    bodies: tuple[Body, ...]
    meta: tuple[tuple[str, str], ...] = field(default=())

    def __post_init__(self):
        names = [b.name for b in self.bodies]
        if not names:
            raise CharacterError("a character needs at least one body")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise CharacterError(f"body names must be unique, repeated: {dup}")
        seen: set[str] = set()
        for i, b in enumerate(self.bodies):
            if b.parent is None:
                if i != 0:
                    raise CharacterError(f"only the first body may be the root; {b.name!r} has no parent")
            elif b.parent not in seen:
                raise CharacterError(f"body {b.name!r}: parent {b.parent!r} must come before it")
            if b.joint.type == "free" and b.parent is not None:
                raise CharacterError(f"body {b.name!r}: a free joint is only allowed on the root")
            seen.add(b.name)
        if self.bodies[0].joint.type != "free":
            raise CharacterError("the root body needs a free joint (3 translations + quaternion)")

    # ----- topology and DOF layout -------------------------------------------------------
    @cached_property
    def body_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bodies)

    @cached_property
    def parents(self) -> np.ndarray:
        """(B,) parent index of each body, -1 for the root."""
        idx = {n: i for i, n in enumerate(self.body_names)}
        return np.array([-1 if b.parent is None else idx[b.parent] for b in self.bodies])

    @cached_property
    def ancestry(self) -> np.ndarray:
        """(B, B) bool: ``[b, a]`` is true when body a is b or one of its ancestors (a's joint
        moves b)."""
        A = np.eye(len(self.bodies), dtype=bool)
        for i, p in enumerate(self.parents):          # parents come first
            if p >= 0:
                A[i] |= A[p]
        return A

    @cached_property
    def depth(self) -> np.ndarray:
        d = np.zeros(len(self.bodies), dtype=int)
        for i, p in enumerate(self.parents):
            if p >= 0:
                d[i] = d[p] + 1
        return d

    @cached_property
    def q_start(self) -> np.ndarray:
        """(B+1,) index of each body's first coordinate in q (last entry = n_dofs)."""
        return np.concatenate([[0], np.cumsum([b.joint.nq for b in self.bodies])]).astype(int)

    @property
    def n_dofs(self) -> int:
        return int(self.q_start[-1])

    @property
    def n_bodies(self) -> int:
        return len(self.bodies)

    @cached_property
    def dof_names(self) -> tuple[str, ...]:
        return tuple(f"{b.name}:{c}" for b in self.bodies for c in b.joint.coord_names())

    def dof_index(self, name: str) -> int:
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise CharacterError(
                f"character {self.name!r} has no DOF {name!r}; DOFs look like 'pelvis:tx' or "
                f"'l_shank:rx' (see Character.dof_names)") from None

    def body_index(self, name: str) -> int:
        try:
            return self.body_names.index(name)
        except ValueError:
            raise CharacterError(
                f"character {self.name!r} has no body {name!r}; bodies: {', '.join(self.body_names)}"
            ) from None

    def body(self, name: str) -> Body:
        return self.bodies[self.body_index(name)]

    def children(self, name: str) -> list[Body]:
        return [b for b in self.bodies if b.parent == name]

    def count_dofs(self) -> dict[str, int]:
        """DOFs by kind: translations, quaternion joints (count), quaternion numbers, Euler angles."""
        types = [b.joint.type for b in self.bodies]
        nquat = sum(t in ("free", "ball") for t in types)
        return {
            "translations": 3 * types.count("free"),
            "quaternion_joints": nquat,
            "quaternion_numbers": 4 * nquat,
            "euler_angles": sum(len(b.joint.axes) for b in self.bodies if b.joint.type == "euler"),
            "total": self.n_dofs,
        }

    # ----- poses and bounds ---------------------------------------------------------------
    @cached_property
    def _default_q(self) -> np.ndarray:
        q = np.zeros(self.n_dofs)
        for b, s in zip(self.bodies, self.q_start[:-1]):
            if b.joint.type == "free":
                q[s:s + 3] = b.offset
                q[s + 3] = 1.0
            elif b.joint.type == "ball":
                q[s] = 1.0
        return q

    def default_q(self) -> np.ndarray:
        """The zero pose, standing on y = 0 for the presets: (n,) float64."""
        return self._default_q.copy()

    def dof_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-DOF lower/upper bounds: Euler joint limits, [-1, 1] for quaternion entries."""
        lo = np.full(self.n_dofs, -np.inf)
        hi = np.full(self.n_dofs, np.inf)
        for b, s in zip(self.bodies, self.q_start[:-1]):
            j = b.joint
            if j.type == "free":
                lo[s + 3:s + 7], hi[s + 3:s + 7] = -1.0, 1.0
            elif j.type == "ball":
                lo[s:s + 4], hi[s:s + 4] = -1.0, 1.0
            elif j.type == "euler":
                lo[s:s + len(j.axes)] = j.lower
                hi[s:s + len(j.axes)] = j.upper
        return lo, hi

    def ball_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The limited ball joints (``max_angle`` below a half turn): the q column of each one's
        quaternion w (J,) and its ``max_angle`` (J,); the rotation angle is ``2 acos |w|``."""
        limited = [(s, b.joint.max_angle) for b, s in zip(self.bodies, self.q_start[:-1])
                   if b.joint.type == "ball" and b.joint.max_angle < np.pi]
        return (np.array([c for c, _ in limited], dtype=np.int64),
                np.array([a for _, a in limited], dtype=np.float64))

    # ----- mass ------------------------------------------------------------------------------
    @cached_property
    def masses(self) -> np.ndarray:
        return np.array([b.mass for b in self.bodies])

    @property
    def total_mass(self) -> float:
        return float(self.masses.sum())

    @cached_property
    def coms(self) -> np.ndarray:
        return np.array([b.com for b in self.bodies], dtype=np.float64)

    @cached_property
    def inertias(self) -> np.ndarray:
        return np.array([b.inertia for b in self.bodies], dtype=np.float64)

    @cached_property
    def offsets(self) -> np.ndarray:
        return np.array([b.offset for b in self.bodies], dtype=np.float64)

    def bodies_of(self, *segments: str, side: str | None = None) -> list[str]:
        """Names of the bodies representing the given de Leva segments (e.g. 'foot', 'hand')."""
        return [b.name for b in self.bodies
                if b.segment in segments and (side is None or b.side == side)]

    def site(self, name: str) -> tuple[str, np.ndarray]:
        """(body name, body-frame point) of a named site such as 'l_toe_tip'."""
        for b in self.bodies:
            for n, p in b.sites:
                if n == name:
                    return b.name, np.asarray(p, dtype=np.float64)
        raise CharacterError(f"character {self.name!r} has no site {name!r}")

    def summary(self) -> dict:
        """Plain-data summary used by ``sketchmotion info``."""
        return {
            "name": self.name,
            "bodies": len(self.bodies),
            "dofs": self.n_dofs,
            "dof_kinds": self.count_dofs(),
            "total_mass_kg": round(self.total_mass, 6),
            "zero_pose_height_m": round(standing_height(self), 6),
            "body_names": list(self.body_names),
        }


def standing_height(character: Character) -> float:
    """Vertical extent (m) of the character's geometry and sites in the zero pose, where every
    joint frame is aligned with the world's (so each body sits at its chain of offsets)."""
    origin = np.zeros((character.n_bodies, 3))
    for i, (b, parent) in enumerate(zip(character.bodies, character.parents)):      # parents come first
        if parent >= 0:
            origin[i] = origin[parent] + np.asarray(b.offset)
    ys = []
    for i, b in enumerate(character.bodies):
        pts = [np.asarray(pt) for _, pt in b.sites] + [np.zeros(3)]
        for s in b.shapes:
            if isinstance(s, Capsule):
                for e in (s.p0, s.p1):
                    pts += [np.asarray(e) + [0, s.radius, 0], np.asarray(e) - [0, s.radius, 0]]
            else:
                c, h = np.asarray(s.center), np.asarray(s.half)
                pts += [c + [0, h[1], 0], c - [0, h[1], 0]]
        ys += [(origin[i] + pt)[1] for pt in pts]
    return float(max(ys) - min(ys))
