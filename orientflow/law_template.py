"""``orientflow-law new NAME DIR``: write a law plugin package that installs and runs.

The package has the layout of the example plugin (plugins/orientflow-saturating-law): the
:class:`~orientflow.laws.Law` subclass, its YAML in ``conf/law/NAME.yaml``, a Hydra
search-path plugin that adds that directory to orientflow's configs, and a test.  With
``--install`` it is also installed (editable, into the running interpreter's environment),
so that ``orientflow law=NAME`` works at once (pip takes the build backend, setuptools, from
your configured package index, as for any package).
"""

from __future__ import annotations

import argparse
import importlib.resources
import keyword
import os
import re
import subprocess
import sys
from pathlib import Path

from orientflow.lifetime import command

_FILES: dict[str, str] = {
    "pyproject.toml": '''\
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "orientflow-{dash}-law"
version = "0.1.0"
description = "An orientflow parameter law: {cls}."
requires-python = ">=3.10"
dependencies = ["orientflow", "hydra-core>=1.3,<1.4"]

# A src layout makes an editable install a plain path entry, which Hydra's plugin discovery
# (a walk over the hydra_plugins namespace package) can see.
[tool.setuptools.packages.find]
where = ["src"]
include = ["{package}*", "hydra_plugins*"]
namespaces = true

[tool.setuptools.package-data]
"{package}.conf" = ["**/*.yaml"]
''',
    "README.md": '''\
# orientflow-{dash}-law

The orientflow parameter law `{cls}` (`orientflow law={name}`).

    pip install -e .                      # then:
    orientflow law={name} law.lam_b=1.0
    orientflow law={name} optimizer=nelder_mead

Edit `src/{package}/law.py` (the formula, its `parameters` and `inputs`) and keep
`src/{package}/conf/law/{name}.yaml` in step with its parameters' defaults.
''',
    "src/{package}/__init__.py": '''\
"""The orientflow parameter law :class:`{cls}` (``orientflow law={name}``)."""

from {package}.law import {cls}

__all__ = ["{cls}"]
''',
    "src/{package}/law.py": '''\
"""The law {cls}: edit the formula, its parameters and the inputs it reads."""

from __future__ import annotations

import numpy as np

from orientflow.laws import Law, LawInputs, Parameter


class {cls}(Law):
    """``lam = (lam_a + lam_b (1 - zeta)) r_g``, ``psi = psi_a + psi_b (1 - zeta)``.

    ``inputs`` lists what :meth:`compute` reads (orientflow.laws.INPUTS: r_g, A, zeta,
    ordering_2d, eigenvalues, strain_rate, vorticity, flow_type); reading anything else
    fails naming it.  Each input is an array over the nodes; use broadcasting numpy only.
    """

    # name -> Parameter(default, lower, upper): what an optimizer fits, in this order.
    parameters = {{
        "lam_a": Parameter(1.3, 0.0, 5.0),
        "lam_b": Parameter(0.0, -5.0, 5.0),
        "psi_a": Parameter(0.17, 0.0, 5.0),
        "psi_b": Parameter(0.0, 0.0, 5.0),
    }}
    inputs = ("r_g", "zeta")

    def compute(self, x: LawInputs) -> tuple[np.ndarray, np.ndarray]:
        v, disorder = self.values, 1.0 - x.zeta
        lam = (v["lam_a"] + v["lam_b"] * disorder) * x.r_g
        psi = v["psi_a"] + v["psi_b"] * disorder
        return lam, psi
''',
    "src/{package}/conf/__init__.py": '''\
"""Hydra configs of the plugin (found through its search-path plugin)."""
''',
    "src/{package}/conf/law/{name}.yaml": '''\
# orientflow law={name}: {cls} with its default parameters.
_target_: {package}.{cls}
lam_a: 1.3
lam_b: 0.0
psi_a: 0.17
psi_b: 0.0
''',
    "src/hydra_plugins/{package}/__init__.py": '''\
"""Hydra discovers plugins in the ``hydra_plugins`` namespace package."""
''',
    "src/hydra_plugins/{package}/searchpath.py": '''\
"""Adds the plugin's configs (``law/{name}.yaml``) to orientflow's search path."""

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin


class {cls}SearchPath(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        search_path.append(provider="orientflow-{dash}-law", path="pkg://{package}.conf")
''',
    "tests/test_{name}.py": '''\
"""{cls}: the YAML matches the class, and a solve on the analytic hopper runs."""

import numpy as np

import orientflow
from {package} import {cls}


def test_solves_on_the_analytic_hopper():
    scene = orientflow.kinematic_hopper(ny=20)
    solution = orientflow.solve(scene, {cls}(lam_b=0.5), exact_gradient=True)
    assert np.all(np.isfinite(solution.A))


def test_config_is_found():
    from orientflow.app import compose_config

    cfg, _ = compose_config(["law={name}"])
    assert cfg.law._target_ == "{package}.{cls}"
    assert {{k: cfg.law[k] for k in {cls}.parameters}} == {{
        k: p.default for k, p in {cls}.parameters.items()}}
''',
}


