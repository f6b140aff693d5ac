"""docs/artifacts.md against a real run: every file, attribute, group and dataset a run
with a fit and every output writes is documented, every documented root attribute is
written, and every dataset says its unit."""

from __future__ import annotations

import re
from pathlib import Path

import h5py
import pytest

from orientflow import app

DOC = Path(__file__).resolve().parents[1] / "docs" / "artifacts.md"
# Written only by failed runs.
FAILED_ONLY = {"traceback"}
# Attributes whose names are data (a scene's provenance, grain, a law's parameter names).
DATA_NAMED = ("provenance", "grain", "parameters", "best_parameters")


def _documented() -> tuple[set[str], str]:
    text = DOC.read_text()
    words = set()
    for quoted in re.findall(r"`([^`]+)`", text):
        words.update(re.findall(r"[A-Za-z_][\w.]*", quoted))
    return words, text


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("full_run")
    cfg, choices = app.compose_config(["law=linear_zeta", "optimizer=nelder_mead",
                                       "optimizer.budget=3", "fit.free=[lam_a]",
                                       "output=full", "output.dpi=40"])
    app.run(cfg, directory, choices)
    return directory


@pytest.mark.slow
def test_every_file_of_a_run_is_documented(run_dir):
    words, text = _documented()
    files = sorted(p.name for p in run_dir.iterdir())
    assert "convergence.png" in files and "rice_10mm_ordering.png" in files  # output=full
    for name in files:
        generic = name.replace("rice_10mm", "<scene>")
        assert f"`{generic}`" in text, f"{name} is not in docs/artifacts.md"


@pytest.mark.slow
def test_every_attribute_group_and_dataset_is_documented(run_dir):
    words, text = _documented()
    missing = []
    with h5py.File(run_dir / "result.h5") as h5:
        missing += [f"/@{a}" for a in h5.attrs if a not in words]

        def visit(name: str, node) -> None:
            parts = name.split("/")
            leaf = parts[-1]
            if not (len(parts) == 2 and parts[0] == "scenes") and leaf not in words:
                missing.append(name)
            if leaf not in DATA_NAMED:
                missing.extend(f"{name}@{a}" for a in node.attrs if a not in words)
            if isinstance(node, h5py.Dataset) and "unit" not in node.attrs:
                missing.append(f"{name} has no unit")

        h5.visititems(visit)
    assert missing == []


@pytest.mark.slow
def test_every_documented_root_attribute_is_written(run_dir):
    _, text = _documented()
    table = text[text.index("### Root attributes"):text.index("### Groups")]
    documented = set()
    for line in table.splitlines():
        if line.startswith("| `"):
            documented.update(re.findall(r"`(\w+)`", line.split("|")[1]))
    with h5py.File(run_dir / "result.h5") as h5:
        written = set(h5.attrs)
    assert documented - FAILED_ONLY - written == set()
    assert written - documented == set()
