"""The ground station's imports between its packages, and whether they flow one way.

Every `import groundstation.X…` in `groundstation/`, at module level or inside a function,
is an arrow from the importing package to X (a top-level module is a package of its own).
Prints the arrows of each package and then every arrow against LAYERS (from a lower layer to
a higher one, or between two packages of one layer) and every circle; exit 1 if there is one.

    .venv/bin/python scripts/imports.py
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "groundstation"

# Lowest first; a package may import only from layers below its own.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("px4", "tomlfile", "atomicfile", "clock", "flagtypes", "compiled", "geo"),
    ("paramfile", "model"),
    ("planning", "flightlog"),
    ("control", "fleet"),
    ("mission", "mock"),
    ("operator", "sim", "simtime", "sitl", "report"),
    ("study", "fly"),
    ("tui", "response"),
    ("demo", "cli"),
    ("__main__",),
)


def package_of(module: str) -> str | None:
    """`groundstation.fly.side` → `fly`; None outside the ground station."""
    parts = module.split(".")
    if parts[0] != "groundstation" or len(parts) < 2:
        return None
    return parts[1]


def arrows() -> dict[str, set[str]]:
    """Each package's imports of other ground station packages."""
    graph: dict[str, set[str]] = defaultdict(set)
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        source = package_of(".".join(rel.parts))
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module]
            elif isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                continue
            for target in map(package_of, targets):
                if target is not None and target != source:
                    graph[source].add(target)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every circle of packages, once each (depth-first, from its smallest member)."""
    found: list[list[str]] = []

    def walk(start: str, node: str, path: list[str]) -> None:
        for nxt in sorted(graph.get(node, ())):
            if nxt == start:
                found.append([*path, start])
            elif nxt > start and nxt not in path:
                walk(start, nxt, [*path, nxt])

    for start in sorted(graph):
        walk(start, start, [start])
    return found


def against_layers(graph: dict[str, set[str]]) -> list[str]:
    """The arrows that do not point to a lower layer, and packages LAYERS does not place."""
    layer = {name: i for i, names in enumerate(LAYERS) for name in names}
    wrong = [f"{p}: not in LAYERS" for p in sorted(graph) if p not in layer]
    for source in sorted(graph):
        for target in sorted(graph[source]):
            if source in layer and layer.get(target, len(LAYERS)) >= layer[source]:
                wrong.append(f"{source} → {target}")
    return wrong


def main() -> int:
    graph = arrows()
    for source in sorted(graph):
        print(f"{source:10} → {', '.join(sorted(graph[source]))}")
    problems = [f"circle: {' → '.join(c)}" for c in circles(graph)]
    problems += [f"against the layers: {a}" for a in against_layers(graph)]
    for line in problems:
        print(line)
    if not problems:
        print("one way: " + " ← ".join("/".join(names) for names in LAYERS))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
