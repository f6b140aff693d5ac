"""orientflow's import graph has no circle, and no module of the package is over 600 lines.

The graph is read with ``ast`` from the source: every import of an orientflow module, at
module level, inside functions and classes, and under ``if TYPE_CHECKING:`` (a
function-level import hides a circle from Python's import machinery until the function runs,
it does not remove it).  Relative imports are resolved (the walk is
``tests/import_walk.py``, shared with ``tests/test_layers.py``).  A node is a module, or a package
(its ``__init__.py``); ``from P import X`` is an edge to ``P.X`` when that is a module,
else to ``P``.  The package above an imported module is not counted as imported: a package
``__init__`` that re-exports its submodules for the layers above would otherwise put every
submodule in a circle with its siblings.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from import_walk import PACKAGE, imported_modules, module_name, package_modules

MAX_LINES = 600


def imports_of(source: str, module: str, *, is_package: bool, root: Path = PACKAGE
               ) -> dict[str, int]:
    """``{imported module of the package: first line}`` of every import in ``source``
    (:func:`import_walk.imported_modules`), the module itself left out."""
    found: dict[str, int] = {}
    for line, name in imported_modules(source, module, is_package=is_package, root=root):
        if name != module:
            found.setdefault(name, line)
    return found


def import_graph(root: Path = PACKAGE) -> dict[str, dict[str, int]]:
    """``{module: {imported module: line}}`` for every module under ``root``."""
    graph = {}
    for path in package_modules(root):
        module = module_name(path, root)
        graph[module] = imports_of(path.read_text(), module,
                                   is_package=path.name == "__init__.py", root=root)
    return graph


def find_circle(graph: dict[str, dict[str, int]]) -> list[str] | None:
    """One import circle ``[a, b, ..., a]`` of ``graph``, or None when it has none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: finished (no circle through it)
    path: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module] = 1
        path.append(module)
        for target in sorted(graph.get(module, {})):
            if state.get(target) == 1:
                return [*path[path.index(target):], target]
            if target not in state:
                circle = visit(target)
                if circle:
                    return circle
        path.pop()
        state[module] = 2
        return None

    for module in sorted(graph):
        if module not in state:
            circle = visit(module)
            if circle:
                return circle
    return None


def describe(circle: list[str], graph: dict[str, dict[str, int]]) -> str:
    """``a:12 -> b:40 -> a``: each module with the line that imports the next one."""
    steps = [f"{a}:{graph[a][b]}" for a, b in zip(circle[:-1], circle[1:], strict=True)]
    return " -> ".join([*steps, circle[-1]])


def all_circles(graph: dict[str, dict[str, int]]) -> list[str]:
    """One circle per strongly connected part of ``graph`` (the edge that closes each
    found circle is removed and the search repeated)."""
    graph = {module: dict(targets) for module, targets in graph.items()}
    found = []
    while (circle := find_circle(graph)) is not None:
        found.append(describe(circle, graph))
        del graph[circle[-2]][circle[-1]]
    return found


def test_no_import_circle():
    circles = all_circles(import_graph())
    assert not circles, "import circles among orientflow modules:\n" + "\n".join(circles)


def test_no_module_over_600_lines():
    long = {str(path.relative_to(PACKAGE.parent)): n for path in package_modules()
            if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines (split them by job): {long}"


@pytest.fixture
def tiny_package(tmp_path):
    """A package ``pkg`` whose ``a`` imports ``b`` in a function and ``b`` imports ``a``."""
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "sub" / "__init__.py").write_text("from . import c\n")
    (root / "a.py").write_text("def f():\n    from pkg.sub import b\n")
    (root / "sub" / "b.py").write_text("from ..a import f\n")
    (root / "sub" / "c.py").write_text("import pkg.a\n")
    return root


def test_the_graph_counts_function_level_and_relative_imports(tiny_package):
    graph = import_graph(tiny_package)
    assert graph["pkg.a"] == {"pkg.sub.b": 2}
    assert graph["pkg.sub.b"] == {"pkg.a": 1}
    assert graph["pkg.sub"] == {"pkg.sub.c": 1}
    assert find_circle(graph) == ["pkg.a", "pkg.sub.b", "pkg.a"]


def test_a_graph_without_circle_passes(tiny_package):
    (tiny_package / "sub" / "b.py").write_text("import numpy\n")
    assert find_circle(import_graph(tiny_package)) is None
