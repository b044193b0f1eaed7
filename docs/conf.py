"""Sphinx configuration of the sb3-crossq-loco documentation (``sphinx-build -W -b html docs docs/_build/html``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the checkout's package, as the pages describe it
os.environ.setdefault("OMP_NUM_THREADS", "1")

project = "sb3-crossq-loco"
author = "the sb3-crossq-loco developers"
copyright = "2026, " + author  # noqa: A001 (Sphinx's name)
release = "0.1.0"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.viewcode",
    "sphinx_autodoc_typehints",
    "sphinxarg.ext",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3
# fragments (``_*.md``) are included into the environment pages, never pages themselves
exclude_patterns = ["_build", "**/_*.md"]

autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
typehints_document_rtype = True
always_document_param_types = False
# the optional extras are not needed to build the pages
autodoc_mock_imports = ["rclpy", "onnxruntime", "onnx", "honeybadger_msgs"]
nitpicky = False

html_theme = "furo"
html_title = "sb3-crossq-loco"
html_static_path: list[str] = []
# names imported only under TYPE_CHECKING (VecEnv, BaseCallback) cannot be resolved at build time
suppress_warnings = ["sphinx_autodoc_typehints.forward_reference"]
