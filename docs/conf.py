"""Sphinx configuration of the sketchmotion documentation (``make docs``; the tests build it with
warnings as errors)."""
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

project = "sketchmotion"
author = "the sketchmotion authors"
copyright = "2026, the sketchmotion authors"
extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax"]
napoleon_use_ivar = True            # a dataclass's Attributes as fields of its entry (autodoc lists the members)
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
nb_execution_mode = "off"            # the tutorials' stored outputs; the tests execute them apart
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
html_theme = "furo"
html_title = "sketchmotion"
autodoc_member_order = "bysource"
autodoc_typehints = "none"           # the docstrings say shapes and units
autodoc_default_options = {"members": True, "undoc-members": False}
suppress_warnings = ["myst.header"]
