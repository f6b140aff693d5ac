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

An import of an orientflow module inside a function is kept only where importing it at the
top costs measurably, and a comment on its line or just above says what (docs/architecture.md).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from import_walk import PACKAGE, imported_modules, module_name, package_modules

MAX_LINES = 600
COMMENT_REACH = 2  # lines above a function-level import where its reason may stand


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


def uncommented_function_imports(root: Path = PACKAGE) -> list[str]:
    """``path:line`` of every import of a module of ``root``'s package inside a function
    (methods and nested functions included) with no comment on its own lines (an import
    holds no string, so any ``#`` there is one) and no comment line among the
    ``COMMENT_REACH`` lines above it."""
    top = root.name
    found = []
    for path in package_modules(root):
        source = path.read_text()
        lines = source.splitlines()
        pending: list[tuple[ast.AST, bool]] = [(ast.parse(source), False)]  # (node, in a function)
        while pending:
            node, in_function = pending.pop()
            in_function = in_function or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
            pending += [(child, in_function) for child in ast.iter_child_nodes(node)]
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [top if node.level else node.module or ""]
            else:
                continue
            if not in_function or not any(name == top or name.startswith(top + ".")
                                          for name in names):
                continue
            first, last = node.lineno, node.end_lineno or node.lineno
            above = lines[max(first - 1 - COMMENT_REACH, 0):first - 1]
            if not (any("#" in line for line in lines[first - 1:last])
                    or any(line.lstrip().startswith("#") for line in above)):
                found.append(f"{path.relative_to(root.parent)}:{first}")
    return sorted(found)


def test_no_import_circle():
    circles = all_circles(import_graph())
    assert not circles, "import circles among orientflow modules:\n" + "\n".join(circles)


def test_every_function_level_import_says_why():
    bare = uncommented_function_imports()
    assert not bare, ("imports of orientflow modules inside functions with no comment saying "
                      "what importing them at the top would cost (move them to the top, or "
                      "measure and say): " + ", ".join(bare))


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


def test_a_function_level_import_needs_a_comment(tiny_package):
    assert uncommented_function_imports(tiny_package) == ["pkg/a.py:2"]
    (tiny_package / "a.py").write_text("def f():\n    # costs 1 s\n\n"
                                        "    from .sub import b\n")
    assert uncommented_function_imports(tiny_package) == []
    (tiny_package / "a.py").write_text("# far above\n\n\n\ndef f():\n"
                                        "    import pkg.sub.b\n    import numpy\n")
    assert uncommented_function_imports(tiny_package) == ["pkg/a.py:6"]