def names(name: str) -> dict[str, str]:
    """The spellings of a law name: ``name`` (config), ``dash``, ``package``, ``cls``.

    Raises:
        ValueError: the name is not lower-case letters, digits and underscores starting
            with a letter.
    """
    if not re.fullmatch(r"[a-z][a-z0-9_]*", name) or keyword.iskeyword(name):
        raise ValueError(f"law name {name!r} must be lower-case letters, digits and "
                         "underscores, starting with a letter (it is the config name: "
                         "orientflow law=NAME)")
    # law=nadler would then name two configs, orientflow's and the plugin's, and which one
    # a run takes depends on the search path's order.
    builtin = sorted(path.name.removesuffix(".yaml") for path in
                     (importlib.resources.files("orientflow.conf") / "law").iterdir()
                     if path.name.endswith(".yaml"))
    if name in builtin:
        raise ValueError(f"law name {name!r} is one of orientflow's own laws "
                         f"({', '.join(builtin)}); choose another name")
    return {"name": name, "dash": name.replace("_", "-"),
            "package": f"orientflow_{name}_law",
            "cls": "".join(part.capitalize() for part in name.split("_"))}


class PackageNotWritten(OSError):
    """The package could not be written (a full disk, a read-only place, a name too long)."""


def _remove(written: list[Path], root: Path, existed: bool) -> None:
    """Remove the files a failed :func:`write` made, and the directories left empty (``root``
    itself only if this call created it)."""
    for target in written:
        try:
            target.unlink(missing_ok=True)
        except OSError:  # a read-only file system: nothing more can be done
            pass
    # os.walk ignores what it cannot list (a path too long, a directory it may not read)
    for directory, _, _ in sorted(os.walk(root), key=lambda item: -len(item[0])):
        if directory != str(root) or not existed:
            try:
                os.rmdir(directory)  # only if empty: another call's files stay
            except OSError:
                pass


def write(name: str, directory: str | Path) -> list[Path]:
    """Write the package for law ``name`` into ``directory`` (created; must not hold files).

    Returns:
        The files written.
    """
    spell = names(name)
    root = Path(directory)
    written: list[Path] = []
    existed = True
    try:
        existed = root.is_dir()
        if root.is_symlink() and not root.exists() or root.exists() and not root.is_dir():
            raise FileExistsError(f"{root} exists and is not a directory (a file, or a link "
                                  "to nothing); choose a new directory")
        if root.is_dir() and any(root.iterdir()):
            raise FileExistsError(f"{root} is not empty; choose a new directory")
        for path, text in _FILES.items():
            target = root / path.format(**spell)
            target.parent.mkdir(parents=True, exist_ok=True)
            # Exclusive: two calls into one directory at once cannot mix their files.
            with open(target, "x") as handle:
                written.append(target)
                handle.write(text.format(**spell))
    except BaseException as error:
        _remove(written, root, existed)  # a package missing files would look complete
        if isinstance(error, FileExistsError) and error.filename is not None:
            raise FileExistsError(f"{root} is being written by another call at the same "
                                  "time; choose a new directory") from None
        if isinstance(error, OSError) and not isinstance(error, FileExistsError):
            raise PackageNotWritten(f"cannot write the package into {str(root)!r} "
                                    f"({error.strerror or error})") from None
        raise
    return written


@command("orientflow-law")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="orientflow-law", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    new = commands.add_parser("new", help="write a law plugin package")
    new.add_argument("name", help="the law's config name: orientflow law=NAME")
    new.add_argument("directory", help="where to write the package (new or empty)")
    new.add_argument("--install", action="store_true",
                     help="also pip install -e it into this Python's environment")
    args = parser.parse_args(argv)
    try:
        written = write(args.name, args.directory)
    except (ValueError, OSError) as error:
        print(f"orientflow-law: {error}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} files under {args.directory}")
    if args.install:
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet",
                        "-e", str(args.directory)], check=True)
        print(f"installed; run: orientflow law={args.name}")
    else:
        print(f"install: {sys.executable} -m pip install -e {args.directory}; "
              f"then: orientflow law={args.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
