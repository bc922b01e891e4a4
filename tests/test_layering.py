"""The package's layers, read from the import statements: the lower packages never import the run loop,
and no two packages import each other (directly or around a longer loop)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "curiofly"
LOWER = ("algos", "curiosity", "envs", "nets", "dynamics", "storage")
"""Packages below the run loop: they must not import curiofly.train."""


def _part(module: str) -> str:
    """'curiofly.algos.ppo' -> 'algos'; a top-level module ('curiofly.config') is its own part."""
    return module.split(".")[1]


def imports() -> dict[str, set[str]]:
    """Module part -> the curiofly parts its modules import (every import statement, also in functions)."""
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        me = parts[1] if len(parts) > 1 else "__init__"
        found = graph.setdefault(me, set())
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            for name in names:
                if name.startswith("curiofly.") and _part(name) != me:
                    found.add(_part(name))
    return graph


def test_lower_packages_never_import_the_run_loop() -> None:
    graph = imports()
    offenders = {part: sorted(graph[part]) for part in LOWER if "train" in graph.get(part, set())}
    assert not offenders, offenders


def test_no_import_cycles_between_packages() -> None:
    graph = imports()
    cycles = []

    def visit(node: str, path: list[str]) -> None:
        for nxt in sorted(graph.get(node, ())):
            if nxt in path:
                cycles.append(path[path.index(nxt) :] + [nxt])
            elif nxt in graph:
                visit(nxt, [*path, nxt])

    for start in sorted(graph):
        visit(start, [start])
    assert not cycles, cycles[:5]
