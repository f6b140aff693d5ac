"""The wheel must carry every subpackage and the config tree (pyproject lists them)."""

from __future__ import annotations

from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_package_and_maps_conf():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    on_disk = {".".join(p.parent.relative_to(ROOT).parts)
               for p in (ROOT / "orientflow").rglob("__init__.py")}
    assert on_disk | {"orientflow.conf"} == set(setuptools["packages"]), (
        "a subpackage of orientflow is missing from [tool.setuptools] packages in "
        "pyproject.toml, so a non-editable install would not contain it")
    assert setuptools["package-dir"] == {"orientflow.conf": "conf"}
    assert setuptools["package-data"]["orientflow.conf"] == ["**/*.yaml"]


def test_config_tree_is_importable_as_orientflow_conf():
    import orientflow.conf

    conf = Path(orientflow.conf.__file__).parent
    assert conf.resolve() == (ROOT / "conf").resolve()
    groups = {p.name for p in conf.iterdir() if p.is_dir() and not p.name.startswith("_")}
    assert {"scene", "law", "scheme", "optimizer", "output", "experiment"} <= groups
    assert {p.stem for p in (conf / "scene").glob("*.yaml")} >= {
        "rice_10mm", "rice_12mm", "rice_15mm", "lentil_10mm", "lentil_12mm", "lentil_15mm",
        "beads_3mm_10mm"}
    assert orientflow.__version__
