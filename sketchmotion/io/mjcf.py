"""MJCF export of a character, and the mapping of poses/velocities to MuJoCo's qpos/qvel.

The MJCF bodies carry the character's body names, with ``pos`` = the body offset and joints at
the body origin, i.e. the same local frames as the joints that :func:`~sketchmotion.io.bvh.write_bvh`
emits. Masses, COMs and inertias are written explicitly (``inertiafromgeom="false"``), gravity is
``(0, -9.81, 0)`` (Y up) and the floor is the plane y = 0. Geoms collide with the floor only.
"""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from ..character.model import Box, Capsule, Character

_AXIS = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}


def _v(a) -> str:
    return " ".join(f"{float(x):.12g}" for x in a)


def joint_names(ch: Character) -> list[list[str]]:
    """MuJoCo joint names per body: the body name for free/ball joints, 'body:rx' for hinges."""
    out = []
    for b in ch.bodies:
        j = b.joint
        out.append([b.name] if j.type in ("free", "ball") else
                   [f"{b.name}:r{a}" for a in j.axes] if j.type == "euler" else [])
    return out


def character_to_mjcf(ch: Character, floor: bool = True) -> str:
    names = joint_names(ch)
    lines = [f'<mujoco model={quoteattr(ch.name)}>',
             '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
             '  <option gravity="0 -9.81 0" timestep="0.002"/>',
             '  <default><geom contype="1" conaffinity="0" rgba="0.7 0.7 0.8 1"/></default>',
             '  <worldbody>']
    if floor:
        lines.append('    <geom name="floor" type="plane" size="20 20 0.1" zaxis="0 1 0" '
                     'contype="0" conaffinity="1" rgba="0.8 0.8 0.8 1"/>')

    def emit(i, depth):
        b = ch.bodies[i]
        ind = "  " * (depth + 2)
        pos = (0, 0, 0) if b.joint.type == "free" else b.offset
        lines.append(f'{ind}<body name={quoteattr(b.name)} pos="{_v(pos)}">')
        j = b.joint
        if j.type == "free":
            lines.append(f'{ind}  <freejoint name={quoteattr(names[i][0])}/>')
        elif j.type == "ball":
            rng = f' range="0 {j.max_angle:.12g}"' if j.max_angle < np.pi else ""
            lines.append(f'{ind}  <joint name={quoteattr(names[i][0])} type="ball"{rng}/>')
        elif j.type == "euler":
            for n, a, lo, hi in zip(names[i], j.axes, j.lower, j.upper):
                lines.append(f'{ind}  <joint name={quoteattr(n)} type="hinge" axis="{_AXIS[a]}" '
                             f'range="{lo:.12g} {hi:.12g}"/>')
        if b.mass > 0:
            I = np.asarray(b.inertia)
            lines.append(f'{ind}  <inertial pos="{_v(b.com)}" mass="{b.mass:.12g}" fullinertia='
                         f'"{_v([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>')
        else:  # massless helper body (BVH end effectors, zero-length bones)
            lines.append(f'{ind}  <inertial pos="0 0 0" mass="0" diaginertia="0 0 0"/>')
        for s in b.shapes:
            if isinstance(s, Capsule):
                if np.allclose(s.p0, s.p1):
                    lines.append(f'{ind}  <geom type="sphere" pos="{_v(s.p0)}" size="{s.radius:.12g}"/>')
                else:
                    lines.append(f'{ind}  <geom type="capsule" fromto="{_v(s.p0)} {_v(s.p1)}" '
                                 f'size="{s.radius:.12g}"/>')
            elif isinstance(s, Box):
                lines.append(f'{ind}  <geom type="box" pos="{_v(s.center)}" size="{_v(s.half)}"/>')
        for n, p in b.sites:
            lines.append(f'{ind}  <site name={quoteattr(n)} pos="{_v(p)}" size="0.01"/>')
        for k, c in enumerate(ch.bodies):
            if c.parent == b.name:
                emit(k, depth + 1)
        lines.append(f"{ind}</body>")

    emit(0, 0)
    lines += ["  </worldbody>", "</mujoco>", ""]
    return "\n".join(lines)


def _quat_mul(a, b):
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1)


def to_mujoco(ch: Character, model, q: np.ndarray, qdot: np.ndarray | None = None):
    """MuJoCo (qpos, qvel) for a pose q (n,) and joint velocities qdot (n,) of ``ch`` on a model
    compiled from ``character_to_mjcf(ch)``. Quaternion rates become local angular velocities."""
    import mujoco

    qpos = np.array(model.qpos0, dtype=np.float64)
    qvel = np.zeros(model.nv)
    for b, names, s in zip(ch.bodies, joint_names(ch), ch.q_start[:-1]):
        for k, n in enumerate(names):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)
            pa, va = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
            if b.joint.type == "euler":
                qpos[pa] = q[s + k]
                if qdot is not None:
                    qvel[va] = qdot[s + k]
                continue
            qs = s + (3 if b.joint.type == "free" else 0)
            u = q[qs:qs + 4] / np.linalg.norm(q[qs:qs + 4])
            if b.joint.type == "free":
                qpos[pa:pa + 3] = q[s:s + 3]
                qpos[pa + 3:pa + 7] = u
            else:
                qpos[pa:pa + 4] = u
            if qdot is not None:
                n_ = np.linalg.norm(q[qs:qs + 4])
                du = qdot[qs:qs + 4] / n_
                du = du - u * (u @ du)
                w_local = 2 * _quat_mul(u * [1, -1, -1, -1], du)[1:]
                if b.joint.type == "free":
                    qvel[va:va + 3] = qdot[s:s + 3]
                    qvel[va + 3:va + 6] = w_local
                else:
                    qvel[va:va + 3] = w_local
    return qpos, qvel


def from_mujoco(ch: Character, model, qpos: np.ndarray) -> np.ndarray:
    """Our pose q (n,) from a MuJoCo qpos."""
    import mujoco

    q = ch.default_q()
    for b, names, s in zip(ch.bodies, joint_names(ch), ch.q_start[:-1]):
        for k, n in enumerate(names):
            pa = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)]
            if b.joint.type == "euler":
                q[s + k] = qpos[pa]
            elif b.joint.type == "free":
                q[s:s + 7] = qpos[pa:pa + 7]
            else:
                q[s:s + 4] = qpos[pa:pa + 4]
    return q
