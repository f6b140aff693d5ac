"""Reading a package's imports with ``ast``: the one walk that ``tests/test_layers.py`` (which
way imports go) and ``tests/test_import_graph.py`` (no circle) both use.

Every import statement counts, wherever it is: at module level, inside functions and
classes, and under ``if TYPE_CHECKING:``.  Relative imports are resolved against the
importing module's package.  ``from P import X`` is an import of ``P.X`` when that is a
module or package under ``root``, else of ``P``.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "orientflow"


def module_name(path: Path, root: Path = PACKAGE) -> str:
    """``orientflow.fitting.driver`` of ``<root>/fitting/driver.py`` (a package's
    ``__init__.py`` is the package)."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def is_module(name: str, root: Path = PACKAGE) -> bool:
    """Whether ``name`` (dotted, under ``root``'s package) is a module or package there."""
    path = root.parent.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def imported_modules(source: str, module: str, *, is_package: bool = False,
                     root: Path = PACKAGE) -> list[tuple[int, str]]:
    """``(line, module)`` of every import in ``source`` (the code of ``module``; a package's
    ``__init__`` with ``is_package``) of a module of ``root``'s package, in the order
    :func:`ast.walk` meets them, repeats included."""
    top = root.name
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, *([base] if base else [])])
            for alias in node.names:
                full = f"{base}.{alias.name}"
                found.append((node.lineno, full if is_module(full, root) else base))
    return [(line, name) for line, name in found
            if name == top or name.startswith(top + ".")]


def package_modules(root: Path = PACKAGE) -> list[Path]:
    """Every ``.py`` file under ``root``, sorted (bytecode caches left out)."""
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
