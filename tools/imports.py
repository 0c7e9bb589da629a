"""The project's imports, read from the source with `ast` (nothing is imported or run).

Every `import` and `from … import` statement anywhere in a module (inside functions too), relative
ones resolved against the module's package. `importlib.import_module("…")` strings are not imports
here (sim/cli.py and host/cli.py name the parts they gather that way: they are the CLI).

tests/test_architecture.py holds the seams with it; tools/import_drawing.py draws host/'s floors.
"""

from __future__ import annotations

import ast
from functools import lru_cache
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# host/'s parts, and the floors below them, each a node of the package-level graph. A module of
# host/ belongs to its package (host.nest.store → host.nest); the entry points that build the
# command line stand above every part and are nodes of their own: host/cli.py (`harvester`'s host
# commands) and each package's __main__.py (`python -m host.nest`).
HOST_PARTS = ("host.robot", "host.nest", "host.field", "host.calibration", "host.plan")
BELOW_HOST = ("sim", "harvester_common")
# The floors the README states, lowest first: each part imports only parts of lower floors.
HOST_FLOORS = (("harvester_common",), ("sim",), ("host.nest",), ("host.robot",), ("host.plan",),
               ("host.calibration",), ("host.field",), ("host.cli", "host.nest.__main__"))


def modules(*folders: str, root: Path = ROOT) -> list[Path]:
    return sorted(p for f in folders for p in (root / f).rglob("*.py") if "__pycache__" not in p.parts)


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(source: str, package: str) -> set[str]:
    """Every module name a module's source imports (`from a import b` gives a and a.b), relative
    ones resolved against `package`, the module's package."""
    tree = ast.parse(source)
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.add(name)
            out |= {f"{name}.{a.name}" for a in node.names}
    return out


@lru_cache(maxsize=None)
def imported(path: Path, root: Path = ROOT) -> set[str]:
    """Every module name the file imports (imports_of, its package found from its path)."""
    name = module_name(path, root)
    return imports_of(path.read_text(encoding="utf-8"), name if path.name == "__init__.py" else name.rpartition(".")[0])


def importers(target: str, paths: list[Path], root: Path = ROOT) -> list[str]:
    """The files (relative to root) that import target or a module inside it."""
    return [str(p.relative_to(root)) for p in paths
            if any(m == target or m.startswith(target + ".") for m in imported(p, root))]


def import_graph(*folders: str, root: Path = ROOT) -> dict[str, set[str]]:
    """module → the modules of the same folders it imports (`from a import b` names a.b only
    where a.b is a module), at any depth of the file."""
    paths = modules(*folders, root=root)
    names = {module_name(p, root) for p in paths}
    return {module_name(p, root): {m for m in imported(p, root) if m in names} for p in paths}


def reach(graph: dict[str, set[str]], start: str) -> set[str]:
    """Every node an import chain from start arrives at."""
    seen, todo = set(), [start]
    while todo:
        for m in graph.get(todo.pop(), ()):
            if m not in seen:
                seen.add(m)
                todo.append(m)
    return seen


def inside(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def host_part(module: str) -> str | None:
    """The node of the package-level graph a module belongs to (None: outside the drawing)."""
    if module == "host.cli" or module.endswith(".__main__"):
        return module
    for part in HOST_PARTS + BELOW_HOST:
        if inside(module, part):
            return part
    return None


def package_graph(graph: dict[str, set[str]], part=host_part) -> dict[str, dict[str, int]]:
    """part → {part it imports: how many module-to-module imports make that arrow}; every part of
    a module of the graph is a key, and no part imports itself."""
    out: dict[str, dict[str, int]] = {}
    for name, deps in graph.items():
        a = part(name)
        if a is None:
            continue
        arrows = out.setdefault(a, {})
        for m in deps:
            b = part(m)
            if b is not None and b != a:
                arrows[b] = arrows.get(b, 0) + 1
    return out


def host_graph(root: Path = ROOT) -> dict[str, dict[str, int]]:
    """The package-level graph of host/ and the floors below it."""
    return package_graph(import_graph("host", *BELOW_HOST, root=root))


def circles(graph: dict[str, dict[str, int]] | dict[str, set[str]]) -> list[list[str]]:
    """Each set of parts that import each other through some chain (a strongly connected
    component of more than one part), sorted; [] for a graph without a circle."""
    out = []
    for name in sorted(graph):
        ring = sorted({name} | {m for m in reach(graph, name) if name in reach(graph, m)}) if name in reach(graph, name) \
            else []
        if ring and ring not in out:
            out.append(ring)
    return out


def floors(graph: dict[str, dict[str, int]] | dict[str, set[str]]) -> list[list[str]]:
    """The parts in topological floors, lowest first: a part's floor is one above the highest of
    the parts it imports (floor 0: it imports none). CycleError on a circle."""
    order = list(TopologicalSorter({a: set(deps) for a, deps in graph.items()}).static_order())
    level: dict[str, int] = {}
    for name in order:  # what a part imports comes before it
        level[name] = 1 + max((level[m] for m in graph.get(name, ())), default=-1)
    return [sorted(n for n in level if level[n] == k) for k in range(max(level.values(), default=-1) + 1)]


def arrows_up(graph: dict[str, dict[str, int]] | dict[str, set[str]],
              stated: tuple[tuple[str, ...], ...] = HOST_FLOORS) -> list[str]:
    """'a → b' for each arrow that does not run down the stated floors (b on a's floor or above it,
    or a part the floors do not name)."""
    floor = {name: k for k, names in enumerate(stated) for name in names}
    return [f"{a} → {b}" for a in sorted(graph) for b in sorted(graph[a])
            if a not in floor or b not in floor or floor[b] >= floor[a]]


__all__ = ["CycleError", "HOST_FLOORS", "HOST_PARTS", "ROOT", "arrows_up", "circles", "floors", "host_graph",
           "host_part", "import_graph", "imported", "importers", "imports_of", "inside", "module_name", "modules",
           "package_graph", "reach"]
