"""The package's import graph: one way, as the README's layout says, and without circles.

``pdcmap.data`` and ``pdcmap.mapping`` stand on their own, ``pdcmap.completion`` uses
``pdcmap.data``, ``pdcmap.evaluation`` uses all three, the CLI sits on top; the shared
top-level modules (``pdcmap.config``, ``pdcmap.io_utils``, ``pdcmap.errors``, ...) use
none of the parts. Imports under ``if TYPE_CHECKING:`` are annotations only and do not
count.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import pdcmap

ROOT = Path(pdcmap.__file__).resolve().parent
PARTS = ("data", "mapping", "completion", "evaluation", "cli")
#: What each part may import besides itself and the shared top-level modules.
ALLOWED = {
    "shared": set(),
    "data": set(),
    "mapping": set(),
    "completion": {"data"},
    "evaluation": {"data", "mapping", "completion"},
    "cli": {"data", "mapping", "completion", "evaluation"},
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _part(module: str) -> str:
    if module == "pdcmap.__main__":  # ``python -m pdcmap`` is the command line
        return "cli"
    pieces = module.split(".")
    return pieces[1] if len(pieces) > 1 and pieces[1] in PARTS else "shared"


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _pdcmap_imports(path: Path) -> set[str]:
    """Every pdcmap module ``path`` imports, at its top or inside a function."""
    found: set[str] = set()

    def walk(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                continue
            if isinstance(child, ast.Import):
                found.update(a.name for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                found.add(child.module)
                # from pdcmap.completion import metrics: a module, not a name
                for a in child.names:
                    candidate = f"{child.module}.{a.name}"
                    if (ROOT.parent / Path(*candidate.split("."))).with_suffix(".py").is_file() or (
                            ROOT.parent / Path(*candidate.split("."))).is_dir():
                        found.add(candidate)
            walk(child)

    walk(ast.parse(path.read_text(), str(path)))
    return {m for m in found if m == "pdcmap" or m.startswith("pdcmap.")}


GRAPH = {_module_name(p): _pdcmap_imports(p) for p in sorted(ROOT.rglob("*.py"))}


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_flow_one_way(module):
    part = _part(module)
    allowed = ALLOWED[part] | {part, "shared"}
    wrong = sorted(m for m in GRAPH[module] if m != "pdcmap" and _part(m) not in allowed)
    assert not wrong, f"{module} ({part}) imports {wrong}"


def test_modules_import_one_another_without_circles():
    # A package's __init__ re-exporting its modules is not a circle with them.
    graph = {m: {d for d in deps if d in GRAPH and not m.startswith(d + ".")} for m, deps in GRAPH.items()}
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


def test_mapping_and_evaluation_do_not_load_torch():
    """The mapping commands (evaluate, map, discover) read completions from folders or run
    classical methods: importing them must not load torch (0.2 GB of resident memory at
    the evaluation's peak), nor must checking a folder's beyond-range probabilities
    against the classifier; only building a network does."""
    import subprocess
    import sys

    code = ("import sys; import pdcmap.evaluation.protocol, pdcmap.evaluation.runner, pdcmap.completion.sources; "
            "from pdcmap.completion.methods import load_method; load_method('geometry'); load_method('nearest'); "
            "pdcmap.completion.sources.beyond_range_record('default'); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_method_names_have_one_definition():
    from pdcmap.completion import geometric, hybrid, methods, names, residual

    assert methods.RESIDUAL is residual.RESIDUAL is names.RESIDUAL  # importing methods loads no torch
    for cls, name in ((geometric.GeometryCompletion, names.GEOMETRY), (hybrid.HybridCompletion, names.HYBRID),
                      (residual.ResidualCompletion, names.RESIDUAL)):
        assert cls.name is name and name in methods.method_names()
    assert names.NETWORK in methods.method_names()
