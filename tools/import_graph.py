"""Print the import graph of the project's packages, check its layering, and draw it as a PNG.

    .venv/bin/python tools/import_graph.py                   # the package graph and any violations
    .venv/bin/python tools/import_graph.py --level 2         # sub-packages (pipeline.rigging, ...)
    .venv/bin/python tools/import_graph.py --png layout.png  # also draw both levels

Every ``import`` counts, including those inside functions (the library imports heavy modules
lazily). The allowed direction is ``api → worker → store``, ``api → store``, ``worker → pipeline``,
``api → pipeline``, ``store → pipeline`` (plain data only: the stage list, the input limits),
``migrations → store`` and ``tools →`` anything; the library, ``pipeline``, imports none of the
others. Exit status 1 when an import breaks that.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("api", "worker", "store", "pipeline", "migrations", "tools")
# What each package may import (besides itself and third-party code).
ALLOWED: dict[str, set[str]] = {
    "pipeline": set(),
    "store": {"pipeline"},
    "worker": {"store", "pipeline"},
    "api": {"worker", "store", "pipeline"},
    "migrations": {"store"},
    "tools": {"api", "worker", "store", "pipeline"},  # developer tools, outside the library
}
# Imports of `store` from `pipeline` are limited to these modules (data, no behaviour).
STORE_MAY_IMPORT = {"pipeline.stages", "pipeline.io.limits"}


@dataclass
class Graph:
    """Edges between nodes (dotted module prefixes), each with the importing modules."""

    nodes: set[str] = field(default_factory=set)
    edges: dict[tuple[str, str], set[str]] = field(default_factory=lambda: defaultdict(set))


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path, known: set[str]) -> set[str]:
    """The project modules ``path`` imports (relative imports resolved): ``from pkg import mod``
    names ``pkg.mod``, ``from pkg.mod import name`` names ``pkg.mod``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here = module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
            submodules = {f"{base}.{alias.name}" for alias in node.names} & known
            found.update(submodules if submodules else {base})
    return {name for name in found if name.split(".")[0] in PACKAGES}


def source_files() -> list[Path]:
    return sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py")
                  if "static" not in p.parts)


def known_modules() -> set[str]:
    return {module_name(p) for p in source_files()}


def node_of(module: str, level: int) -> str:
    return ".".join(module.split(".")[:level])


def build(level: int) -> Graph:
    graph = Graph()
    known = known_modules()
    for path in source_files():
        source = module_name(path)
        graph.nodes.add(node_of(source, level))
        for target in imported_modules(path, known):
            if target not in known:
                continue
            a, b = node_of(source, level), node_of(target, level)
            if a != b:
                graph.nodes.add(b)
                graph.edges[(a, b)].add(f"{source} → {target}")
    return graph


def violations() -> list[str]:
    """Imports against `ALLOWED`, one line each."""
    found = []
    known = known_modules()
    for path in source_files():
        source = module_name(path)
        top = source.split(".")[0]
        for target in sorted(imported_modules(path, known)):
            other = target.split(".")[0]
            if other == top:
                continue
            if other not in ALLOWED[top]:
                found.append(f"{source} imports {target} ({top} may not import {other})")
            elif top == "store" and other == "pipeline" and target not in STORE_MAY_IMPORT:
                found.append(f"{source} imports {target} (store takes only {sorted(STORE_MAY_IMPORT)})")
    return found


def print_graph(graph: Graph) -> None:
    width = max((len(a) for a, _ in graph.edges), default=0)
    for (a, b), why in sorted(graph.edges.items()):
        print(f"{a:<{width}} → {b}  ({len(why)} import{'s' if len(why) != 1 else ''})")


def layers(graph: Graph) -> dict[str, int]:
    """Longest path from a node to a sink (0: imports nothing inside the project); a cycle is
    cut where the walk finds it, so every node gets a layer."""
    out: dict[str, set[str]] = defaultdict(set)
    for a, b in graph.edges:
        out[a].add(b)
    depth: dict[str, int] = {}

    def visit(node: str, path: set[str]) -> int:
        if node in depth:
            return depth[node]
        path.add(node)
        below = [visit(b, path) for b in out[node] if b not in path]
        path.discard(node)
        depth[node] = 1 + max(below) if below else 0
        return depth[node]

    for node in sorted(graph.nodes):
        visit(node, set())
    return depth


