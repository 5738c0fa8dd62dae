"""Sphinx configuration of the graspsim documentation (MyST Markdown, Diátaxis layout)."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

# This checkout's graspsim, imported without a display.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("MUJOCO_GL", "disable")

from graspsim import __version__

project = "graspsim"
author = "graspsim developers"
copyright = "graspsim developers"
version = release = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.doctest",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinxarg.ext",
]

source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "results/generated/*.md", "results/*/command.txt"]
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = True
# Docstrings are written for readers of the source: cross-references that do not resolve
# (a type named in prose) are not errors of the site.
nitpicky = False
# Napoleon reads an attribute docstring "m: lumped mass" as the type "m", an ambiguous reference.
suppress_warnings = ["myst.xref_missing", "ref.python"]

# The doctest builder runs the ```{doctest}``` blocks of the pages (real runs of the library);
# the >>> examples inside module docstrings that autodoc pulls in are not run here.
doctest_test_doctest_blocks = ""
doctest_global_setup = """
import os
os.environ.setdefault("MUJOCO_GL", "disable")
"""

html_theme = "alabaster"
html_title = f"graspsim {__version__}"
html_static_path: list[str] = []


# ---------------------------------------------------------------------------------------------
# Docstrings are plain text for readers of the source as much as reST: |x1| there is an absolute
# value, not a substitution. Escape such bars outside literal blocks before reST sees them.
_BARS = re.compile(r"(?<![\\`|])\|(?=\S)([^|\n`]*?\S)\|(?![|_])")


def _escape_bars(app, what, name, obj, options, lines):
    literal_indent = None
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if literal_indent is not None:
            if stripped and indent <= literal_indent:
                literal_indent = None
            else:
                continue
        if stripped.startswith(("| ", "+-", "+=")) or stripped == "|":  # a grid table or a line block
            pass
        else:
            lines[i] = _BARS.sub(r"\\|\1\\|", line)
        if line.rstrip().endswith("::"):
            literal_indent = indent


def setup(app):
    app.connect("autodoc-process-docstring", _escape_bars)
