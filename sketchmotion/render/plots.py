"""Matplotlib plots of COM and linear/angular momentum over time, with stages shaded."""
from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

STAGE_COLORS = {"flight": "#fde0c5", "ground": "#d5e8d4", "hands": "#dae8fc", "bar": "#e1d5e7"}


def plot_physics(physics: dict, fps: float, path: str | os.PathLike, title: str = "",
                 stages: Sequence[tuple[str, int, int]] = (), not_free: Sequence[tuple[int, int]] = ()) -> Path:
    """:func:`physics_figure` written to ``path`` (PNG, or the format its suffix names)."""
    return save_figure(physics_figure(physics, fps, title, stages, not_free), path)


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Writes a matplotlib Figure (PNG, or the format the suffix names) atomically: to a
    ``.partial`` file first, renamed when complete."""
    path = Path(path)
    tmp = path.with_name(path.stem + ".partial" + path.suffix)
    fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    os.replace(tmp, path)
    return path


def physics_figure(physics: dict, fps: float, title: str = "", stages: Sequence[tuple[str, int, int]] = (),
                   not_free: Sequence[tuple[int, int]] = ()) -> Figure:
    """Three panels (COM, linear momentum, angular momentum about the COM) against time.

    physics: the dict of :meth:`Motion.physics` (arrays (T, 3)); stages: (kind, first, last)
    frame ranges drawn as shaded bands (flight, ground, ...); not_free: (first, last) of flights
    whose COM does not fall at g (:func:`sketchmotion.detect.fall.not_falling_freely`), hatched
    in red. Made without pyplot, so importing this module leaves a notebook's backend alone (a
    notebook displays the returned Figure)."""
    T = len(physics["com"])
    t = np.arange(T) / fps
    fig = Figure(figsize=(9, 8))
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    panels = [("com", "COM (m)"), ("linear_momentum", "linear momentum (kg m/s)"),
              ("angular_momentum", "angular momentum about COM (kg m²/s)")]
    for ax, (key, label) in zip(axes, panels):
        for kind, a, b in stages:
            ax.axvspan(a / fps, b / fps, color=STAGE_COLORS.get(kind, "#eeeeee"), lw=0,
                       label=kind if ax is axes[0] else None)
        for i, (a, b) in enumerate(not_free):
            ax.axvspan(a / fps, b / fps, facecolor="none", edgecolor="tab:red", hatch="//", lw=0,
                       label="flight, not falling at g" if ax is axes[0] and i == 0 else None)
        for k, (axis, col) in enumerate(zip("xyz", ("tab:red", "tab:green", "tab:blue"))):
            ax.plot(t, physics[key][:, k], color=col, lw=1.4, label=axis)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    axes[0].legend(uniq.values(), uniq.keys(), loc="upper right", ncol=4, fontsize=8)
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
