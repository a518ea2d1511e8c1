"""One registry pattern for every plug-in family: name -> class, with declared dependencies.

Solvers (``solvers``), telemetry sources (URL schemes, ``p3dof.telemetry``), sinks (``p3dof.runtime.sinks``)
and kinematic engines (``p3dof.engines``) are all listed the same way: an entry names the class by
its import path and the third-party modules it needs. Nothing is imported until it is asked for, so
``available()`` is cheap and a missing optional dependency only removes the entries that need it
(as qpsolvers' ``available_solvers``); asking for such an entry raises with the install hint.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from p3dof.exceptions import P3dofError

__all__ = ["Entry", "Registry", "UnavailableError", "UnknownNameError"]

T = TypeVar("T")


class UnknownNameError(P3dofError, ValueError):
    """No entry of that name; ``available`` lists the ones that exist."""

    def __init__(self, kind: str, name: str, available: list[str]) -> None:
        self.kind = kind
        self.name = name
        self.available = list(available)
        super().__init__(f"unknown {kind} {name!r}; available: {', '.join(self.available) or 'none'}")


class UnavailableError(P3dofError, ImportError):
    """The entry exists but a dependency it declares is not installed."""

    def __init__(self, kind: str, name: str, missing: list[str]) -> None:
        self.kind = kind
        self.name = name
        self.missing = list(missing)
        super().__init__(
            f"{kind} {name!r} needs {', '.join(missing)}, which cannot be imported here "
            f"(pip install {' '.join(missing)})"
        )


@dataclass(frozen=True)
class Entry:
    """One registered plug-in.

    Attributes:
        name: The name users type (``"pinocchio-qp"``, ``"forza"``).
        target: ``"module:Attribute"`` import path of the class (or factory).
        requires: Top-level modules that must import for the entry to work.
        help: One line for ``--help`` listings.
    """

    name: str
    target: str
    requires: tuple[str, ...] = ()
    help: str = ""
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def missing(self) -> list[str]:
        """Declared dependencies that are not importable."""
        return [m for m in self.requires if importlib.util.find_spec(m) is None]

    def load(self) -> Any:
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)


class Registry(Generic[T]):
    """Name -> :class:`Entry` for one kind of plug-in (``kind`` appears in error messages)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Entry] = {}

    def add(self, name: str, target: str, requires: tuple[str, ...] = (), help: str = "", **meta: Any) -> Entry:
        """Register ``target`` (``"module:Class"``) under ``name``; a repeated name replaces the entry."""
        e = Entry(name, target, tuple(requires), help, dict(meta))
        self._entries[name] = e
        return e

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[Entry]:
        return iter(self._entries.values())

    def names(self) -> list[str]:
        """Every registered name, installed or not (sorted)."""
        return sorted(self._entries)

    def available(self) -> list[str]:
        """Names whose declared dependencies all import (sorted)."""
        return sorted(n for n, e in self._entries.items() if not e.missing())

    def entry(self, name: str) -> Entry:
        """The entry of ``name``.

        Raises:
            UnknownNameError: No such name (the message lists the available ones).
        """
        try:
            return self._entries[name]
        except KeyError:
            raise UnknownNameError(self.kind, name, self.available()) from None

    def get(self, name: str) -> T:
        """The class registered as ``name``, imported now.

        Raises:
            UnknownNameError: No such name.
            UnavailableError: A declared dependency is missing.
        """
        e = self.entry(name)
        missing = e.missing()
        if missing:
            raise UnavailableError(self.kind, name, missing)
        cls: T = e.load()
        return cls

    def describe(self) -> str:
        """``name  help`` lines of the available entries, for ``--help`` texts."""
        return "\n".join(f"  {e.name:<16} {e.help}" for e in self._entries.values() if not e.missing())
