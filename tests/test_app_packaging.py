"""The wheel must carry every subpackage and the config tree (pyproject lists them)."""

from __future__ import annotations

from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

ROOT = Path(__file__).resolve().parents[1]


def _dotted(folder: Path, root: Path, prefix: tuple[str, ...]) -> str:
    return ".".join(prefix + folder.relative_to(root).parts)


def test_pyproject_lists_every_package_and_maps_conf():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    on_disk = {_dotted(p.parent, ROOT, ()) for p in (ROOT / "orientflow").rglob("__init__.py")}
    on_disk |= {_dotted(p.parent, ROOT, ()) for p in (ROOT / "orientflow").rglob("*.h5")}
    on_disk |= {_dotted(p.parent, ROOT / "conf", ("orientflow", "conf"))
                for pattern in ("*.yaml", "__init__.py") for p in (ROOT / "conf").rglob(pattern)}
    on_disk |= {"orientflow.conf.hydra"}  # holds only the job_logging group
    assert on_disk == set(setuptools["packages"]), (
        "a folder of orientflow or conf/ is missing from (or stale in) [tool.setuptools] "
        "packages in pyproject.toml, so a non-editable install would not carry it")
    assert setuptools["package-dir"] == {"orientflow.conf": "conf"}
    assert setuptools["package-data"]["*"] == ["*.yaml", "*.h5"]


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
