"""Choose the OpenGL platform for offscreen rendering before PyOpenGL is imported.

EGL (Mesa's llvmpipe on a machine without a GPU) is the default; OSMesa is the fallback when no
EGL library is found. An explicit ``PYOPENGL_PLATFORM`` always wins.
"""
from __future__ import annotations

import ctypes.util
import os
import sys

import numpy as np

from ..errors import RenderError


def ensure_platform() -> str:
    if not hasattr(np, "infty"):
        np.infty = np.inf   # pyrender 0.1.45 still uses np.infty, removed in numpy 2
    plat = os.environ.get("PYOPENGL_PLATFORM")
    if plat:
        return plat
    if "OpenGL" in sys.modules:   # already imported by someone else: keep their choice
        return "preset"
    if ctypes.util.find_library("EGL"):
        plat = "egl"
    elif ctypes.util.find_library("OSMesa"):
        plat = "osmesa"
    else:
        raise RenderError(
            "no offscreen OpenGL found: install Mesa's EGL (Debian: apt-get install libegl1 "
            "libegl-mesa0 libgl1-mesa-dri) or OSMesa (apt-get install libosmesa6, then "
            "pip install 'PyOpenGL>=3.1.5') and set PYOPENGL_PLATFORM=osmesa")
    os.environ["PYOPENGL_PLATFORM"] = plat
    return plat


def import_pyrender():
    ensure_platform()
    try:
        import pyrender
    except Exception as e:  # pragma: no cover - depends on the machine
        raise RenderError(f"cannot import pyrender with PYOPENGL_PLATFORM="
                          f"{os.environ.get('PYOPENGL_PLATFORM')}: {e}") from e
    return pyrender
