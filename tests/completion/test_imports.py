"""The completion package's import graph: one way (``pdcmap.data`` below it, nothing of
mapping, evaluation or the CLI above it) and without circles."""

from __future__ import annotations

import ast
from pathlib import Path

import pdcmap.completion

PACKAGE = Path(pdcmap.completion.__file__).resolve().parent
ABOVE = ("pdcmap.mapping", "pdcmap.evaluation", "pdcmap.cli")


def _pdcmap_imports(path: Path) -> set[str]:
    """Every pdcmap module ``path`` imports, at its top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
            if node.module == "pdcmap.completion":  # from pdcmap.completion import metrics
                found.update(f"pdcmap.completion.{a.name}" for a in node.names)
    return {m for m in found if m == "pdcmap" or m.startswith("pdcmap.")}


def test_completion_imports_nothing_above_it():
    for path in sorted(PACKAGE.glob("*.py")):
        above = sorted(m for m in _pdcmap_imports(path) if m.startswith(ABOVE))
        assert not above, f"{path.name} imports {above}"


def test_completion_modules_import_one_another_without_circles():
    prefix = "pdcmap.completion."
    graph = {p.stem: {m[len(prefix):] for m in _pdcmap_imports(p) if m.startswith(prefix)}
             for p in PACKAGE.glob("*.py")}
    done: set[str] = set()

    def visit(module: str, path: tuple[str, ...]) -> None:
        assert module not in path, "import circle: " + " -> ".join(path[path.index(module):] + (module,))
        if module in done:
            return
        for other in sorted(graph.get(module, ())):
            visit(other, path + (module,))
        done.add(module)

    for module in sorted(graph):
        visit(module, ())
