"""The URDF's loop-closure elements (URDF+ style ``<constraint>``), read by p3dof itself.

Stock parsers (urdfdom inside Pinocchio, yourdfpy, MuJoCo) ignore robot-level ``<constraint>``
elements silently; each engine turns the :class:`LoopConstraint` list parsed here into its own
constraint objects (Pinocchio point anchors, MuJoCo connect equalities).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from p3dof.exceptions import DescriptionError

__all__ = ["SUPPORTED_CONSTRAINT_TYPES", "LoopConstraint", "parse_constraints", "read_urdf_text"]

SUPPORTED_CONSTRAINT_TYPES = ("position",)


@dataclass(frozen=True)
class LoopConstraint:
    """One loop-closure point constraint read from a URDF ``<constraint>`` element.

    Attributes:
        name: Constraint name (e.g. ``"loop2"``).
        type: Constraint type; only ``"position"`` (a 3-D point coincidence) is supported.
        predecessor: Link on the tree side (e.g. ``"rod2_tip"``).
        successor: Link on the other side (e.g. ``"plate_c2"``).
        predecessor_xyz: Point offset in the predecessor link frame [m].
        successor_xyz: Point offset in the successor link frame [m].
    """

    name: str
    type: str
    predecessor: str
    successor: str
    predecessor_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    successor_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)


def read_urdf_text(text_or_path: str | Path) -> str:
    """URDF text from a string that is already XML, or from a file path.

    Raises:
        DescriptionError: The path does not exist or cannot be read.
    """
    if isinstance(text_or_path, str) and text_or_path.lstrip().startswith("<"):
        return text_or_path
    path = Path(text_or_path)
    try:
        return path.read_text()
    except OSError as e:
        raise DescriptionError(f"cannot read URDF {path}: {e.strerror or e}") from None


def _xyz(el: ET.Element, name: str, side: str) -> tuple[float, float, float]:
    o = el.find("origin")
    if o is None:
        return (0.0, 0.0, 0.0)
    msg = f"constraint {name!r} {side}: origin xyz must be three finite numbers [m], got {o.get('xyz')!r}"
    try:
        v = tuple(float(x) for x in o.get("xyz", "0 0 0").split())
    except ValueError:
        raise DescriptionError(msg, name) from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise DescriptionError(msg, name)
    return (v[0], v[1], v[2])


def parse_constraints(urdf_text: str) -> list[LoopConstraint]:
    """Read the robot-level ``<constraint>`` elements of a URDF.

    Raises:
        DescriptionError: Malformed XML, an unsupported type, a missing predecessor/successor, or a
            link that is not in the URDF (the message lists the links that exist).
    """
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as e:
        raise DescriptionError(f"URDF is not well-formed XML: {e}") from None
    links = [str(el.get("name")) for el in root.findall("link")]
    out: list[LoopConstraint] = []
    for el in root.findall("constraint"):
        name = el.get("name") or f"constraint{len(out)}"
        ctype = el.get("type", "position")
        if ctype not in SUPPORTED_CONSTRAINT_TYPES:
            raise DescriptionError(
                f"constraint {name!r}: unsupported type {ctype!r}; supported: {', '.join(SUPPORTED_CONSTRAINT_TYPES)}",
                name,
            )
        sides: dict[str, tuple[str, tuple[float, float, float]]] = {}
        for side in ("predecessor", "successor"):
            s = el.find(side)
            link = s.get("link") if s is not None else None
            if s is None or not link:
                raise DescriptionError(f"constraint {name!r}: missing <{side} link=...>", name)
            if link not in links:
                raise DescriptionError(
                    f"constraint {name!r}: {side} link {link!r} is not in the URDF; links: {', '.join(links)}", name
                )
            sides[side] = (link, _xyz(s, name, side))
        out.append(
            LoopConstraint(
                name,
                ctype,
                sides["predecessor"][0],
                sides["successor"][0],
                sides["predecessor"][1],
                sides["successor"][1],
            )
        )
    return out
