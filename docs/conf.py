"""Sphinx configuration: API reference from the docstrings (autodoc + napoleon, Google style)
plus the Markdown pages in this folder (MyST). Built by ``make docs`` with warnings as errors."""

from __future__ import annotations

import p3dof

project = "p3dof"
author = "p3dof developers"
copyright = "2026, p3dof developers"
release = p3dof.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "notebooks"]
myst_heading_anchors = 3
# links to repository files outside docs/; ambiguous short names in type hints ("type" is also an
# attribute of two dataclasses)
suppress_warnings = ["myst.xref_missing", "ref.python"]

autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True
nitpicky = False

html_theme = "alabaster"
html_title = f"p3dof {release}"
