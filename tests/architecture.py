"""The import graph of p3dof and solvers, as the code has it: folders (layers), modules per folder,
arrows between folders, import cycles between modules, the largest modules.

Run it from the checkout (or on any other checkout with ``--root DIR``)::

    python tests/architecture.py                 # this tree
    git worktree add /tmp/old fa5bb82 && python tests/architecture.py --root /tmp/old

Every import counts, including the ones inside functions (a function-local import that runs back
up a layer is still a cycle; it is only hidden from the interpreter at import time).
``tests/test_structure.py`` asserts on the same graph: no cycle, arrows point down ``LAYERS``.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

LAYERS: dict[str, int] = {
    # lower number = lower layer: a module may import from its own folder and from lower layers only
    # (two folders on one layer do not import each other)
    "p3dof": 0,  # the modules directly in p3dof/: exceptions, registry, files, outputs, parallel, signals
    "model": 1,
    "engines": 2,
    "telemetry": 2,  # its samples are in the model's units (the one standard gravity)
    "calibration": 2,
    "solvers": 3,  # the top-level solvers package, and p3dof/solving.py that finds it
    "cad": 3,
    "sizing": 3,
    "cueing": 3,
    "runtime": 4,
    "driver": 5,
    "controllers": 5,
    "view": 6,
    "studies": 7,
    "cli": 8,
}
TOP_LEVEL_OF = {"solving": "solvers"}  # a module directly in p3dof/ that sits on another layer
MAX_LINES = 600


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def folder_of(module: str) -> str | None:
    """The layer folder of a dotted module name (``p3dof.model.kinematics`` -> ``model``)."""
    parts = module.split(".")
    if parts[0] == "solvers":
        return "solvers"
    if parts[0] != "p3dof":
        return None
    if len(parts) == 1:
        return "p3dof"
    if parts[1] in TOP_LEVEL_OF:
        return TOP_LEVEL_OF[parts[1]]
    return parts[1] if parts[1] in LAYERS else "p3dof"


def imports_of(path: Path, module: str, modules: set[str] | dict[str, Path]) -> set[str]:
    """What a file imports, as names that may be modules of the tree: ``from X import name`` is
    X.name when that is a module (then X's ``__init__`` is not counted), else X."""
    is_pkg = path.name == "__init__.py"
    package = module if is_pkg else module.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                out.add(f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod)
    return {m for m in out if m.split(".")[0] in ("p3dof", "solvers")}


def graph(root: Path = ROOT) -> tuple[dict[str, set[str]], dict[str, int]]:
    """Module -> the modules of the tree it imports; module -> its number of lines."""
    files = {module_name(p, root): p for d in ("p3dof", "solvers") for p in (root / d).rglob("*.py")}
    edges: dict[str, set[str]] = {}
    lines = {}
    for mod, path in files.items():
        lines[mod] = len(path.read_text().splitlines())
        targets = set()
        for imp in imports_of(path, mod, files):
            # the longest prefix that is a module of the tree (a name imported from a module is not one)
            parts = imp.split(".")
            while parts and ".".join(parts) not in files:
                parts.pop()
            if parts and ".".join(parts) != mod:
                targets.add(".".join(parts))
        edges[mod] = targets
    # importing a.b.c runs a/__init__ and a/b/__init__: those are arrows too, but they never make a
    # cycle on their own (a package's __init__ imported by its own submodule is how Python works), so
    # they are left out
    return edges, lines


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in edges:
                    continue
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def upward(edges: dict[str, set[str]]) -> list[str]:
    """Imports that run up the layers, sideways into another folder of the same layer, or into a
    folder that has no layer."""
    bad = []
    for mod, targets in sorted(edges.items()):
        own = folder_of(mod)
        if own is None or mod in ("p3dof", "p3dof.__main__"):
            continue  # the package's own __init__ re-exports the public API from every layer
        for t in sorted(targets):
            other = folder_of(t)
            if own not in LAYERS:
                bad.append(f"{mod}: its folder {own!r} has no layer in LAYERS")
            elif other is not None and other != own and (other not in LAYERS or LAYERS[other] >= LAYERS[own]):
                bad.append(f"{mod} ({own}, layer {LAYERS[own]}) imports {t} ({other}, layer {LAYERS.get(other)})")
    return bad


def report(root: Path) -> str:
    edges, lines = graph(root)
    by_folder: dict[str, list[str]] = defaultdict(list)
    for mod in edges:
        if mod == "p3dof.__main__":
            key = "cli"  # `python -m p3dof` is the command line
        elif mod == "p3dof":
            key = "api"  # p3dof/__init__.py: the public names, re-exported from every layer
        elif (
            mod.startswith("p3dof.") and len(mod.split(".")) == 2 and not (root / "p3dof" / mod.split(".")[1]).is_dir()
        ):
            key = TOP_LEVEL_OF.get(mod.split(".")[1], "p3dof")
        else:
            key = "solvers" if mod.startswith("solvers") else mod.split(".")[1]
        by_folder[key].append(mod)
    out = [f"tree: {root}", "", "modules per folder (p3dof = directly in p3dof/):"]
    for key in sorted(by_folder, key=lambda k: (-len(by_folder[k]), k)):
        total = sum(lines[m] for m in by_folder[key])
        out.append(f"  {key:12s} {len(by_folder[key]):3d} modules {total:6d} lines")
    top = [m for m in edges if m.count(".") == 1 and m.startswith("p3dof.") and m != "p3dof.__main__"]
    top = [m for m in top if not (root / "p3dof" / m.split(".")[1]).is_dir()]
    out.append(f"modules directly in p3dof/ (besides __init__, __main__): {len(top)}")
    arrows: dict[tuple[str, str], int] = defaultdict(int)
    key_of = {m: k for k, ms in by_folder.items() for m in ms}
    for mod, targets in edges.items():
        for t in targets:
            if key_of.get(t) and key_of[t] != key_of[mod]:
                arrows[(key_of[mod], key_of[t])] += 1
    out.append(f"\narrows between folders ({len(arrows)}; module imports in each):")
    for (a, b), n in sorted(arrows.items()):
        back = " <-> both ways" if (b, a) in arrows else ""
        out.append(f"  {a} -> {b}: {n}{back}")
    cyc = cycles(edges)
    out.append(f"\nimport cycles between modules: {len(cyc)}")
    out += [f"  {' <-> '.join(c)}" for c in cyc]
    big = sorted((m for m in lines if lines[m] > MAX_LINES), key=lambda m: -lines[m])
    out.append(f"\nmodules over {MAX_LINES} lines: {len(big)}")
    out += [f"  {m}: {lines[m]}" for m in big]
    return "\n".join(out)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=ROOT, help="checkout to read (default: this one)")
    args = ap.parse_args()
    if not (args.root / "p3dof").is_dir():
        sys.exit(f"{args.root}: no p3dof/ folder there")
    print(report(args.root))