def collapse(graph: Graph, keep: str) -> Graph:
    """The sub-graph of nodes under ``keep`` (e.g. "pipeline"), every other package one node;
    nodes without an edge are left out."""
    def name(node: str) -> str:
        return node if node.split(".")[0] == keep else node.split(".")[0]

    out = Graph()
    for (a, b), why in graph.edges.items():
        a2, b2 = name(a), name(b)
        if a2 != b2 and (a2.startswith(keep) or b2.startswith(keep)):
            out.nodes.update((a2, b2))
            out.edges[(a2, b2)] |= why
    return out


def services(graph: Graph) -> Graph:
    """The modules of the service packages, the library as one node."""
    out = Graph()
    for (a, b), why in graph.edges.items():
        a2, b2 = (n if not n.startswith("pipeline") else "pipeline" for n in (a, b))
        if a2 != b2 and a2 != "pipeline":
            out.nodes.update((a2, b2))
            out.edges[(a2, b2)] |= why
    return out


COLORS = {"api": "#f4a261", "worker": "#e76f51", "store": "#2a9d8f", "pipeline": "#8ab17d",
          "migrations": "#b0b0b0", "tools": "#a8b8d8"}


def _positions(graph: Graph, columns: bool) -> tuple[dict[str, tuple[float, float]], dict[str, int]]:
    """Layer from the bottom; with ``columns`` each package gets its own band of x."""
    depth = layers(graph)
    top = max(depth.values(), default=1) or 1
    groups: dict[tuple[str, int], list[str]] = defaultdict(list)
    for node in sorted(graph.nodes):
        groups[(node.split(".")[0] if columns else "", depth[node])].append(node)
    bands = sorted({g for g, _ in groups}, key=lambda g: PACKAGES.index(g) if g in PACKAGES else 0)
    # Each band as wide as its most crowded row.
    widths = [max(len(names) for (g, _), names in groups.items() if g == band) + 1 for band in bands]
    starts = [sum(widths[:i]) / sum(widths) for i in range(len(bands))]
    pos = {}
    for (band, d), names in groups.items():
        k = bands.index(band)
        for i, name in enumerate(names):
            x = starts[k] + (i + 1) / (len(names) + 1) * widths[k] / sum(widths)
            # Alternate heights a little so neighbours on a crowded row do not overlap.
            y = 0.06 + 0.88 * d / top + (0.035 if i % 2 and len(names) > 2 else 0.0)
            pos[name] = (x, y)
    return pos, depth


def draw(png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch

    modules = build(2)
    panels = [("packages", build(1), False), ("the service's modules (the library as one box)",
                                               services(modules), True),
              ("the library's sub-packages", collapse(modules, "pipeline"), False)]
    fig, axes = plt.subplots(1, 3, figsize=(27, 10), gridspec_kw={"width_ratios": [0.6, 1.2, 1.2]})
    for ax, (title, graph, columns) in zip(axes, panels):
        pos, depth = _positions(graph, columns)
        for (a, b), why in graph.edges.items():
            upward = depth[b] >= depth[a]  # against the layering: part of a cycle at this level
            ax.add_patch(FancyArrowPatch(pos[a], pos[b], arrowstyle="-|>", mutation_scale=11,
                                         lw=0.5 + 0.2 * min(len(why), 8), alpha=0.6,
                                         color="#d00000" if upward else "#555555",
                                         connectionstyle="arc3,rad=0.06", shrinkA=14, shrinkB=14))
        for name, (x, y) in pos.items():
            label = name.split(".", 1)[1] if "." in name and name.split(".")[0] != "pipeline" or \
                (name.startswith("pipeline.") and title.startswith("the library")) else name
            label = "pipeline/__init__" if name == "pipeline" and title.startswith("the library") else label
            ax.text(x, y, label.removeprefix("pipeline."), ha="center", va="center",
                    fontsize=12 if "." not in name else 9,
                    bbox={"boxstyle": "round,pad=0.35", "fc": COLORS.get(name.split(".")[0], "#ddd"),
                          "ec": "#333"})
        ax.set_title(title, fontsize=14)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.axis("off")
    fig.text(0.5, 0.03, "an arrow points from the importer to the imported; rows from the bottom: "
             "modules that import nothing of the project first; red: an import against the rows "
             "(a cycle at that level)", ha="center", fontsize=11)
    fig.savefig(png, dpi=90, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--level", type=int, default=1, help="1: packages, 2: sub-packages")
    parser.add_argument("--png", type=Path, help="write a picture of both levels here")
    args = parser.parse_args(argv)
    print_graph(build(args.level))
    if args.png:
        draw(args.png)
        print(f"wrote {args.png}")
    bad = violations()
    for line in bad:
        print("layering:", line, file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
