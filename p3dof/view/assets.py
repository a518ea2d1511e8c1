"""The files the view's pages are made of, all on this machine (nothing from a CDN): the page and
uPlot shipped in the package (``p3dof/view/static``), and meshcat's viewer script from the installed
``meshcat`` package. The live view serves them, the replay page and the explorer inline them."""

from __future__ import annotations

import importlib.util
from importlib import resources
from pathlib import Path

from p3dof.exceptions import P3dofError

__all__ = ["meshcat_js", "meshcat_js_text", "static_dir"]


def static_dir() -> Path:
    """The page's folder: ``index.html``, ``app.js``, ``app.css`` and ``vendor/`` (uPlot, its licence)."""
    return Path(str(resources.files("p3dof.view") / "static"))


def meshcat_js() -> Path:
    """meshcat's viewer script, shipped in the installed ``meshcat`` package (found without
    importing it: its import pulls in ZMQ and tornado).

    Raises:
        P3dofError: meshcat is not installed.
    """
    spec = importlib.util.find_spec("meshcat")
    if spec is None or spec.origin is None:
        raise P3dofError("the 3-D view needs the meshcat package: pip install meshcat")
    return Path(spec.origin).resolve().parent / "viewer" / "dist" / "main.min.js"


def meshcat_js_text() -> str:
    """The text of :func:`meshcat_js`.

    Raises:
        P3dofError: meshcat is not installed, or its viewer script is missing.
    """
    p = meshcat_js()
    try:
        return p.read_text(encoding="utf-8")
    except OSError:
        raise P3dofError(f"meshcat's viewer script is missing ({p}): reinstall meshcat") from None
