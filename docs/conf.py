"""Sphinx configuration of the fourrrr documentation.

Build (from the repository root, after ``pip install -r docs/requirements.txt``):

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The pages are Markdown (MyST). ``-W`` turns every warning into an error: the pages must build clean.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# The library and the Gymnasium env, importable for autodoc without installing the project.
for folder in ("src", "envs"):
    sys.path.insert(0, str(ROOT / folder))

project = "fourrrr"
author = "the fourrrr contributors"
copyright = "the fourrrr contributors"  # noqa: A001 (Sphinx's name)
release = "0.1.0"  # keep equal to pyproject.toml's version

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "requirements.txt"]

myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# furo where it is installed, else the theme that ships with Sphinx.
html_theme = "furo" if importlib.util.find_spec("furo") is not None else "alabaster"
html_title = "fourrrr"


def _plain_text_docstrings(app, what, name, obj, options, lines):
    """The code's docstrings are plain text, not reStructuredText: |x| is an absolute value and
    a lone * a product, not a substitution or emphasis."""
    import re

    for i, line in enumerate(lines):
        line = line.replace("|", r"\|")
        lines[i] = re.sub(r"(?<![\w*`\\])\*(?![\w*`])", r"\*", line)


def setup(app):
    app.connect("autodoc-process-docstring", _plain_text_docstrings)
