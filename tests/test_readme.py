"""The README a newcomer reads: short, its set-up commands and dependencies kept, its
plugin commands matching what ``orientflow-law new`` writes, and nothing its commands write
into the checkout left for git to pick up."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from orientflow import law_template
from orientflow.figures import sweep_file_name

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
sys.path.insert(0, str(ROOT / "docs"))
from readme_commands import DOCUMENTS, readme_commands  # noqa: E402


def test_readme_is_short_and_keeps_set_up_and_dependencies():
    lines = README.splitlines()
    assert len(lines) <= 200
    assert "    bash tasks.sh run" in lines and "    bash tasks.sh test" in lines
    dependencies = README[README.index("## Dependencies"):]
    for name in ("hydra-joblib-launcher", "numba", "submitit", "pandas", "dask",
                 "fiberoripy", "pytest-xdist"):
        assert name in dependencies, name


def test_plugin_commands_match_what_the_scaffold_writes(tmp_path):
    (new,) = [shlex.split(c) for c in readme_commands() if "orientflow-law new" in c]
    name, directory = new[2], new[3]
    written = law_template.write(name, tmp_path / directory)
    relative = {str(p.relative_to(tmp_path)) for p in written}
    # Every path of the plugin the README names is one the scaffold wrote.
    for path in re.findall(rf"`((?:{re.escape(directory)}/)?src/[\w/.]+)`", README):
        full = path if path.startswith(directory) else f"{directory}/{path}"
        assert full in relative, path
    package = tmp_path / directory / "src" / law_template.names(name)["package"]
    yaml = (package / "conf" / "law" / f"{name}.yaml").read_text()
    for command in readme_commands():
        if f"law={name}" in command:
            for key in re.findall(r"\blaw\.(\w+)=", command):
                assert re.search(rf"^{key}:", yaml, re.M), key
    law = (package / "law.py").read_text()
    for key in re.findall(r'self\.values\["(\w+)"\]', README):
        assert f'"{key}"' in law
    assert f"class {law_template.names(name)['cls']}(" in law


def _written_by_commands() -> list[str]:
    """Files the documents' orientflow-compare commands write into the working directory."""
    names = []
    for command in (c for d in DOCUMENTS for c in readme_commands(d)):
        words = shlex.split(command)
        if not words[0].endswith("orientflow-compare"):
            continue
        for option, value in zip(words, words[1:], strict=False):
            if option in ("--markdown", "--csv", "--figure", "--html"):
                names.append(value)
            if option == "--plot":
                metric, key, *path = value.split(":")
                names.append(path[0] if path else sweep_file_name(metric, key))
    return names


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(),
                    reason="not a git checkout")
def test_gitignore_covers_what_the_commands_write():
    written = _written_by_commands()
    assert {"runs.md", "runs.png", "sweep.html", "e_a_vs_law.lam_a.png"} <= set(written)
    paths = [*written, "run42.mat", "run42.h5", "runs/x.csv", "plugins/my-law/pyproject.toml",
             "outputs/2026-01-01/x/result.h5"]
    ignored = subprocess.run(["git", "check-ignore", "--no-index", *paths], cwd=ROOT,
                             capture_output=True, text=True).stdout.split()
    assert sorted(ignored) == sorted(paths)
    # The shipped figures with the same shapes of name stay tracked.
    kept = subprocess.run(["git", "check-ignore", "--no-index", "docs/figures/compare.png",
                           "docs/figures/sweep_e_a_lam_a.png"], cwd=ROOT,
                          capture_output=True, text=True).stdout
    assert kept == ""


def test_documented_commands_run_from_the_checkout_as_written():
    """No command that needs an activated environment (a bare ``python`` or
    ``orientflow``) in the documents of this page's sections."""
    for document in (*DOCUMENTS, ROOT / "docs" / "laws.md", ROOT / "docs" / "lifts.md",
                     ROOT / "docs" / "scene-format.md"):
        for line in document.read_text().splitlines():
            assert not re.match(r"^    (python3?|orientflow[\w-]*) ", line), (document, line)
