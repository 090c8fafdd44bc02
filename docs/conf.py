"""Sphinx configuration: the API reference from the docstrings, beside the Markdown pages.

Build (CI does, with warnings as errors): ``python -m sphinx -W --keep-going -b html docs
docs/_build/html``. Sphinx autodoc rather than mkdocstrings: hypergeo's docstrings are reST
(``:func:`` / ``:class:`` cross-references, ``.. math::`` blocks, Google ``Args:`` sections
read by napoleon), which autodoc renders as written; the Markdown pages come in through
myst-parser. Math renders with MathJax in the browser, so the build needs no LaTeX.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # document this checkout, not an installed copy

import hypergeo  # noqa: E402

project = "hypergeo"
author = "The hypergeo developers"
copyright = "2026, The hypergeo developers"
release = hypergeo.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "myst_parser",
]

root_doc = "contents"
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]

# autodoc: signatures with type hints, members in source order, no private names
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": True, "show-inheritance": True}
autoclass_content = "class"

# napoleon: Google sections; "Shapes" is a section of hypergeo's layer docstrings
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_custom_sections = [("Shapes", "notes_style")]

# MyST: heading anchors so that links such as numerics.md#section resolve
myst_heading_anchors = 3
# numerics.md uses H4 under H2 for its per-function paragraphs (a style of the page, not an
# error): the only warning class silenced; every other warning fails the build.
suppress_warnings = ["myst.header"]

html_theme = "alabaster"
html_title = f"hypergeo {release}"
