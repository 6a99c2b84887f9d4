"""Rendering: pyrender offscreen frames (EGL, OSMesa fallback), video/GIF/PNG, matplotlib plots."""
from .plots import plot_physics, save_figure
from .video import save_frames


def render_motion(*args, **kwargs):
    """See :func:`sketchmotion.render.scene.render_motion` (imported lazily: OpenGL set-up)."""
    from .scene import render_motion as _render
    return _render(*args, **kwargs)


__all__ = ["plot_physics", "render_motion", "save_figure", "save_frames"]
