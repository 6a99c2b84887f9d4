"""Stick figures of poses with matplotlib (no OpenGL): the quick views of the widgets and the
tutorials. A pose is drawn as its bones (each body's joint to its children's joints and to its
end sites) projected on a vertical plane, left limbs blue and right limbs red, with the floor
and, optionally, mass points and their targets."""
from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from ..character.model import Capsule
from ..kinematics import forward_kinematics

AXES = {"x": 0, "z": 2}
TURN = np.radians(30.0)      # the view turned from the side so that both legs show
SIDE_COLORS = {"left": "tab:blue", "right": "tab:red", "centre": "0.25"}
POINT_COLORS = ("tab:green", "tab:orange", "tab:purple")     # lower body, upper body, arms
CONTACT_COLORS = {"positional": (0.1, 0.8, 0.2), "sliding": (0.95, 0.6, 0.1)}   # as the video's markers


def _side(name: str) -> str:
    n = name.lower()
    if n.startswith(("l_", "left")) or "_l_" in n:
        return "left"
    if n.startswith(("r_", "right")) or "_r_" in n:
        return "right"
    return "centre"


def _world(ch, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each body's world origin (T, B, 3) and rotation (T, B, 3, 3) for poses q (T, n) or (n,)."""
    q = np.array(np.atleast_2d(q), dtype=np.float64)      # a copy: torch wants writable memory
    with torch.no_grad():
        fk = forward_kinematics(ch, torch.from_numpy(q))
    return fk.p.numpy(), fk.R.numpy()


def bones(ch, q: np.ndarray, world=None) -> tuple[np.ndarray, list[str]]:
    """Segments (T, S, 2, 3) in world coordinates of the poses q (T, n), and each segment's side
    ('left', 'right', 'centre'); ``world``: the poses' :func:`_world`, when already at hand."""
    P, R = world if world is not None else _world(ch, q)
    segs, sides = [], []
    for i, b in enumerate(ch.bodies):
        if b.parent is not None:
            segs.append(np.stack([P[:, ch.body_index(b.parent)], P[:, i]], axis=1))
            sides.append(_side(b.name))
        for _, site in b.sites:
            end = np.einsum("tij,j->ti", R[:, i], np.asarray(site, float)) + P[:, i]
            segs.append(np.stack([P[:, i], end], axis=1))
            sides.append(_side(b.name))
    return np.stack(segs, axis=1), sides


def heads(ch, q: np.ndarray, world=None) -> list[tuple[np.ndarray, float]]:
    """(world centre (3,), radius) of each head body of pose q (n,): its skull, the widest of
    its capsules (the neck is the narrow one); ``world`` as for :func:`bones`."""
    skulls = {i: max((s for s in b.shapes if isinstance(s, Capsule)), key=lambda s: s.radius)
              for i, b in enumerate(ch.bodies) if b.segment == "head" and any(isinstance(s, Capsule) for s in b.shapes)}
    if not skulls:
        return []
    P, R = world if world is not None else _world(ch, q)
    return [(R[0, i] @ (0.5 * (np.asarray(s.p0) + np.asarray(s.p1))) + P[0, i], s.radius) for i, s in skulls.items()]


def travel_axis(ch, q: np.ndarray) -> str:
    """'x' or 'z': the horizontal axis along which the poses' root moves more (a side view of
    a jump), 'z' when they stand still."""
    q = np.atleast_2d(q)
    span = np.ptp(q[:, [0, 2]], axis=0) if ch.bodies[0].joint.type == "free" else np.zeros(2)
    return "x" if span[0] > span[1] else "z"


@dataclass
class Panel:
    """One pose to draw: character, pose q (n,), a title, and optional world points (k, 3):
    ``points`` drawn as filled dots (mass points), ``targets`` as crosses (their targets)."""
    character: object
    q: np.ndarray
    title: str = ""
    points: np.ndarray | None = None
    targets: np.ndarray | None = None
    limits: tuple | None = None          # (h0, h1, y0, y1) metres; default: around the pose
    contacts: tuple = ()                 # detected contacts active here (Contact objects): squares


def horizontal(points: np.ndarray, axis: str) -> np.ndarray:
    """The horizontal picture coordinate of world points (..., 3): along ``axis`` ('x' or 'z'),
    seen from the side turned by :data:`TURN` (the other horizontal axis foreshortened)."""
    a, b = AXES[axis], 2 - AXES[axis]
    return np.cos(TURN) * points[..., a] + np.sin(TURN) * points[..., b]


def limits_of(ch, q: np.ndarray, axis: str, margin: float = 0.15) -> tuple[float, float, float, float]:
    """(h0, h1, y0, y1): a view that holds every pose of q (T, n) along ``axis``, the floor in it."""
    s, _ = bones(ch, q)
    h, y = horizontal(s, axis), s[..., 1]
    return (float(h.min()) - margin, float(h.max()) + margin, min(0.0, float(y.min())) - 0.05,
            float(y.max()) + margin)


def shared_limits(pairs, axis: str) -> tuple[float, float, float, float]:
    """One view (:func:`limits_of`) that holds every pose of every (character, q (T, n)) pair."""
    boxes = np.array([limits_of(ch, q, axis) for ch, q in pairs])
    return (boxes[:, 0].min(), boxes[:, 1].max(), boxes[:, 2].min(), boxes[:, 3].max())


def draw(ax, panel: Panel, axis: str, legend: bool = True) -> None:
    """Draws ``panel`` on a matplotlib Axes, horizontal ``axis`` 'x' or 'z', y up: the bones,
    the head, mass points and targets, contacts, the floor and (``legend``) which colour is
    which side."""
    world = _world(panel.character, panel.q)
    s, sides = bones(panel.character, panel.q, world)
    lines = np.stack([horizontal(s[0], axis), s[0, ..., 1]], axis=-1)          # (S, 2, 2)
    ax.add_collection(LineCollection(lines, colors=[SIDE_COLORS[x] for x in sides], linewidths=2.2,
                                     capstyle="round"))
    for c, r in heads(panel.character, panel.q, world):
        ax.add_patch(Circle((float(horizontal(c, axis)), float(c[1])), r, fill=False, lw=2.2, color=SIDE_COLORS["centre"]))
    # mass points as rings, their targets as crosses drawn over them: a target under its point shows
    for pts, marker, z in ((panel.points, "o", 5), (panel.targets, "x", 6)):
        if pts is None:
            continue
        for i, p in enumerate(np.atleast_2d(pts)):
            ax.plot(horizontal(p, axis), p[1], marker, color=POINT_COLORS[i % 3], ms=10 if marker == "o" else 9,
                    mew=2.0, mfc="none", zorder=z)
    for c in panel.contacts:
        p = np.asarray(c.world_point)
        ax.plot(horizontal(p, axis), p[1], "s", color=CONTACT_COLORS[c.category], ms=6, zorder=4)
    lim = panel.limits or limits_of(panel.character, panel.q, axis)
    ax.axhline(0.0, color="0.55", lw=1)
    ax.set_xlim(lim[0], lim[1])
    ax.set_ylim(lim[2], lim[3])
    ax.set_aspect("equal")
    ax.set_xlabel(f"{axis} (m, seen {np.degrees(TURN):.0f} deg from the side)")
    ax.set_ylabel("y (m)")
    ax.set_title(panel.title, fontsize=10)
    ax.grid(alpha=0.25)
    if legend:
        ax.legend(handles=[Line2D([], [], color=SIDE_COLORS[k], lw=2.2, label=k) for k in ("left", "right")],
                  loc="upper right", fontsize=7, frameon=True, framealpha=0.8)


def stick_figure(panels: list[Panel], axis: str | None = None, width: float = 4.0, height: float = 3.6) -> Figure:
    """A matplotlib Figure with the panels side by side (``width`` x ``height`` inches each);
    ``axis`` defaults to the first panel's :func:`travel_axis`. Not drawn through pyplot, so it
    leaves the notebook's backend alone; a notebook displays the returned Figure."""
    if not panels:
        raise ValueError("stick_figure needs at least one panel")
    axis = axis or travel_axis(panels[0].character, panels[0].q)
    if axis not in AXES:
        raise ValueError(f"axis must be 'x' or 'z', got {axis!r}")
    fig = Figure(figsize=(width * len(panels), height))
    FigureCanvasAgg(fig)
    for k, p in enumerate(panels):
        draw(fig.add_subplot(1, len(panels), k + 1), p, axis)
    fig.tight_layout()
    return fig


def png(fig: Figure, dpi: int = 100) -> bytes:
    """The figure as PNG bytes (for an ipywidgets Image)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def key_frames(stages, com_height: np.ndarray, most: int = 10) -> list[int]:
    """The frames a strip of pictures should show, from the stages ((kind, first, last) ranges)
    and the COM height (T,): the deepest crouch (lowest COM) of a stage before a flight and its
    takeoff, the flight's peak (highest COM), the landing and the deepest point after it, after
    the first frame; at most ``most``, evenly picked."""
    y = np.asarray(com_height)
    out = [0]
    for i, (kind, a, b) in enumerate(stages):
        nxt = stages[i + 1][0] if i + 1 < len(stages) else None
        prv = stages[i - 1][0] if i > 0 else None
        if kind == "flight":
            out.append(a + int(np.argmax(y[a:b + 1])))
            continue
        if prv == "flight":
            out += [a, a + int(np.argmin(y[a:b + 1]))]
        if nxt == "flight":
            lo = (a + b) // 2 if prv == "flight" else a          # after the landing's absorption
            out += [lo + int(np.argmin(y[lo:b + 1])), b]
    out = sorted(set(out))
    if len(out) > most:
        out = [out[int(round(k))] for k in np.linspace(0, len(out) - 1, most)]
    return out


def strip_figure(rows: list[tuple[str, object, np.ndarray]], frames: list[int], axis: str | None = None,
                 size: float = 2.4) -> Figure:
    """A grid of stick figures: one row per (label, character, q (T, n)), one column per frame,
    every picture on one scale (sketch above, synthesized motion below, say)."""
    if not rows or not frames:
        raise ValueError("strip_figure needs at least one row and one frame")
    axis = axis or travel_axis(rows[0][1], rows[0][2])
    lim = shared_limits([(ch, q) for _, ch, q in rows], axis)
    aspect = (lim[3] - lim[2]) / (lim[1] - lim[0])
    fig = Figure(figsize=(size * len(frames), size * aspect * len(rows) + 0.4))
    FigureCanvasAgg(fig)
    for r, (label, ch, q) in enumerate(rows):
        for c, f in enumerate(frames):
            ax = fig.add_subplot(len(rows), len(frames), r * len(frames) + c + 1)
            draw(ax, Panel(ch, q[f], f"{label}, frame {f}", limits=lim), axis, legend=r == 0 and c == 0)
            if c:
                ax.set_ylabel("")
            ax.set_xlabel("")
    fig.tight_layout()
    return fig
