"""Sphinx configuration of the wair-gym manual (Sphinx, furo, MyST: what Gymnasium uses).

Build it with ``sphinx-build -W -b html docs DIR`` after ``pip install -e ".[docs]"``; it needs
no network. The pages of every environment id, every command, the layers and the results are
written from the code and from ``docs/results/data/`` when the build starts
(``_ext/wair_pages.py``, ``results/build.py``), into folders git ignores.
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path[:0] = [str(DOCS.parent), str(DOCS / "_ext")]

import wair_gym  # noqa: E402

project = "wair-gym"
author = "the wair-gym developers"
copyright = "the wair-gym developers"
release = wair_gym.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "wair_pages",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = [
    "_build",
    "_ext",
    "_generated",
    "results/history.md",  # the earlier figures' archive: linked by path, not part of the manual
    "results/data",
]

# Flags are written --x: no typographic dashes or quotes anywhere.
smartquotes = False

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

html_theme = "furo"
html_title = f"wair-gym {release}"
html_static_path: list[str] = []
html_show_sourcelink = False

autodoc_member_order = "bysource"
autodoc_typehints = "none"
autodoc_default_options = {"members": True, "undoc-members": False}
autodoc_mock_imports: list[str] = []
# Methods that only override Gymnasium's (reset, step, render) document themselves on the
# environment pages; Gymnasium's own docstrings are not repeated here.
autodoc_inherit_docstrings = False
