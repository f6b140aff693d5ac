"""``orientflow-law new``: the package it writes holds a law that builds from its YAML and
solves, and its own tests pass (the install itself is pip's, checked by hand in the report)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from omegaconf import OmegaConf

import orientflow
from orientflow import law_template as template
from orientflow.experiment.build import build_law


@pytest.mark.slow
def test_writes_a_package_whose_law_builds_and_solves(tmp_path, monkeypatch):
    root = tmp_path / "pkg"
    assert template.main(["new", "grain_shape", str(root)]) == 0
    package = root / "src" / "orientflow_grain_shape_law"
    assert (package / "conf" / "law" / "grain_shape.yaml").is_file()
    assert (root / "src" / "hydra_plugins" / "orientflow_grain_shape_law"
            / "searchpath.py").is_file()
    monkeypatch.syspath_prepend(str(root / "src"))
    law = build_law(OmegaConf.load(package / "conf" / "law" / "grain_shape.yaml"))
    assert type(law).__name__ == "GrainShape" and law.declared_inputs == {"r_g", "zeta"}
    solution = orientflow.solve(orientflow.kinematic_hopper(ny=15), law, exact_gradient=True)
    assert np.all(np.isfinite(solution.A))
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-k", "solves", str(root / "tests")], capture_output=True,
                          text=True, env={"PYTHONPATH": str(root / "src"), "PATH": ""},
                          timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]


def test_refuses_a_bad_name_or_a_used_directory(tmp_path, capsys):
    assert template.main(["new", "My-Law", str(tmp_path / "a")]) == 2
    assert "must be lower-case letters" in capsys.readouterr().err
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "x").write_text("")
    assert template.main(["new", "ok", str(tmp_path / "b")]) == 2
    assert "is not empty" in capsys.readouterr().err
    with pytest.raises(ValueError):
        template.names("class")
